#!/usr/bin/env bash
# Issue 13: crashes.py on the 1 000-episode intent students (results/intersection_hidden_state), seeds 1 and 2,
# test seeds 1000-1049. Frozen worktree /work/wt_s9.
. /work/main/.venv/bin/activate
cd /work/wt_s9; export PYTHONPATH=/work/wt_s9
OUT=/work/main/results/intersection_crashes; R=/work/main/runs/icrash; mkdir -p $R
for S in 1 2; do
  [ -f $OUT/intent1000_s$S.txt ] && continue
  date +%s > $R/s$S.start
  python $OUT/crashes.py /work/main/runs/scaling/intent1000-s$S/checkpoints/last.pt 1000:1049 6 > $R/s$S.txt 2> $R/s$S.err
  echo $? > $R/s$S.rc; date +%s > $R/s$S.end
  [ "$(cat $R/s$S.rc)" = 0 ] && cp $R/s$S.txt $OUT/intent1000_s$S.txt
done
