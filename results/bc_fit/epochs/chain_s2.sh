#!/usr/bin/env bash
# Issue 13: the 60-epoch result of runs/epochs (seed 1) for seed 2: the v3 recipe's data, plain BC (no DAgger),
# 60 epochs; frozen worktree /work/wt_v3. Resumable: chain.sh true.
cd /work/wt_v3 && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/wt_v3
R=/work/main/runs/epochs_s2
DATA="data.path=[data/all8_teacher_g100,data/all8_teacher_g100_s2000,data/eb_v2_s0,data/eb_v2_s2000,data/intersection_v2_s0,data/intersection_v2_s2000,data/exit_v2_s0,data/exit_v2_s2000,data/hd_v2_s0,data/hd_v2_s2000]"
RESUME=${1:-false}
for E in 60; do
  [ -f $R/epoch$E.pt ] && { RESUME=true; continue; }
  date +%s > $R/bc_e$E.start
  python trainers/bc.py recipe=bc_all_scenarios_teacher model=expert seed=2 "$DATA" data.drop_stale_scenarios=true \
    train.epochs=$E dagger.rounds=0 run_dir=$R/expert-ads-s2 num_threads=1 resume=$RESUME logger.progress_bar=false > $R/bc_e$E.log 2>&1
  echo $? > $R/bc_e$E.rc; date +%s > $R/bc_e$E.end
  cp $R/expert-ads-s2/checkpoints/last.pt $R/epoch$E.pt
  RESUME=true
done
