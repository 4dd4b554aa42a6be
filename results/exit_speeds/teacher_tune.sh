#!/usr/bin/env bash
# The teacher on the 10 tuning seeds 5000-5009 of exit, 1 worker, under the definition of worktree $1;
# writes $2.json / $2.md here. The variants of README.md section 3 ran as:
#   /work/wt_v3 teacher_tune_old                  today's definition (commit 0c8fd56)
#   (candidate_definition.diff, step by step)     teacher_tune (set speeds only), teacher_tune_d25 (+ 25 s),
#                                                 teacher_tune_d25_end (+ ends at goal), teacher_tune_u20 (+ lane_urgency 20)
WT=$1; NAME=$2
cd "$WT" && . /work/main/.venv/bin/activate && export PYTHONPATH="$WT"
R=/work/main/results/exit_speeds
date +%s > "$R/$NAME.start"
OMP_NUM_THREADS=1 expertad-eval-env --policy demonstrator --demonstrator-kind teacher --scenarios exit --episodes 10 --seed 5000 --workers 1 \
  --json "$R/$NAME.json" --markdown "$R/$NAME.md"
date +%s > "$R/$NAME.end"
