# DenseADS baseline: same encoder and transformers, no PA, one dense prediction block, same planner head.
kind: dense
d_model: 64
heads: 4
ffn_mult: 2
bev_hidden: 16
num_ego_embed: 2
planner_hidden: 128
waypoint_scale: 20.0  # [m]
tau: 32  # unused by DenseADS (no Perception Adapter) but validated against d_model: lower it with d_model
