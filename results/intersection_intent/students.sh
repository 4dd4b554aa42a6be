#!/usr/bin/env bash
# Issue 13: intersection alone, the same 2 x 50 teacher episodes as results/intersection_hold_speed/students.sh
# (hold-speed teacher, seeds 0-49 and 2000-2049), observed with the other vehicles' turn intent
# (data/intersection_intent_*); the same recipe: Expert-ADS, 40 BC epochs, no DAgger, seeds 1 and 2; then 50
# intersection test episodes (seeds 1000-1049), paired with that README's hold-speed students (hs_s$S.json).
# Frozen worktree /work/wt_s7b.
. /work/main/.venv/bin/activate
cd /work/wt_s7b; export PYTHONPATH=/work/wt_s7b
R=/work/main/runs/intent; OUT=/work/main/results/intersection_intent; HS=/work/main/results/intersection_hold_speed
DATA="[/work/main/data/intersection_intent_s0,/work/main/data/intersection_intent_s2000]"
for S in 1 2; do
  if [ ! -f $R/intent_s$S.end ]; then
    date +%s > $R/intent_s$S.start
    python trainers/bc.py recipe=bc_all_scenarios_teacher model=expert seed=$S "data.path=$DATA" train.epochs=40 \
      dagger.rounds=0 run_dir=$R/intent-s$S num_threads=1 logger.progress_bar=false > $R/intent_s$S.log 2>&1
    echo $? > $R/intent_s$S.rc; date +%s > $R/intent_s$S.end
  fi
  if [ ! -f $OUT/intent_s$S.json ]; then
    date +%s > $R/eval_intent_s$S.start
    expertad-eval-env --checkpoint $R/intent-s$S/checkpoints/last.pt --labels int-only-intent-s$S --scenarios intersection \
      --episodes 50 --seed 1000 --workers 1 --json $OUT/intent_s$S.json --markdown $OUT/intent_s$S.md > $R/eval_intent_s$S.log 2>&1
    date +%s > $R/eval_intent_s$S.end
  fi
  [ -f $OUT/pairs_s$S.json ] || python -m trainers.evaluation.compare $HS/hs_s$S.json $OUT/intent_s$S.json \
    --pair int-only-hs-s$S int-only-intent-s$S --markdown $OUT/pairs_s$S.md --json $OUT/pairs_s$S.json
done
