# @package _global_
# The expert's modality embedding: the paper's F_expert = Norm(FC(x)) (eq. interaction) against the
# same with a per-token MLP (the expert before 2026-12-20, and of the shipped checkpoints). The token
# MLP was about a third of a PPO update's compute (issue 15, item 4); this checks what dropping it
# does to BC, DAgger and a short PPO run on the rule-driver scenarios. Both variants keep the FFN
# after the expert's MHCA (`model.expert_ffn=true`), as they had when results/token_mlp* were
# measured; experiment=expert_ffn is the next step (dropping the FFN too).
experiment:
  name: token_mlp
  title: "Expert embedding: Norm(FC(x)) (paper) against + token MLP"
  kind: sweep
  variants:
    token-mlp: [model=expert, model.expert_token_mlp=true, model.expert_ffn=true]
    paper-expert: [model=expert, model.expert_ffn=true]
  claims:
    - {id: token_mlp_not_needed_ds, text: "the paper's expert drives at least as well as the token-MLP expert (driving score)",
       a: token-mlp, b: paper-expert, metric: driving_score, better: higher}
    - {id: token_mlp_not_needed_collisions, text: "the paper's expert collides no more than the token-MLP expert",
       a: token-mlp, b: paper-expert, metric: collision, better: lower}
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
    variants: [token-mlp, paper-expert]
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
