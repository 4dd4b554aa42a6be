#!/usr/bin/env bash
# The rule-where-safe highway-dense teacher (tolerance 1000 m) on configurations nobody tuned on, seeds 3000-3009.
cd /work/main && . .venv/bin/activate
date +%s > runs/hd_rws_robust.start
for o in '{"lanes_count": 2}' '{"lanes_count": 3}' '{"lanes_count": 5}' '{"vehicles_density": 0.8}'; do
  python results/teacher/hd_rule_where_safe/tune.py 3000:3010 '{"t1000": {"tolerance": 1000}}' "$o" >> runs/hd_rws_robust.log 2>&1
done
date +%s > runs/hd_rws_robust.end
