#!/usr/bin/env bash
# Issue 13: does DAgger give the intersection student the yielding decisions it lacks? The 250-episode intent
# data, 40 BC epochs (as scaling.sh, seed $1, default 1), then 6 DAgger rounds on intersection in the same command (12 learner
# roll-outs a round labelled by the teacher, 3 epochs on the aggregate, a 10-episode closed-loop check after the
# BC epochs and each round: best.pt); then best.pt and last.pt on the test seeds 1000-1049, paired with
# intent250_s$S (the same run without the rounds). Frozen worktree /work/wt_s7b.
. /work/main/.venv/bin/activate
cd /work/wt_s7b; export PYTHONPATH=/work/wt_s7b
R=/work/main/runs/intent; OUT=/work/main/results/intersection_intent; D=/work/main/data; S=${1:-1}
DATA="[$D/intersection_intent_s0,$D/intersection_intent_s2000,$D/intersection_intent_s4000]"
if [ ! -f $R/dagger_s$S.end ]; then
  date +%s > $R/dagger_s$S.start
  python trainers/bc.py recipe=bc_all_scenarios_teacher model=expert seed=$S "data.path=$DATA" train.epochs=40 \
    dagger.rounds=6 dagger.episodes=12 dagger.epochs=3 "dagger.scenarios=[intersection]" dagger.eval_episodes=10 \
    dagger.workers=2 run_dir=$R/dagger-s$S num_threads=1 logger.progress_bar=false > $R/dagger_s$S.log 2>&1
  echo $? > $R/dagger_s$S.rc; date +%s > $R/dagger_s$S.end
fi
cp $R/dagger-s$S/dagger/closed_loop.jsonl $OUT/dagger_closed_loop_s$S.jsonl
for W in best last; do
  if [ ! -f $OUT/dagger_${W}_s$S.json ]; then
    expertad-eval-env --checkpoint $R/dagger-s$S/checkpoints/$W.pt --labels int-only-intent250-dagger6-$W-s$S --scenarios intersection \
      --episodes 50 --seed 1000 --workers 2 --json $OUT/dagger_${W}_s$S.json --markdown $OUT/dagger_${W}_s$S.md > $R/eval_dagger_${W}_s$S.log 2>&1
  fi
  [ -f $OUT/pairs_dagger_${W}_s$S.json ] || python -m trainers.evaluation.compare $OUT/intent250_s$S.json $OUT/dagger_${W}_s$S.json \
    --pair int-only-intent250-s$S int-only-intent250-dagger6-$W-s$S --markdown $OUT/pairs_dagger_${W}_s$S.md --json $OUT/pairs_dagger_${W}_s$S.json
done
date +%s > $R/dagger_all_s$S.end
