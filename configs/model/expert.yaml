# Expert-ADS (expertad.ModelConfig). Observation sizes are read from the env / dataset, not set here.
kind: expert
d_model: 64
heads: 4
ffn_mult: 2
bev_hidden: 16
num_ego_embed: 2
planner_hidden: 128
# Perception Adapter (ablations: use_pa, tau, pa_mlp, pa_residual)
use_pa: true
tau: 32
pa_epsilon: 0.05
pa_iters: 50
pa_mlp: true
pa_residual: true
pa_regularizer: shannon  # soft top-tau entropy (eq. lambda_): shannon (Lei et al., the paper) | binary
# MoSE (ablations: top_k, use_router, sparse_attention)
num_experts: 8
expert_token_mlp: false  # true: + a per-token MLP on each expert's modality tokens (not in the paper; checkpoints before 2026-12-20)
expert_ffn: true  # an FFN after each expert's MHCA; false = eq. interaction to the letter (drove worse: results/expert_ffn_full)
top_k: 4
use_router: true  # false: all 8 experts with equal weight 1/8, no gate parameters
routing: sample  # sample (one decision per sample) | token (per F_ego token, paper eq. gating)
noisy_gating: true  # noise only in training mode (BC); the eval/PPO path is deterministic
noise_epsilon: 0.01
sparse_attention: true
block_size: 8
window: 4
topk_keys: 8
waypoint_scale: 20.0  # [m] per unit of the waypoint head's output
