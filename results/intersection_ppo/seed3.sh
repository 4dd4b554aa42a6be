#!/usr/bin/env bash
# Issue 13: a third seed of the chain: the 1 000-episode intent student (the BC command of
# results/intersection_hidden_state/scaling1000.sh, seed 3), its test evaluation, then ppo.sh 3.
. /work/main/.venv/bin/activate
cd /work/wt_s9; export PYTHONPATH=/work/wt_s9
R=/work/main/runs/scaling; D=/work/main/data; BASE=/work/main/results/intersection_hidden_state; S=3
DATA="[$D/intersection_intent_s0,$D/intersection_intent_s2000,$D/intersection_intent_s4000,$D/intersection_intent_s6000,$D/intersection_intent_s8000]"
if [ ! -f $R/bc1000_s$S.end ]; then
  date +%s > $R/bc1000_s$S.start
  python trainers/bc.py recipe=bc_all_scenarios_teacher model=expert seed=$S "data.path=$DATA" train.epochs=40 \
    dagger.rounds=0 run_dir=$R/intent1000-s$S num_threads=2 logger.progress_bar=false > $R/bc1000_s$S.log 2>&1
  echo $? > $R/bc1000_s$S.rc; date +%s > $R/bc1000_s$S.end
fi
[ -f $BASE/intent1000_s$S.json ] || expertad-eval-env --checkpoint $R/intent1000-s$S/checkpoints/last.pt \
  --labels int-only-intent1000-s$S --scenarios intersection --episodes 50 --seed 1000 --workers 2 \
  --json $BASE/intent1000_s$S.json --markdown $BASE/intent1000_s$S.md > $R/eval1000_s$S.log 2>&1
bash /work/main/results/intersection_ppo/ppo.sh $S
