# @package _global_
# Top-N table: how many of the 8 experts each decision uses.
experiment:
  name: top_k
  title: "Top-k of 8 experts"
  kind: sweep
  variants:
    top-1: [model=expert, model.top_k=1]
    top-2: [model=expert, model.top_k=2]
    top-4: [model=expert, model.top_k=4]
    top-8: [model=expert, model.top_k=8]
  claims:
    - {id: top4_beats_top8_ds, text: "top-4 of 8 experts beats top-8 (driving score)",
       a: top-8, b: top-4, metric: driving_score, better: higher}
    - {id: top4_beats_top8_collisions, text: "top-4 of 8 experts collides less than top-8",
       a: top-8, b: top-4, metric: collision, better: lower}
sizes:
  smoke:
    variants: [top-4, top-8]
