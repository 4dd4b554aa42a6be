#!/usr/bin/env bash
# Issue 13: 150 more intent-observed teacher episodes (seeds 4000-4149, as results/intersection_hold_speed/scaling.sh),
# so 250 in all; the same students (40 BC epochs, seeds 1 and 2), paired with that README's 250-episode
# hold-speed students (hs250_s$S.json). Frozen worktree /work/wt_s7b.
. /work/main/.venv/bin/activate
cd /work/wt_s7b; export PYTHONPATH=/work/wt_s7b
R=/work/main/runs/intent; OUT=/work/main/results/intersection_intent; HS=/work/main/results/intersection_hold_speed
D=/work/main/data
if [ ! -f $D/intersection_intent_s4000/manifest.json ]; then
  date +%s > $R/collect_s4000.start
  expertad-collect --scenario intersection --episodes 150 --seed 4000 --workers 2 --demonstrator teacher \
    --agent-intent --out $D/intersection_intent_s4000 > $R/collect_s4000.log 2>&1
  date +%s > $R/collect_s4000.end
fi
DATA="[$D/intersection_intent_s0,$D/intersection_intent_s2000,$D/intersection_intent_s4000]"
for S in 1 2; do
  if [ ! -f $R/intent250_s$S.end ]; then
    date +%s > $R/intent250_s$S.start
    python trainers/bc.py recipe=bc_all_scenarios_teacher model=expert seed=$S "data.path=$DATA" train.epochs=40 \
      dagger.rounds=0 run_dir=$R/intent250-s$S num_threads=1 logger.progress_bar=false > $R/intent250_s$S.log 2>&1
    echo $? > $R/intent250_s$S.rc; date +%s > $R/intent250_s$S.end
  fi
  if [ ! -f $OUT/intent250_s$S.json ]; then
    date +%s > $R/eval_intent250_s$S.start
    expertad-eval-env --checkpoint $R/intent250-s$S/checkpoints/last.pt --labels int-only-intent250-s$S --scenarios intersection \
      --episodes 50 --seed 1000 --workers 1 --json $OUT/intent250_s$S.json --markdown $OUT/intent250_s$S.md > $R/eval_intent250_s$S.log 2>&1
    date +%s > $R/eval_intent250_s$S.end
  fi
  [ -f $OUT/pairs250_s$S.json ] || python -m trainers.evaluation.compare $HS/hs250_s$S.json $OUT/intent250_s$S.json \
    --pair int-only-hs250-s$S int-only-intent250-s$S --markdown $OUT/pairs250_s$S.md --json $OUT/pairs250_s$S.json
done
