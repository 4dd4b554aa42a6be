#!/usr/bin/env bash
# exit alone, today's definition: BC 20 epochs on the 33 + 33 episodes of the old arm, then 8 DAgger rounds in
# exit only (10 learner roll-outs per round, labelled by the teacher), closed-loop check of 10 episodes after
# each; then the test seeds. Seed $1, frozen worktree /work/wt_v3.
S=$1
cd /work/wt_v3 && . /work/main/.venv/bin/activate && export PYTHONPATH=/work/wt_v3
R=/work/main/runs/exit_speeds
date +%s > $R/dagger_s$S.start
python trainers/bc.py model=expert seed=$S "data.path=[data/exit_old33_s0,data/exit_old33_s2000]" train.epochs=20 \
  dagger.rounds=8 dagger.episodes=10 dagger.epochs=3 dagger.demonstrator=teacher "dagger.scenarios=[exit]" \
  dagger.eval_episodes=10 "dagger.eval_scenarios=[exit]" run_dir=$R/dagger-s$S num_threads=1 logger.progress_bar=false > $R/dagger_s$S.log 2>&1
echo $? > $R/dagger_s$S.rc; date +%s > $R/dagger_s$S.end
OMP_NUM_THREADS=1 expertad-eval-env --checkpoint $R/dagger-s$S/checkpoints/dagger_check_0.pt $R/dagger-s$S/checkpoints/dagger_check_8.pt \
  --labels exit-dagger-s$S:bc exit-dagger-s$S:bc+dagger --scenarios exit \
  --episodes 50 --seed 1000 --workers 1 --json $R/eval_dagger_s$S.json --markdown $R/eval_dagger_s$S.md > $R/eval_dagger_s$S.log 2>&1
date +%s > $R/eval_dagger_s$S.end
