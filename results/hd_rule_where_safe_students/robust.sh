#!/usr/bin/env bash
# Issue 13: the highway-dense teacher of commit f05166b (rule where safe) on configurations nobody tuned
# on: seeds 3000-3009, lanes 2 / 3 / 5, density 0.8 / 1.6 (registered 1.5), duration 45 (registered 30).
cd /work/wt_s5 && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/wt_s5
OUT=/work/main/results/hd_rule_where_safe_students/robust; mkdir -p $OUT
for spec in lanes2:lanes_count=2 lanes3:lanes_count=3 lanes5:lanes_count=5 density0.8:vehicles_density=0.8 \
            density1.6:vehicles_density=1.6 duration45:duration=45; do
  name=${spec%%:*}; ov=${spec#*:}
  [ -f $OUT/$name.json ] && continue
  t0=$(date +%s)
  expertad-eval-env --policy demonstrator --demonstrator-kind teacher --scenarios highway-dense --episodes 10 --seed 3000 \
    --workers 1 --override $ov --json $OUT/$name.json --markdown $OUT/$name.md --no-progress > $OUT/$name.log 2>&1
  echo "$name $ov rc $? wall $(( $(date +%s) - t0 )) s" >> $OUT/wall.txt
done
