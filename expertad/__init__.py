"""Expert-ADS: the model and the science (pure torch, no environment code)."""

from .config import EXPERT_GROUPS, EXPERT_NAMES, ModelConfig
from .attention import query_key_centres, sparse_attention, token_pair_attention
from .functional import GateOutput, expert_load, noisy_top_k_gate, routing_stats, soft_top_k, switch_loss
from .model import OBS_KEYS, ROUTING_KEYS, DenseADS, ExpertADS, build_model, num_params
from .heads import PlannerHead, ValueHead
from .modules import BEVEncoder, MixtureOfSparseExperts, PerceptionAdapter, QueryTransformer, SparseExpert

__all__ = [
    "ModelConfig", "EXPERT_NAMES", "EXPERT_GROUPS", "build_model", "ExpertADS", "DenseADS", "num_params",
    "OBS_KEYS", "ROUTING_KEYS", "soft_top_k", "switch_loss", "sparse_attention", "query_key_centres",
    "noisy_top_k_gate", "GateOutput", "routing_stats", "expert_load", "token_pair_attention", "BEVEncoder", "PerceptionAdapter", "QueryTransformer",
    "SparseExpert", "MixtureOfSparseExperts", "PlannerHead", "ValueHead",
]
