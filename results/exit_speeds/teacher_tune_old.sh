#!/usr/bin/env bash
# exit as defined before (set speeds [18, 24, 30], 18 s): the teacher on the same 10 tuning seeds (5000-), 1 worker.
cd /work/wt_v3 && . /work/main/.venv/bin/activate && export PYTHONPATH=/work/wt_v3
R=/work/main/runs/exit_speeds
date +%s > $R/teacher_tune_old.start
OMP_NUM_THREADS=1 expertad-eval-env --policy demonstrator --demonstrator-kind teacher --scenarios exit --episodes 10 --seed 5000 --workers 1 \
  --json $R/teacher_tune_old.json --markdown $R/teacher_tune_old.md > $R/teacher_tune_old.log 2>&1
echo $? > $R/teacher_tune_old.rc; date +%s > $R/teacher_tune_old.end
