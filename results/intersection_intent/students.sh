#!/usr/bin/env bash
# Issue 13: intersection-only students on the intent-observed teacher episodes (hold-speed teacher), the recipe of
# results/intersection_hold_speed/students.sh: Expert-ADS, 40 BC epochs, no DAgger, seeds 1 and 2; then 50
# intersection test episodes (seeds 1000-1049), paired with that README's students without the intent.
#   students.sh                      # 100 episodes (seeds 0-49, 2000-2049): intent_s*, paired with hs_s*
#   students.sh intent250 s4000 hs250   # + data/intersection_intent_s4000: intent250_s*, paired with hs250_s*
# Frozen worktree /work/wt_s7b.
TAG=${1:-intent}; EXTRA=${2:-}; BASE=${3:-hs}
. /work/main/.venv/bin/activate
cd /work/wt_s7b; export PYTHONPATH=/work/wt_s7b
R=/work/main/runs/intent; OUT=/work/main/results/intersection_intent; HS=/work/main/results/intersection_hold_speed
D=/work/main/data
DATA="$D/intersection_intent_s0,$D/intersection_intent_s2000"
[ -n "$EXTRA" ] && DATA="$DATA,$D/intersection_intent_$EXTRA"
PAIRS=pairs; [ "$TAG" != intent ] && PAIRS=pairs${TAG#intent}
for S in 1 2; do
  if [ ! -f $R/${TAG}_s$S.end ]; then
    date +%s > $R/${TAG}_s$S.start
    python trainers/bc.py recipe=bc_all_scenarios_teacher model=expert seed=$S "data.path=[$DATA]" train.epochs=40 \
      dagger.rounds=0 run_dir=$R/$TAG-s$S num_threads=1 logger.progress_bar=false > $R/${TAG}_s$S.log 2>&1
    echo $? > $R/${TAG}_s$S.rc; date +%s > $R/${TAG}_s$S.end
  fi
  if [ ! -f $OUT/${TAG}_s$S.json ]; then
    date +%s > $R/eval_${TAG}_s$S.start
    expertad-eval-env --checkpoint $R/$TAG-s$S/checkpoints/last.pt --labels int-only-$TAG-s$S --scenarios intersection \
      --episodes 50 --seed 1000 --workers 1 --json $OUT/${TAG}_s$S.json --markdown $OUT/${TAG}_s$S.md > $R/eval_${TAG}_s$S.log 2>&1
    date +%s > $R/eval_${TAG}_s$S.end
  fi
  [ -f $OUT/${PAIRS}_s$S.json ] || python -m trainers.evaluation.compare $HS/${BASE}_s$S.json $OUT/${TAG}_s$S.json \
    --pair int-only-$BASE-s$S int-only-$TAG-s$S --markdown $OUT/${PAIRS}_s$S.md --json $OUT/${PAIRS}_s$S.json
done
