# @package _global_
# tau table: the Perception Adapter's soft top-tau channel mass, tau in {d/8, d/4, d/2, d} at d_model = 64,
# and the Shannon (Lei et al., the paper) vs binary-entropy regulariser at tau = d/2.
experiment:
  name: tau
  title: "Perception Adapter: tau and the soft top-tau regulariser"
  kind: sweep
  variants:
    tau-d8: [model=expert, model.d_model=64, model.tau=8]
    tau-d4: [model=expert, model.d_model=64, model.tau=16]
    tau-d2: [model=expert, model.d_model=64, model.tau=32]
    tau-d: [model=expert, model.d_model=64, model.tau=64]
    tau-d2-binary: [model=expert, model.d_model=64, model.tau=32, model.pa_regularizer=binary]
  claims:
    - {id: half_beats_eighth, text: "tau = d/2 beats tau = d/8 (driving score)", a: tau-d8, b: tau-d2,
       metric: driving_score, better: higher}
    - {id: half_beats_quarter, text: "tau = d/2 beats tau = d/4 (driving score)", a: tau-d4, b: tau-d2,
       metric: driving_score, better: higher}
    - {id: half_beats_full, text: "tau = d/2 beats tau = d (driving score)", a: tau-d, b: tau-d2,
       metric: driving_score, better: higher}
    - {id: shannon_vs_binary, text: "the Shannon regulariser beats the binary one (driving score)",
       a: tau-d2-binary, b: tau-d2, metric: driving_score, better: higher}
  # "tau = d/2 is best" holds when the first three hold (docs/experiments.md)
  compound:
    - {id: half_is_best, text: "tau = d/2 is the best tau", all_of: [half_beats_eighth, half_beats_quarter, half_beats_full]}
sizes:
  smoke:
    variants: [tau-d2, tau-d]
