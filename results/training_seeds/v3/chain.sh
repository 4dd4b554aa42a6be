#!/usr/bin/env bash
# Issue 13: the eb2 recipe on today's definitions and teacher (highway-dense set speeds, exit / intersection search),
# seed $1, frozen worktree of the commit after 0ee8435 (resumable: rerun with resume=true).
S=$1; RESUME=${2:-false}
cd /work/wt_v3 && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/wt_v3
R=/work/main/runs/v3
DATA="data.path=[data/all8_teacher_g100,data/all8_teacher_g100_s2000,data/eb_v2_s0,data/eb_v2_s2000,data/intersection_v2_s0,data/intersection_v2_s2000,data/exit_v2_s0,data/exit_v2_s2000,data/hd_v2_s0,data/hd_v2_s2000]"
date +%s > $R/bc_s$S.start
python trainers/bc.py recipe=bc_all_scenarios_teacher model=expert seed=$S "$DATA" \
  data.drop_stale_scenarios=true run_dir=$R/expert-ads-s$S num_threads=1 dagger.workers=1 dagger.eval_workers=1 resume=$RESUME \
  logger.progress_bar=false > $R/bc_s$S.log 2>&1
echo $? > $R/bc_s$S.rc; date +%s > $R/bc_s$S.end
expertad-eval-env --checkpoint $R/expert-ads-s$S/checkpoints/dagger_check_0.pt $R/expert-ads-s$S/checkpoints/dagger_check_4.pt \
  --labels expert-ads-v3-s$S:bc expert-ads-v3-s$S:bc+dagger --episodes 50 --seed 1000 --workers 1 \
  --json $R/eval_s$S.json --markdown $R/eval_s$S.md > $R/eval_s$S.log 2>&1
date +%s > $R/eval_s$S.end
