#!/usr/bin/env bash
# Issue 13: highway-dense re-collected with the rule-where-safe teacher (tolerance 1000 m, commit f05166b),
# 33 episodes for each of the three sets' first seeds, 2 workers; then the teacher itself on the held-out seeds.
cd /work/wt_s5 && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/wt_s5
R=/work/main/runs/hdrws
for seed in 0 2000 4000; do
  out=data/hd_rws_s$seed
  [ -f $out/manifest.json ] && continue
  date +%s > $R/collect_s$seed.start
  expertad-collect --scenario highway-dense --episodes 33 --seed $seed --workers 2 --demonstrator teacher --out $out > $R/collect_s$seed.log 2>&1
  echo $? > $R/collect_s$seed.rc; date +%s > $R/collect_s$seed.end
done
date +%s > $R/teacher.start
expertad-eval-env --policy demonstrator --demonstrator-kind teacher --scenarios highway-dense --episodes 50 --seed 1000 --workers 2 \
  --json /work/main/results/hd_rule_where_safe_students/teacher_heldout.json --markdown /work/main/results/hd_rule_where_safe_students/teacher_heldout.md > $R/teacher.log 2>&1
echo $? > $R/teacher.rc; date +%s > $R/teacher.end
