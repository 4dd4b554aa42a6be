# @package _global_
# Table 1: Expert-ADS against DenseADS (the same planner without experts), two dense baselines.
# Widths measured with trainers.experiments.costs.config_cost (build_model + torch.utils.flop_counter)
# at the default d_model = 64, for the default expert (the paper's F_expert = Norm(FC(x)), since
# 2026-12-20; table.md lists the real counts):
#   expert-ads (top-4 of 8, sparse)                 592,868 params  0.0150 GFLOPs / decision (active)
#   dense-params  d_model 128, ffn 2, planner 116   591,212 params (-0.3 %)  0.0304 GFLOPs
#   dense-compute d_model 72,  ffn 2, planner 128   246,476 params           0.0147 GFLOPs (-2 %)
# results/table1 was measured with the token-MLP expert before that date (858,596 params, 0.0307
# GFLOPs), against dense-params d_model 128 / ffn 4 / planner 176 (861,188) and dense-compute
# d_model 124 / ffn 2 / planner 128 (574,128, 0.0291); its plan.json holds that recipe.
experiment:
  name: table1
  title: "Table 1: Expert-ADS vs DenseADS (same parameters / same active compute)"
  kind: table1             # table layout (trainers/experiments/tables.py)
  variants:
    expert-ads: [model=expert]
    dense-params: [model=dense, model.d_model=128, model.ffn_mult=2, model.planner_hidden=116, model.tau=32]
    dense-compute: [model=dense, model.d_model=72, model.ffn_mult=2, model.planner_hidden=128, model.tau=32]
  claims:
    - {id: collisions_vs_dense_params, text: "Expert-ADS cuts collisions (~20 %) vs DenseADS of the same size",
       a: dense-params, b: expert-ads, metric: collision, better: lower, paper_effect: -0.20}
    - {id: collisions_vs_dense_compute, text: "Expert-ADS cuts collisions vs DenseADS of the same active compute",
       a: dense-compute, b: expert-ads, metric: collision, better: lower}
    - {id: ds_vs_dense_params, text: "Expert-ADS raises the driving score vs DenseADS of the same size",
       a: dense-params, b: expert-ads, metric: driving_score, better: higher}
    - {id: sr_vs_dense_params, text: "Expert-ADS raises the success rate vs DenseADS of the same size",
       a: dense-params, b: expert-ads, metric: success, better: higher}
    - {id: rc_vs_dense_params, text: "Expert-ADS raises route completion vs DenseADS of the same size",
       a: dense-params, b: expert-ads, metric: route_completion, better: higher}
    - {id: latency_vs_dense_params, text: "Expert-ADS cuts latency (~25 %) vs DenseADS of the same size",
       a: dense-params, b: expert-ads, metric: latency, better: lower, paper_effect: -0.25}
