#!/usr/bin/env bash
# Issue 13: three teacher sets, plain BC to 60 epochs, seed 1: resumed from v4's last.pt at epoch 20
# (the state after its closed-loop check 0, copied to runs/v4/e60/checkpoints/last.pt), no DAgger.
# Resumable: rerun this script. Then evaluates last.pt (2 workers).
cd /work/wt_v3 && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/wt_v3
R=/work/main/runs/v4
SET3=data/set3_emergency-brake_s4000,data/set3_highway-dense_s4000,data/set3_roundabout_s4000,data/set3_intersection_s4000,data/set3_exit_s4000,data/set3_highway_s4000,data/set3_two-way_s4000,data/set3_merge_s4000
DATA="data.path=[data/all8_teacher_g100,data/all8_teacher_g100_s2000,data/eb_v2_s0,data/eb_v2_s2000,data/intersection_v2_s0,data/intersection_v2_s2000,data/exit_v2_s0,data/exit_v2_s2000,data/hd_v2_s0,data/hd_v2_s2000,$SET3]"
date +%s >> $R/e60.start
python trainers/bc.py recipe=bc_all_scenarios_teacher model=expert seed=1 "$DATA" data.drop_stale_scenarios=true \
  train.epochs=60 dagger.rounds=0 run_dir=$R/e60 num_threads=1 resume=true logger.progress_bar=false >> $R/e60.log 2>&1
echo $? > $R/e60.rc; date +%s >> $R/e60.end
expertad-eval-env --checkpoint $R/e60/checkpoints/last.pt --labels expert-ads-v4-s1:bc-e60 --episodes 50 --seed 1000 \
  --workers 2 --json $R/eval_e60.json --markdown $R/eval_e60.md > $R/eval_e60.log 2>&1
date +%s > $R/eval_e60.end
