#!/usr/bin/env bash
# Issue 13: PPO 32 768 frames of recipe=ppo_all_scenarios_teacher (as results/training_seeds/v3/ppo.sh), seed $1,
# from dagger.sh's best.pt (the closed-loop check's choice; FROM=dagger, the default) or from all8.sh's
# 60-epoch BC last.pt without DAgger (FROM=bc, $2), frozen worktree /work/wt_s5 (f05166b); then the test seeds.
S=$1; FROM=${2:-dagger}
cd /work/wt_s5 && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/wt_s5
R=/work/main/runs/hdrws; OUT=/work/main/results/hd_rule_where_safe_students
if [ $FROM = dagger ]; then INIT=$R/all8-s$S-dagger/checkpoints/best.pt; TAG=ppo_s$S; LABEL=bc-e60-hd-rws+dagger2+ppo; RUN=$R/all8-s$S-ppo
else INIT=$R/all8-s$S/checkpoints/last.pt; TAG=ppo_bc_s$S; LABEL=bc-e60-hd-rws+ppo; RUN=$R/all8-s$S-ppo-bc; fi
if [ ! -f $R/$TAG.end ]; then
  date +%s > $R/$TAG.start
  python trainers/ppo_finetune.py recipe=ppo_all_scenarios_teacher train.total_frames=32768 seed=$S num_threads=1 \
    init=$INIT run_dir=$RUN logger.progress_bar=false > $R/$TAG.log 2>&1
  echo $? > $R/$TAG.rc; date +%s > $R/$TAG.end
fi
date +%s > $R/eval_$TAG.start
expertad-eval-env --checkpoint $RUN/checkpoints/best.pt --labels expert-ads-s$S:$LABEL \
  --episodes 50 --seed 1000 --workers 2 --json $OUT/all8_rws_$TAG.json --markdown $OUT/all8_rws_$TAG.md > $R/eval_$TAG.log 2>&1
date +%s > $R/eval_$TAG.end
