#!/usr/bin/env bash
# Issue 13: the eb2 recipe on the sets re-collected under the new teacher (exit urgency, intersection
# tolerance 3 m), seed $1, from a frozen worktree of commit 0524661 (so code edits in /work/main do not leak in).
S=$1
cd /work/wt_v2 && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/wt_v2
R=/work/main/runs/v2
DATA="data.path=[data/all8_teacher_g100,data/all8_teacher_g100_s2000,data/eb_v2_s0,data/eb_v2_s2000,data/intersection_v2_s0,data/intersection_v2_s2000,data/exit_v2_s0,data/exit_v2_s2000]"
date +%s > $R/bc_s$S.start
python trainers/bc.py recipe=bc_all_scenarios_teacher model=expert seed=$S "$DATA" \
  data.drop_stale_scenarios=true run_dir=$R/expert-ads-s$S num_threads=1 dagger.workers=1 dagger.eval_workers=1 \
  logger.progress_bar=false > $R/bc_s$S.log 2>&1
echo $? > $R/bc_s$S.rc; date +%s > $R/bc_s$S.end
date +%s > $R/eval_s$S.start
expertad-eval-env --checkpoint $R/expert-ads-s$S/checkpoints/dagger_check_0.pt $R/expert-ads-s$S/checkpoints/dagger_check_4.pt \
  --labels expert-ads-v2-s$S:bc expert-ads-v2-s$S:bc+dagger --episodes 50 --seed 1000 --workers 1 \
  --json $R/eval_s$S.json --markdown $R/eval_s$S.md > $R/eval_s$S.log 2>&1
date +%s > $R/eval_s$S.end
date +%s > $R/ppo_s$S.start
python trainers/ppo_finetune.py recipe=ppo_all_scenarios_teacher train.total_frames=32768 seed=$S \
  init=$R/expert-ads-s$S/checkpoints/best.pt run_dir=$R/expert-ads-s$S-ppo > $R/ppo_s$S.log 2>&1
echo $? > $R/ppo_s$S.rc; date +%s > $R/ppo_s$S.end
date +%s > $R/eval_ppo_s$S.start
expertad-eval-env --checkpoint $R/expert-ads-s$S-ppo/checkpoints/best.pt --labels expert-ads-v2-s$S:bc+dagger+ppo \
  --episodes 50 --seed 1000 --workers 1 --json $R/eval_ppo_s$S.json --markdown $R/eval_ppo_s$S.md > $R/eval_ppo_s$S.log 2>&1
date +%s > $R/eval_ppo_s$S.end
