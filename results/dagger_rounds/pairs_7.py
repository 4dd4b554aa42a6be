"""Paired comparison over the scenarios whose definition did not change on 2026-12-20 (all but
emergency-brake): the 4-round checks were evaluated before the set-speed fix, the 7- and 10-round
checks after it.   python results/dagger_rounds/pairs_7.py"""
import json

from trainers.evaluation.metrics import EpisodeRecord, paired_comparison

files = {"results/bc_more_data/eval_bc_s1.json": None, "results/dagger_rounds/eval.json": None}
records = {}
for path in files:
    for label, pol in json.load(open(path))["policies"].items():
        records[label] = [EpisodeRecord.from_dict(r) for r in pol["episode_records"] if r["scenario"] != "emergency-brake"]
for a, b in [("expert-ads-2x-s1:bc", "expert-ads-2x-s1:bc+dagger10"), ("expert-ads-2x-s1:bc+dagger", "expert-ads-2x-s1:bc+dagger10"),
             ("expert-ads-2x-s1:bc+dagger7", "expert-ads-2x-s1:bc+dagger10")]:
    c = paired_comparison(records[a], records[b])
    col = c["collision"]
    print(f"{a} -> {b}: {c['pairs']} pairs, collisions {sum(r.crashed for r in records[a]) / len(records[a]):.1%} -> "
          f"{sum(r.crashed for r in records[b]) / len(records[b]):.1%}, diff {col['mean_diff']:+.3f} "
          f"[{col['mean_diff_ci'][0]:+.3f}, {col['mean_diff_ci'][1]:+.3f}] p {col['p_value']:.3f}; "
          f"DS diff {c['driving_score']['mean_diff']:+.3f} p {c['driving_score']['p_value']:.3f}")
