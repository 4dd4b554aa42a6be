#!/usr/bin/env bash
# Issue 13: 150 more intent-observed teacher episodes (seeds 4000-4149, as results/intersection_hold_speed/scaling.sh),
# so 250 in all; then the same students on all 250 (students.sh intent250 s4000 hs250), paired with that README's
# 250-episode hold-speed students. Frozen worktree /work/wt_s7b.
. /work/main/.venv/bin/activate
cd /work/wt_s7b; export PYTHONPATH=/work/wt_s7b
R=/work/main/runs/intent; D=/work/main/data
if [ ! -f $D/intersection_intent_s4000/manifest.json ]; then
  date +%s > $R/collect_s4000.start
  expertad-collect --scenario intersection --episodes 150 --seed 4000 --workers 2 --demonstrator teacher \
    --agent-intent --out $D/intersection_intent_s4000 > $R/collect_s4000.log 2>&1
  date +%s > $R/collect_s4000.end
fi
bash /work/main/results/intersection_intent/students.sh intent250 s4000 hs250
