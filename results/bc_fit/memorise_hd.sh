#!/usr/bin/env bash
# Issue 13: can the BC student memorise highway-dense's teacher labels? 2 x 33 episodes, 150 epochs, seed 1.
cd /work/wt_v3 && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/wt_v3
R=/work/main/runs/memo
date +%s > $R/bc.start
python trainers/bc.py recipe=bc_all_scenarios_teacher model=expert seed=1 "data.path=[data/hd_v2_s0,data/hd_v2_s2000]" \
  train.epochs=150 dagger.rounds=0 run_dir=$R/hd num_threads=1 logger.progress_bar=false > $R/bc.log 2>&1
echo $? > $R/bc.rc; date +%s > $R/bc.end
