#!/usr/bin/env bash
# Issue 13: does more intersection data help its student? 150 more hold-speed teacher episodes (seeds 4000-4149,
# data/intersection_hs_s4000, 2 workers), then students.sh's recipe (Expert-ADS, 40 BC epochs, seeds 1 and 2)
# on all 250 episodes, and the same 50 intersection test episodes; frozen worktree /work/wt_s6 (9c3f0f1).
cd /work/wt_s6 && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/wt_s6
R=/work/main/runs/ihs; OUT=/work/main/results/intersection_hold_speed
if [ ! -f data/intersection_hs_s4000/manifest.json ]; then
  date +%s > $R/collect_s4000.start
  expertad-collect --scenario intersection --episodes 150 --seed 4000 --workers 2 --demonstrator teacher \
    --out data/intersection_hs_s4000 > $R/collect_s4000.log 2>&1
  echo $? > $R/collect_s4000.rc; date +%s > $R/collect_s4000.end
fi
for S in 1 2; do
  if [ ! -f $R/hs250_s$S.end ]; then
    date +%s > $R/hs250_s$S.start
    python trainers/bc.py recipe=bc_all_scenarios_teacher model=expert seed=$S \
      "data.path=[data/intersection_hs_s0,data/intersection_hs_s2000,data/intersection_hs_s4000]" train.epochs=40 \
      dagger.rounds=0 run_dir=$R/hs250-s$S num_threads=1 logger.progress_bar=false > $R/hs250_s$S.log 2>&1
    echo $? > $R/hs250_s$S.rc; date +%s > $R/hs250_s$S.end
  fi
  [ -f $OUT/hs250_s$S.json ] && continue
  date +%s > $R/eval_hs250_s$S.start
  expertad-eval-env --checkpoint $R/hs250-s$S/checkpoints/last.pt --labels int-only-hs250-s$S --scenarios intersection \
    --episodes 50 --seed 1000 --workers 1 --json $OUT/hs250_s$S.json --markdown $OUT/hs250_s$S.md > $R/eval_hs250_s$S.log 2>&1
  date +%s > $R/eval_hs250_s$S.end
done
