#!/usr/bin/env bash
# Issue 13: intersection alone, 2 x 50 episodes (seeds 0-49, 2000-2049), labelled by the teacher before
# (data/intersection_v2_*, worktree /work/wt_s6a = 2a97e6c, where they are current) or by the hold-speed
# teacher (data/intersection_hs_*, /work/wt_s6 = 9c3f0f1); Expert-ADS, 40 BC epochs, no DAgger, seeds 1 and 2;
# then 50 intersection test episodes (seeds 1000-1049) each, on the code of each arm's worktree.
. /work/main/.venv/bin/activate
R=/work/main/runs/ihs; OUT=/work/main/results/intersection_hold_speed
for S in 1 2; do for arm in hs before; do
  [ $arm = hs ] && WT=/work/wt_s6 && DATA="[data/intersection_hs_s0,data/intersection_hs_s2000]"
  [ $arm = before ] && WT=/work/wt_s6a && DATA="[data/intersection_v2_s0,data/intersection_v2_s2000]"
  cd $WT; export PYTHONPATH=$WT
  if [ ! -f $R/${arm}_s$S.end ]; then
    date +%s > $R/${arm}_s$S.start
    python trainers/bc.py recipe=bc_all_scenarios_teacher model=expert seed=$S "data.path=$DATA" train.epochs=40 \
      dagger.rounds=0 run_dir=$R/$arm-s$S num_threads=1 logger.progress_bar=false > $R/${arm}_s$S.log 2>&1
    echo $? > $R/${arm}_s$S.rc; date +%s > $R/${arm}_s$S.end
  fi
  [ -f $OUT/${arm}_s$S.json ] && continue
  date +%s > $R/eval_${arm}_s$S.start
  expertad-eval-env --checkpoint $R/$arm-s$S/checkpoints/last.pt --labels int-only-$arm-s$S --scenarios intersection \
    --episodes 50 --seed 1000 --workers 1 --json $OUT/${arm}_s$S.json --markdown $OUT/${arm}_s$S.md > $R/eval_${arm}_s$S.log 2>&1
  date +%s > $R/eval_${arm}_s$S.end
done; done
