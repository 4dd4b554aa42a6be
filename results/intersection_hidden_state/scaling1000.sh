#!/usr/bin/env bash
# Issue 13: the next point of scaling.sh: 550 more intent-observed teacher episodes (seeds 8000-8549), 1 000 in
# all; the same students (Expert-ADS, 40 BC epochs, seeds 1 and 2), 50 intersection test episodes (1000-1049),
# paired with the 450-episode students. Frozen worktree /work/wt_s8 (47247c8).
. /work/main/.venv/bin/activate
cd /work/wt_s8; export PYTHONPATH=/work/wt_s8
R=/work/main/runs/scaling; D=/work/main/data; OUT=/work/main/results/intersection_hidden_state
mkdir -p $R
if [ ! -f $D/intersection_intent_s8000/manifest.json ]; then
  date +%s > $R/collect_s8000.start
  expertad-collect --scenario intersection --episodes 550 --seed 8000 --workers 2 --demonstrator teacher \
    --agent-intent --out $D/intersection_intent_s8000 > $R/collect_s8000.log 2>&1
  echo $? > $R/collect_s8000.rc; date +%s > $R/collect_s8000.end
fi
DATA="[$D/intersection_intent_s0,$D/intersection_intent_s2000,$D/intersection_intent_s4000,$D/intersection_intent_s6000,$D/intersection_intent_s8000]"
for S in ${SEEDS:-1 2}; do
  if [ ! -f $R/bc1000_s$S.end ]; then
    date +%s > $R/bc1000_s$S.start
    python trainers/bc.py recipe=bc_all_scenarios_teacher model=expert seed=$S "data.path=$DATA" train.epochs=40 \
      dagger.rounds=0 run_dir=$R/intent1000-s$S num_threads=2 logger.progress_bar=false > $R/bc1000_s$S.log 2>&1
    echo $? > $R/bc1000_s$S.rc; date +%s > $R/bc1000_s$S.end
  fi
  [ -f $OUT/intent1000_s$S.json ] || expertad-eval-env --checkpoint $R/intent1000-s$S/checkpoints/last.pt \
    --labels int-only-intent1000-s$S --scenarios intersection --episodes 50 --seed 1000 --workers 2 \
    --json $OUT/intent1000_s$S.json --markdown $OUT/intent1000_s$S.md > $R/eval1000_s$S.log 2>&1
  [ -f $OUT/pairs1000_s$S.json ] || python -m trainers.evaluation.compare $OUT/intent450_s$S.json $OUT/intent1000_s$S.json \
    --pair int-only-intent450-s$S int-only-intent1000-s$S --markdown $OUT/pairs1000_s$S.md --json $OUT/pairs1000_s$S.json
done
date +%s > $R/all1000.end
