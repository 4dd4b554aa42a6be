#!/usr/bin/env bash
# Issue 13: does a longer PPO fine-tune help the shipped policy? recipe=ppo_all_scenarios_teacher (98 304 frames,
# 1 worker x 8 envs, goal bonus 5, KL anchor to the init policy) from checkpoints/$M.pt, under today's
# scenario definitions, seed $1; frozen worktree /work/wt_s7 (a6cce38). Then the test seeds 1000-1049, 50 per
# scenario, best.pt and last.pt.
S=$1; M=${2:-expert-ads}
cd /work/wt_s7 && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/wt_s7
R=/work/main/runs/cont; OUT=/work/main/results/ppo_continued
RUN=$R/$M-s$S-ppo
if [ ! -f $R/ppo_${M}_s$S.end ]; then
  date +%s > $R/ppo_${M}_s$S.start
  python trainers/ppo_finetune.py recipe=ppo_all_scenarios_teacher seed=$S num_threads=1 \
    init=/work/main/checkpoints/$M.pt run_dir=$RUN logger.progress_bar=false logger.backend=csv > $R/ppo_${M}_s$S.log 2>&1
  echo $? > $R/ppo_${M}_s$S.rc; date +%s > $R/ppo_${M}_s$S.end
fi
for W in best last; do
  if [ ! -f $OUT/${M}_ppo_s${S}_$W.json ]; then
    date +%s > $R/eval_${M}_${W}_s$S.start
    expertad-eval-env --checkpoint $RUN/checkpoints/$W.pt --labels $M:shipped+ppo98k-s$S-$W \
      --episodes 50 --seed 1000 --workers 2 --json $OUT/${M}_ppo_s${S}_$W.json --markdown $OUT/${M}_ppo_s${S}_$W.md > $R/eval_${M}_${W}_s$S.log 2>&1
    date +%s > $R/eval_${M}_${W}_s$S.end
  fi
done
