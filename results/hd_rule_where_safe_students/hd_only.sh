#!/usr/bin/env bash
# Issue 13: highway-dense alone, 2 x 33 episodes (seeds 0-32, 2000-2032), labelled by the search
# (tolerance 10 m: data/hd_v2_*, worktree /work/wt_s5a = a344e5c, where they are current) or by the
# rule-where-safe teacher (tolerance 1000 m: data/hd_rws_*, /work/wt_s5 = f05166b); Expert-ADS, 40 BC epochs,
# no DAgger, seeds 1 and 2; then 50 highway-dense test episodes (seeds 1000-1049) each.
. /work/main/.venv/bin/activate
R=/work/main/runs/hdrws; OUT=/work/main/results/hd_rule_where_safe_students
for S in 1 2; do for arm in rws search; do
  [ $arm = rws ] && WT=/work/wt_s5 && DATA="[data/hd_rws_s0,data/hd_rws_s2000]"
  [ $arm = search ] && WT=/work/wt_s5a && DATA="[data/hd_v2_s0,data/hd_v2_s2000]"
  cd $WT; export PYTHONPATH=$WT
  if [ ! -f $R/hd_${arm}_s$S.end ]; then
    date +%s > $R/hd_${arm}_s$S.start
    python trainers/bc.py recipe=bc_all_scenarios_teacher model=expert seed=$S "data.path=$DATA" train.epochs=40 \
      dagger.rounds=0 run_dir=$R/hd-$arm-s$S num_threads=1 logger.progress_bar=false > $R/hd_${arm}_s$S.log 2>&1
    echo $? > $R/hd_${arm}_s$S.rc; date +%s > $R/hd_${arm}_s$S.end
  fi
  [ -f $OUT/hd_${arm}_s$S.json ] && continue
  date +%s > $R/hdeval_${arm}_s$S.start
  expertad-eval-env --checkpoint $R/hd-$arm-s$S/checkpoints/last.pt --labels hd-only-$arm-s$S --scenarios highway-dense \
    --episodes 50 --seed 1000 --workers 1 --json $OUT/hd_${arm}_s$S.json --markdown $OUT/hd_${arm}_s$S.md > $R/hdeval_${arm}_s$S.log 2>&1
  date +%s > $R/hdeval_${arm}_s$S.end
done; done
