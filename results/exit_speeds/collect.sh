#!/usr/bin/env bash
# exit under the candidate definition (set speeds [0..30], 25 s, ends at the goal; search as before):
# 33 teacher episodes from seed $1, 1 worker, frozen worktree /work/wt_exit.
S=$1
cd /work/wt_exit && . /work/main/.venv/bin/activate && export PYTHONPATH=/work/wt_exit
R=/work/main/runs/exit_speeds
date +%s > $R/collect_s$S.start
OMP_NUM_THREADS=1 expertad-collect --scenario exit --episodes 33 --seed $S --out data/exit_new33_s$S --workers 1 --demonstrator teacher > $R/collect_s$S.log 2>&1
echo $? > $R/collect_s$S.rc; date +%s > $R/collect_s$S.end
