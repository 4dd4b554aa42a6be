#!/usr/bin/env bash
# Issue 13: intersection re-collected with the hold-speed teacher (idle_above_top_speed, slower_closing_time 4 s;
# commit 9c3f0f1, frozen worktree /work/wt_s6): 50 episodes on the seeds of data/intersection_v2_s0 and _s2000,
# 2 workers; then the teacher on the held-out seeds 1000-1049.
cd /work/wt_s6 && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/wt_s6
R=/work/main/runs/ihs; OUT=/work/main/results/intersection_hold_speed
for seed in 0 2000; do
  out=data/intersection_hs_s$seed
  [ -f $out/manifest.json ] && continue
  date +%s > $R/collect_s$seed.start
  expertad-collect --scenario intersection --episodes 50 --seed $seed --workers 2 --demonstrator teacher --out $out > $R/collect_s$seed.log 2>&1
  echo $? > $R/collect_s$seed.rc; date +%s > $R/collect_s$seed.end
done
if [ ! -f $OUT/teacher_heldout.json ]; then
  date +%s > $R/teacher.start
  expertad-eval-env --policy demonstrator --demonstrator-kind teacher --scenarios intersection --episodes 50 --seed 1000 --workers 2 \
    --json $OUT/teacher_heldout.json --markdown $OUT/teacher_heldout.md > $R/teacher.log 2>&1
  echo $? > $R/teacher.rc; date +%s > $R/teacher.end
fi
