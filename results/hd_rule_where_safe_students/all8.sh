#!/usr/bin/env bash
# Issue 13: the v3 recipe (results/bc_fit/epochs: 60 plain BC epochs, no DAgger) with highway-dense
# labelled by the rule-where-safe teacher (data/hd_rws_s0, _s2000: the same seeds as data/hd_v2_*),
# seed $1; frozen worktree /work/wt_s5 (f05166b). Then the test seeds 1000-1049, 50 per scenario, for it and,
# on the same code, for the v3 run it is compared with (runs/epochs/epoch60.pt, seed 1 / runs/epochs_s2/epoch60.pt).
S=$1; WORKERS=${2:-1}
cd /work/wt_s5 && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/wt_s5
R=/work/main/runs/hdrws
. /work/main/results/hd_rule_where_safe_students/data.sh
if [ ! -f $R/all8_s$S.end ]; then
  date +%s > $R/all8_s$S.start
  python trainers/bc.py recipe=bc_all_scenarios_teacher model=expert seed=$S "$DATA" data.drop_stale_scenarios=true \
    train.epochs=60 dagger.rounds=0 run_dir=$R/all8-s$S num_threads=1 resume=$([ -d $R/all8-s$S ] && echo true || echo false) \
    logger.progress_bar=false > $R/all8_s$S.log 2>&1
  echo $? > $R/all8_s$S.rc; date +%s > $R/all8_s$S.end
fi
[ $S = 1 ] && BASE=/work/main/runs/epochs/epoch60.pt || BASE=/work/main/runs/epochs_s$S/epoch60.pt
OUT=/work/main/results/hd_rule_where_safe_students
for arm in rws v3; do
  [ -f $OUT/all8_${arm}_s$S.json ] && continue
  [ $arm = rws ] && CK=$R/all8-s$S/checkpoints/last.pt || CK=$BASE
  date +%s > $R/eval_${arm}_s$S.start
  expertad-eval-env --checkpoint $CK --labels expert-ads-s$S:bc-e60-hd-$arm --episodes 50 --seed 1000 --workers $WORKERS \
    --json $OUT/all8_${arm}_s$S.json --markdown $OUT/all8_${arm}_s$S.md > $R/eval_${arm}_s$S.log 2>&1
  date +%s > $R/eval_${arm}_s$S.end
done
