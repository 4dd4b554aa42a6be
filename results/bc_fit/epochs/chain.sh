#!/usr/bin/env bash
# Issue 13: is BC under-trained? The v3 recipe's data, plain BC (no DAgger), seed $1, trained in one run
# and stopped at each of the epoch counts $2 (resumed in between), each stage's last.pt kept as
# epochE.pt; frozen worktree /work/wt_v3. Resumable: a third argument `true` continues the run.
#   seed 1: RUN_ROOT=/work/main/runs/epochs bash chain.sh 1 "40 60 80"
#   seed 2: bash chain.sh 2 60                       (run root runs/epochs_s2)
S=$1; EPOCHS=$2; RESUME=${3:-false}
cd /work/wt_v3 && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/wt_v3
R=${RUN_ROOT:-/work/main/runs/epochs_s$S}
DATA="data.path=[data/all8_teacher_g100,data/all8_teacher_g100_s2000,data/eb_v2_s0,data/eb_v2_s2000,data/intersection_v2_s0,data/intersection_v2_s2000,data/exit_v2_s0,data/exit_v2_s2000,data/hd_v2_s0,data/hd_v2_s2000]"
for E in $EPOCHS; do
  [ -f $R/epoch$E.pt ] && { RESUME=true; continue; }
  date +%s > $R/bc_e$E.start
  python trainers/bc.py recipe=bc_all_scenarios_teacher model=expert seed=$S "$DATA" data.drop_stale_scenarios=true \
    train.epochs=$E dagger.rounds=0 run_dir=$R/expert-ads-s$S num_threads=1 resume=$RESUME logger.progress_bar=false > $R/bc_e$E.log 2>&1
  echo $? > $R/bc_e$E.rc; date +%s > $R/bc_e$E.end
  cp $R/expert-ads-s$S/checkpoints/last.pt $R/epoch$E.pt
  RESUME=true
done
