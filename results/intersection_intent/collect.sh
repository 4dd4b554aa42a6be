#!/usr/bin/env bash
# Issue 13: intersection's teacher episodes with the other vehicles' turn intent in the observation
# (--agent-intent): the same seeds as results/intersection_hold_speed/collect.sh (0-49, 2000-2049), so the
# same teacher decisions (the teacher reads the simulator, not the observation); frozen worktree /work/wt_s7b.
cd /work/wt_s7b && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/wt_s7b
R=/work/main/runs/intent; D=/work/main/data
for S in 0 2000; do
  if [ ! -f $D/intersection_intent_s$S/manifest.json ]; then
    date +%s > $R/collect_s$S.start
    expertad-collect --scenario intersection --episodes 50 --seed $S --workers 2 --demonstrator teacher \
      --agent-intent --out $D/intersection_intent_s$S > $R/collect_s$S.log 2>&1
    date +%s > $R/collect_s$S.end
  fi
done
