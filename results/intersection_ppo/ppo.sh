#!/usr/bin/env bash
# Issue 13: can PPO take the intersection student below its BC crash rate? The 1 000-episode intent student
# (results/intersection_hidden_state, seed $1, default 1: 40 / 38 % collisions for seeds 1 / 2) fine-tuned
# by PPO on intersection alone: recipe=ppo_all_scenarios_teacher (goal bonus 5, KL anchor to the BC policy,
# PopArt critic) with its 8 env slots all on intersection, 32 768 frames, 1 in-process worker; then
# best.pt and last.pt on the test seeds 1000-1049, paired with the BC student. Frozen worktree /work/wt_s9.
. /work/main/.venv/bin/activate
cd /work/wt_s9; export PYTHONPATH=/work/wt_s9
S=${1:-1}; R=/work/main/runs/ippo; OUT=/work/main/results/intersection_ppo
BC=/work/main/runs/scaling/intent1000-s$S/checkpoints/last.pt; BASE=/work/main/results/intersection_hidden_state
mkdir -p $R
if [ ! -f $R/ppo_s$S.end ]; then
  date +%s > $R/ppo_s$S.start
  python trainers/ppo_finetune.py recipe=ppo_all_scenarios_teacher init=$BC "env.scenarios=[intersection]" \
    train.total_frames=32768 seed=$S run_dir=$R/ppo-s$S num_threads=1 logger.progress_bar=false > $R/ppo_s$S.log 2>&1
  echo $? > $R/ppo_s$S.rc; date +%s > $R/ppo_s$S.end
fi
for W in best last; do
  if [ ! -f $OUT/ppo_${W}_s$S.json ]; then
    date +%s > $R/eval_${W}_s$S.start
    expertad-eval-env --checkpoint $R/ppo-s$S/checkpoints/$W.pt --labels int-only-intent1000-ppo-$W-s$S --scenarios intersection \
      --episodes 50 --seed 1000 --workers 1 --json $OUT/ppo_${W}_s$S.json --markdown $OUT/ppo_${W}_s$S.md > $R/eval_${W}_s$S.log 2>&1
    date +%s > $R/eval_${W}_s$S.end
  fi
  [ -f $OUT/pairs_${W}_s$S.json ] || python -m trainers.evaluation.compare $BASE/intent1000_s$S.json $OUT/ppo_${W}_s$S.json \
    --pair int-only-intent1000-s$S int-only-intent1000-ppo-$W-s$S --markdown $OUT/pairs_${W}_s$S.md --json $OUT/pairs_${W}_s$S.json
done
date +%s > $R/all_s$S.end
