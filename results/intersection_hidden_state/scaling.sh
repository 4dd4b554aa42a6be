#!/usr/bin/env bash
# Issue 13: with the intent the observation determines the teacher's labels (hidden_dependence.py), so is it
# data? 200 more intent-observed teacher episodes (seeds 6000-6199), 450 in all with results/intersection_intent's
# 250 (seeds 0-49, 2000-2049, 4000-4149); Expert-ADS, 40 BC epochs (the recipe of results/intersection_intent
# students.sh), seeds 1 and 2; 50 intersection test episodes (1000-1049), paired with the 250-episode students.
# Frozen worktree /work/wt_s8 (47247c8).
. /work/main/.venv/bin/activate
cd /work/wt_s8; export PYTHONPATH=/work/wt_s8
R=/work/main/runs/scaling; D=/work/main/data; OUT=/work/main/results/intersection_hidden_state
PREV=/work/main/results/intersection_intent
mkdir -p $R
if [ ! -f $D/intersection_intent_s6000/manifest.json ]; then
  date +%s > $R/collect_s6000.start
  expertad-collect --scenario intersection --episodes 200 --seed 6000 --workers 2 --demonstrator teacher \
    --agent-intent --out $D/intersection_intent_s6000 > $R/collect_s6000.log 2>&1
  echo $? > $R/collect_s6000.rc; date +%s > $R/collect_s6000.end
fi
DATA="[$D/intersection_intent_s0,$D/intersection_intent_s2000,$D/intersection_intent_s4000,$D/intersection_intent_s6000]"
for S in ${SEEDS:-1 2}; do
  if [ ! -f $R/bc_s$S.end ]; then
    date +%s > $R/bc_s$S.start
    python trainers/bc.py recipe=bc_all_scenarios_teacher model=expert seed=$S "data.path=$DATA" train.epochs=40 \
      dagger.rounds=0 run_dir=$R/intent450-s$S num_threads=2 logger.progress_bar=false > $R/bc_s$S.log 2>&1
    echo $? > $R/bc_s$S.rc; date +%s > $R/bc_s$S.end
  fi
  [ -f $OUT/intent450_s$S.json ] || expertad-eval-env --checkpoint $R/intent450-s$S/checkpoints/last.pt \
    --labels int-only-intent450-s$S --scenarios intersection --episodes 50 --seed 1000 --workers 2 \
    --json $OUT/intent450_s$S.json --markdown $OUT/intent450_s$S.md > $R/eval_s$S.log 2>&1
  [ -f $OUT/pairs450_s$S.json ] || python -m trainers.evaluation.compare $PREV/intent250_s$S.json $OUT/intent450_s$S.json \
    --pair int-only-intent250-s$S int-only-intent450-s$S --markdown $OUT/pairs450_s$S.md --json $OUT/pairs450_s$S.json
done
date +%s > $R/all.end
