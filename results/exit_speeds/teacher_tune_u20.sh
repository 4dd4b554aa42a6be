#!/usr/bin/env bash
# exit: set speeds [0..30], 25 s, ends at the goal, search lane_urgency 20 (was 40): the teacher on 10 tuning seeds (5000-), 1 worker.
cd /work/wt_exit_u20 && . /work/main/.venv/bin/activate && export PYTHONPATH=/work/wt_exit_u20
R=/work/main/runs/exit_speeds
date +%s > $R/teacher_tune_u20.start
OMP_NUM_THREADS=1 expertad-eval-env --policy demonstrator --demonstrator-kind teacher --scenarios exit --episodes 10 --seed 5000 --workers 1 \
  --json $R/teacher_tune_u20.json --markdown $R/teacher_tune_u20.md > $R/teacher_tune_u20.log 2>&1
echo $? > $R/teacher_tune_u20.rc; date +%s > $R/teacher_tune_u20.end
