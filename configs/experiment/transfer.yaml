# @package _global_
# The cross-city analogue: train on four scenarios, test on three unseen ones and on unseen
# configurations of a seen one (highway-env overrides).
experiment:
  name: transfer
  title: "Transfer to unseen scenarios and configurations"
  kind: sweep
  variants:
    expert-ads: [model=expert]
    no-pa: [model=expert, model.use_pa=false]
    dense-params: [model=dense, model.d_model=128, model.ffn_mult=2, model.planner_hidden=116, model.tau=32]  # as table1.yaml
  claims:
    - {id: pa_transfers_scenarios, text: "the Perception Adapter transfers to unseen scenarios", a: no-pa,
       b: expert-ads, metric: driving_score, better: higher, split: unseen_scenarios}
    - {id: pa_transfers_configs, text: "the Perception Adapter transfers to unseen configurations", a: no-pa,
       b: expert-ads, metric: driving_score, better: higher, split: unseen_config}
    - {id: experts_transfer_vs_dense, text: "Expert-ADS transfers better than DenseADS to unseen scenarios",
       a: dense-params, b: expert-ads, metric: driving_score, better: higher, split: unseen_scenarios}
recipe:
  data:
    collect: {scenarios: [highway, merge, roundabout, intersection]}
  eval:
    splits:
      heldout: {scenarios: [highway, merge, roundabout, intersection]}
      unseen_scenarios: {scenarios: [exit, two-way, emergency-brake], episodes: 30, seed: 100000, overrides: {}}
      unseen_config: {scenarios: [highway], episodes: 30, seed: 100000,
                      overrides: {lanes_count: 5, vehicles_density: 1.5}}
sizes:
  smoke:
    variants: [expert-ads, no-pa]
    recipe:
      eval:
        splits:
          heldout: {scenarios: [merge]}
          unseen_scenarios: {scenarios: [two-way], episodes: 2}
          unseen_config: {scenarios: [highway], episodes: 1}
  reduced:
    recipe:
      eval:
        splits:
          unseen_scenarios: {episodes: 10}
          unseen_config: {episodes: 10}
