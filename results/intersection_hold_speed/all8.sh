#!/usr/bin/env bash
# Issue 13: the all-scenario recipe of results/hd_rule_where_safe_students/all8.sh (60 plain BC epochs, its
# data list) with intersection relabelled by the hold-speed teacher (data/intersection_hs_* instead of
# data/intersection_v2_*), seed $1; frozen worktree /work/wt_s6 (9c3f0f1). Then the test seeds 1000-1049,
# 50 per scenario, beside results/hd_rule_where_safe_students/all8_rws_s$1.json (the same recipe before).
S=$1; WORKERS=${2:-1}
cd /work/wt_s6 && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/wt_s6
R=/work/main/runs/ihs; OUT=/work/main/results/intersection_hold_speed
DATA="data.path=[data/all8_teacher_g100,data/all8_teacher_g100_s2000,data/eb_v2_s0,data/eb_v2_s2000,data/intersection_hs_s0,data/intersection_hs_s2000,data/exit_v2_s0,data/exit_v2_s2000,data/hd_rws_s0,data/hd_rws_s2000]"
if [ ! -f $R/all8_s$S.end ]; then
  date +%s > $R/all8_s$S.start
  python trainers/bc.py recipe=bc_all_scenarios_teacher model=expert seed=$S "$DATA" data.drop_stale_scenarios=true \
    train.epochs=60 dagger.rounds=0 run_dir=$R/all8-s$S num_threads=1 resume=$([ -d $R/all8-s$S ] && echo true || echo false) \
    logger.progress_bar=false > $R/all8_s$S.log 2>&1
  echo $? > $R/all8_s$S.rc; date +%s > $R/all8_s$S.end
fi
if [ ! -f $OUT/all8_hs_s$S.json ]; then
  date +%s > $R/eval_all8_s$S.start
  expertad-eval-env --checkpoint $R/all8-s$S/checkpoints/last.pt --labels expert-ads-s$S:bc-e60-hd-rws-int-hs --episodes 50 --seed 1000 \
    --workers $WORKERS --json $OUT/all8_hs_s$S.json --markdown $OUT/all8_hs_s$S.md > $R/eval_all8_s$S.log 2>&1
  date +%s > $R/eval_all8_s$S.end
fi
