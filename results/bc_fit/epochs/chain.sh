#!/usr/bin/env bash
# Issue 13: is BC under-trained? The v3 recipe's data and seed 1, plain BC (no DAgger), trained to
# 40, 60 and 80 epochs in one run (resumed), each stage's last.pt kept; frozen worktree /work/wt_v3.
cd /work/wt_v3 && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/wt_v3
R=/work/main/runs/epochs
DATA="data.path=[data/all8_teacher_g100,data/all8_teacher_g100_s2000,data/eb_v2_s0,data/eb_v2_s2000,data/intersection_v2_s0,data/intersection_v2_s2000,data/exit_v2_s0,data/exit_v2_s2000,data/hd_v2_s0,data/hd_v2_s2000]"
RESUME=false
for E in 40 60 80; do
  [ -f $R/epoch$E.pt ] && { RESUME=true; continue; }
  date +%s > $R/bc_e$E.start
  python trainers/bc.py recipe=bc_all_scenarios_teacher model=expert seed=1 "$DATA" data.drop_stale_scenarios=true \
    train.epochs=$E dagger.rounds=0 run_dir=$R/expert-ads-s1 num_threads=1 resume=$RESUME logger.progress_bar=false > $R/bc_e$E.log 2>&1
  echo $? > $R/bc_e$E.rc; date +%s > $R/bc_e$E.end
  cp $R/expert-ads-s1/checkpoints/last.pt $R/epoch$E.pt
  RESUME=true
done
