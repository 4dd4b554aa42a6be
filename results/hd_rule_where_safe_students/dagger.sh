#!/usr/bin/env bash
# Issue 13: DAgger on top of all8.sh's seed-$1 run (60 BC epochs, rule-where-safe highway-dense labels):
# a copy of its run directory resumed with dagger.rounds=$2 (3 epochs on the aggregate after each round,
# a closed-loop check after the BC epochs and after each round, 2 workers); then the test seeds 1000-1049
# for last.pt (seed 1: the last check was also the best, so best.pt = last.pt). Frozen worktree /work/wt_s5 (f05166b).
S=$1; ROUNDS=${2:-2}
cd /work/wt_s5 && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/wt_s5
R=/work/main/runs/hdrws; OUT=/work/main/results/hd_rule_where_safe_students
RUN=$R/all8-s$S-dagger
[ -d $RUN ] || cp -r $R/all8-s$S $RUN
. /work/main/results/hd_rule_where_safe_students/data.sh
if [ ! -f $R/dagger_s$S.end ]; then
  date +%s > $R/dagger_s$S.start
  python trainers/bc.py recipe=bc_all_scenarios_teacher model=expert seed=$S "$DATA" data.drop_stale_scenarios=true \
    train.epochs=60 dagger.rounds=$ROUNDS dagger.workers=2 dagger.eval_workers=2 run_dir=$RUN num_threads=1 resume=true \
    logger.progress_bar=false > $R/dagger_s$S.log 2>&1
  echo $? > $R/dagger_s$S.rc; date +%s > $R/dagger_s$S.end
fi
date +%s > $R/eval_dagger_s$S.start
expertad-eval-env --checkpoint $RUN/checkpoints/last.pt --labels expert-ads-s$S:bc-e60-hd-rws+dagger$ROUNDS --episodes 50 --seed 1000 \
  --workers 2 --json $OUT/all8_rws_dagger_s$S.json --markdown $OUT/all8_rws_dagger_s$S.md > $R/eval_dagger_s$S.log 2>&1
date +%s > $R/eval_dagger_s$S.end
