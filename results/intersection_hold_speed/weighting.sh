#!/usr/bin/env bash
# Issue 13: the intersection student of scaling.sh (250 hold-speed episodes, 40 BC epochs) with the
# class-balanced action loss (loss.action_weighting=balanced: SLOWER is 11 % of the labels, IDLE 82 %),
# seeds 1 and 2; the same 50 test episodes. Frozen worktree /work/wt_s6 (9c3f0f1).
cd /work/wt_s6 && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/wt_s6
R=/work/main/runs/ihs; OUT=/work/main/results/intersection_hold_speed
for S in 1 2; do
  if [ ! -f $R/hs250bal_s$S.end ]; then
    date +%s > $R/hs250bal_s$S.start
    python trainers/bc.py recipe=bc_all_scenarios_teacher model=expert seed=$S loss.action_weighting=balanced \
      "data.path=[data/intersection_hs_s0,data/intersection_hs_s2000,data/intersection_hs_s4000]" train.epochs=40 \
      dagger.rounds=0 run_dir=$R/hs250bal-s$S num_threads=1 logger.progress_bar=false > $R/hs250bal_s$S.log 2>&1
    echo $? > $R/hs250bal_s$S.rc; date +%s > $R/hs250bal_s$S.end
  fi
  [ -f $OUT/hs250bal_s$S.json ] && continue
  date +%s > $R/eval_hs250bal_s$S.start
  expertad-eval-env --checkpoint $R/hs250bal-s$S/checkpoints/last.pt --labels int-only-hs250-balanced-s$S --scenarios intersection \
    --episodes 50 --seed 1000 --workers 1 --json $OUT/hs250bal_s$S.json --markdown $OUT/hs250bal_s$S.md > $R/eval_hs250bal_s$S.log 2>&1
  date +%s > $R/eval_hs250bal_s$S.end
done
