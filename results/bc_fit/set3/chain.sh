#!/usr/bin/env bash
# Issue 13: the v3 recipe (frozen worktree /work/wt_v3, 0c8fd56) with a third teacher set (first seed 4000)
# added, seed $1 (resumable: rerun with resume=true). Evaluates BC (dagger_check_0) as soon as it exists.
S=$1; RESUME=${2:-false}; THREADS=${3:-2}
cd /work/wt_v3 && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/wt_v3
R=/work/main/runs/v4
SET3=data/set3_emergency-brake_s4000,data/set3_highway-dense_s4000,data/set3_roundabout_s4000,data/set3_intersection_s4000,data/set3_exit_s4000,data/set3_highway_s4000,data/set3_two-way_s4000,data/set3_merge_s4000
DATA="data.path=[data/all8_teacher_g100,data/all8_teacher_g100_s2000,data/eb_v2_s0,data/eb_v2_s2000,data/intersection_v2_s0,data/intersection_v2_s2000,data/exit_v2_s0,data/exit_v2_s2000,data/hd_v2_s0,data/hd_v2_s2000,$SET3]"
date +%s > $R/bc_s$S.start
python trainers/bc.py recipe=bc_all_scenarios_teacher model=expert seed=$S "$DATA" \
  data.drop_stale_scenarios=true run_dir=$R/expert-ads-s$S num_threads=$THREADS dagger.workers=2 dagger.eval_workers=2 resume=$RESUME \
  logger.progress_bar=false > $R/bc_s$S.log 2>&1
echo $? > $R/bc_s$S.rc; date +%s > $R/bc_s$S.end
