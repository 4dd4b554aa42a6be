# @package _global_
# Table 7: each part of Expert-ADS removed in turn.
experiment:
  name: ablation
  title: "Ablation: Expert-ADS without each of its parts"
  kind: sweep
  variants:
    expert-ads: [model=expert]
    no-pa: [model=expert, model.use_pa=false]
    no-router: [model=expert, model.use_router=false]
    dense-attention: [model=expert, model.sparse_attention=false]
    no-switch-loss: [model=expert, loss.switch_coeff=0]
    no-aux-losses: [model=expert, loss.prediction_coeff=0, loss.perception_coeff=0]
  claims:
    - {id: router_helps, text: "the router helps (vs all experts with equal weight)", a: no-router, b: expert-ads,
       metric: driving_score, better: higher}
    - {id: sparse_attention_helps, text: "sparse attention helps (vs dense attention in every expert)",
       a: dense-attention, b: expert-ads, metric: driving_score, better: higher}
    - {id: pa_helps, text: "the Perception Adapter helps", a: no-pa, b: expert-ads, metric: driving_score, better: higher}
    - {id: switch_loss_helps, text: "the switch loss helps", a: no-switch-loss, b: expert-ads, metric: driving_score,
       better: higher}
    - {id: aux_losses_help, text: "the prediction / perception losses help", a: no-aux-losses, b: expert-ads,
       metric: driving_score, better: higher}
sizes:
  smoke:
    variants: [expert-ads, no-router]
