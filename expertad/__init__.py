"""Expert-ADS: the model and the science (pure torch, no environment code)."""

from .config import EXPERT_GROUPS, EXPERT_NAMES, ModelConfig
from .functional import (GateOutput, noisy_top_k_gate, query_key_centres, routing_stats, soft_top_k,
                         sparse_attention, switch_loss)
from .model import OBS_KEYS, ROUTING_KEYS, DenseADS, ExpertADS, build_model, num_params
from .modules import (BEVEncoder, MixtureOfSparseExperts, PerceptionAdapter, PlannerHead, QueryTransformer,
                      SparseExpert, ValueHead)

__all__ = [
    "ModelConfig", "EXPERT_NAMES", "EXPERT_GROUPS", "build_model", "ExpertADS", "DenseADS", "num_params",
    "OBS_KEYS", "ROUTING_KEYS", "soft_top_k", "switch_loss", "sparse_attention", "query_key_centres",
    "noisy_top_k_gate", "GateOutput", "routing_stats", "BEVEncoder", "PerceptionAdapter", "QueryTransformer",
    "SparseExpert", "MixtureOfSparseExperts", "PlannerHead", "ValueHead",
]
