#!/usr/bin/env bash
# waits for both collections, then the new arm's two seeds side by side, then the teacher on the test seeds.
R=/work/main/runs/exit_speeds
while [ ! -f $R/collect_s0.end ] || [ ! -f $R/collect_s2000.end ]; do sleep 20; done
bash $R/learn.sh new 1 & bash $R/learn.sh new 2 & wait
cd /work/wt_exit && . /work/main/.venv/bin/activate && export PYTHONPATH=/work/wt_exit
date +%s > $R/teacher_test.start
OMP_NUM_THREADS=1 expertad-eval-env --policy demonstrator --demonstrator-kind teacher --scenarios exit --episodes 50 --seed 1000 --workers 2 \
  --json $R/teacher_test.json --markdown $R/teacher_test.md > $R/teacher_test.log 2>&1
date +%s > $R/teacher_test.end
