#!/usr/bin/env bash
# exit: set speeds [0..30], 25 s, episode ends at the goal: the teacher on 10 tuning seeds (5000-), 1 worker.
cd /work/wt_exit && . /work/main/.venv/bin/activate && export PYTHONPATH=/work/wt_exit
R=/work/main/runs/exit_speeds
date +%s > $R/teacher_tune_d25_end.start
OMP_NUM_THREADS=1 expertad-eval-env --policy demonstrator --demonstrator-kind teacher --scenarios exit --episodes 10 --seed 5000 --workers 1 \
  --json $R/teacher_tune_d25_end.json --markdown $R/teacher_tune_d25_end.md > $R/teacher_tune_d25_end.log 2>&1
echo $? > $R/teacher_tune_d25_end.rc; date +%s > $R/teacher_tune_d25_end.end
