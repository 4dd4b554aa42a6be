# @package _global_
# The expert's update: MHCA(F_ego, F_expert, F_expert) followed by a pre-norm FFN (4d wide) on
# F_ego + MHCA (the default) against the MHCA output alone (`model.expert_ffn=false`: the paper's eq.
# interaction to the letter). The FFN is about 15 % of the model's forward (issue 15, item 4); this
# checks what dropping it does to BC, DAgger and a short PPO run on the rule-driver scenarios. The
# recipe is token_mlp.yaml's, so the two read side by side. Result (docs/model.md): at full size the
# expert without the FFN collides more (63 % against 45 %), so the FFN stays the default.
experiment:
  name: expert_ffn
  title: "Expert update: MHCA only (paper) against MHCA + FFN"
  kind: sweep
  variants:
    expert-ffn: [model=expert, model.expert_ffn=true]
    paper-expert: [model=expert, model.expert_ffn=false]
  claims:
    - {id: expert_ffn_not_needed_ds, text: "the paper's expert (no FFN) drives at least as well as the expert with an FFN (driving score)",
       a: expert-ffn, b: paper-expert, metric: driving_score, better: higher}
    - {id: expert_ffn_not_needed_collisions, text: "the paper's expert (no FFN) collides no more than the expert with an FFN",
       a: expert-ffn, b: paper-expert, metric: collision, better: lower}
recipe:
  data:
    collect: {scenarios: [highway, merge, two-way, emergency-brake], episodes: 15, per_group: false}
  ppo:
    scenarios: [highway, merge, two-way, emergency-brake]
  eval:
    splits:
      heldout: {scenarios: [highway, merge, two-way, emergency-brake]}
sizes:
  smoke:
    variants: [expert-ffn, paper-expert]
  reduced:
    seeds: [0, 1, 2]
    recipe:
      bc: {train: {epochs: 6}}
      dagger: {rounds: 2, episodes: 4, epochs: 1}
      ppo: {total_frames: 8192}
      eval:
        splits:
          heldout: {episodes: 15}
  full:
    seeds: [0, 1, 2]
    recipe:
      ppo: {total_frames: 8192}
