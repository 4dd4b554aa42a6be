#!/usr/bin/env bash
# exit with set speeds [0, 6, 12, 18, 24, 30] and duration 25 s: the teacher on 10 tuning seeds (5000-), 1 worker.
cd /work/wt_exit && . /work/main/.venv/bin/activate && export PYTHONPATH=/work/wt_exit
R=/work/main/runs/exit_speeds
date +%s > $R/teacher_tune_d25.start
OMP_NUM_THREADS=1 expertad-eval-env --policy demonstrator --demonstrator-kind teacher --scenarios exit --episodes 10 --seed 5000 --workers 1 \
  --json $R/teacher_tune_d25.json --markdown $R/teacher_tune_d25.md > $R/teacher_tune_d25.log 2>&1
echo $? > $R/teacher_tune_d25.rc; date +%s > $R/teacher_tune_d25.end
