# @package _global_
# Table 1: Expert-ADS against DenseADS (the same planner without experts), two dense baselines.
# Widths measured with expertad.build_model + torch.utils.flop_counter at the default d_model = 64
# (python -c "from trainers.experiments.costs import model_cost; ..."; table.md lists the real counts):
#   expert-ads (top-4 of 8, sparse)          858,596 params  0.0298 GFLOPs / decision (active)
#   dense-params  d_model 128, ffn 4, planner 176   861,188 params (+0.3 %)  0.0346 GFLOPs
#   dense-compute d_model 124, ffn 2, planner 128   574,128 params           0.0291 GFLOPs (-2 %)
experiment:
  name: table1
  title: "Table 1: Expert-ADS vs DenseADS (same parameters / same active compute)"
  kind: table1             # table layout (trainers/experiments/tables.py)
  variants:
    expert-ads: [model=expert]
    dense-params: [model=dense, model.d_model=128, model.ffn_mult=4, model.planner_hidden=176, model.tau=32]
    dense-compute: [model=dense, model.d_model=124, model.ffn_mult=2, model.planner_hidden=128, model.tau=32]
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
