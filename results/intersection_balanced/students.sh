#!/usr/bin/env bash
# Issue 13: the 1 000-episode intent students with a class-balanced action CE (loss.action_weighting=balanced,
# power $2, default 1). Their data is 81 % IDLE, 8 % FASTER, 10 % SLOWER; the unweighted students agree with the
# teacher on 0.87 of the validation decisions, and their crashes follow an IDLE where the teacher braked
# (results/intersection_crashes). The recipe of results/intersection_hidden_state/scaling1000.sh otherwise
# (Expert-ADS, 40 BC epochs, last.pt), seeds $1 (default "1 2"); test seeds 1000-1049, paired with the
# unweighted student of the same seed. Frozen worktree /work/wt_s9.
. /work/main/.venv/bin/activate
cd /work/wt_s9; export PYTHONPATH=/work/wt_s9
SEEDS=${1:-1 2}; P=${2:-1}; TAG=bal$P
R=/work/main/runs/ibal; D=/work/main/data; OUT=/work/main/results/intersection_balanced
BASE=/work/main/results/intersection_hidden_state; mkdir -p $R
DATA="[$D/intersection_intent_s0,$D/intersection_intent_s2000,$D/intersection_intent_s4000,$D/intersection_intent_s6000,$D/intersection_intent_s8000]"
for S in $SEEDS; do
  if [ ! -f $R/${TAG}_s$S.end ]; then
    date +%s > $R/${TAG}_s$S.start
    python trainers/bc.py recipe=bc_all_scenarios_teacher model=expert seed=$S "data.path=$DATA" train.epochs=40 \
      dagger.rounds=0 loss.action_weighting=balanced loss.action_weighting_power=$P run_dir=$R/$TAG-s$S \
      num_threads=${THREADS:-1} logger.progress_bar=false > $R/${TAG}_s$S.log 2>&1
    echo $? > $R/${TAG}_s$S.rc; date +%s > $R/${TAG}_s$S.end
  fi
  if [ ! -f $OUT/${TAG}_s$S.json ]; then
    date +%s > $R/eval_${TAG}_s$S.start
    expertad-eval-env --checkpoint $R/$TAG-s$S/checkpoints/last.pt --labels int-only-intent1000-$TAG-s$S \
      --scenarios intersection --episodes 50 --seed 1000 --workers 1 --json $OUT/${TAG}_s$S.json \
      --markdown $OUT/${TAG}_s$S.md > $R/eval_${TAG}_s$S.log 2>&1
    date +%s > $R/eval_${TAG}_s$S.end
  fi
  [ -f $OUT/pairs_${TAG}_s$S.json ] || python -m trainers.evaluation.compare $BASE/intent1000_s$S.json $OUT/${TAG}_s$S.json \
    --pair int-only-intent1000-s$S int-only-intent1000-$TAG-s$S --markdown $OUT/pairs_${TAG}_s$S.md --json $OUT/pairs_${TAG}_s$S.json
done
date +%s > $R/${TAG}_all.end
