#!/usr/bin/env bash
# Issue 13: a third teacher dataset (first seed 4000), one folder per scenario, 2 workers.
cd /work/main && . .venv/bin/activate
R=runs/set3
for spec in emergency-brake:100 highway-dense:33 roundabout:50 intersection:50 exit:100 highway:34 two-way:33 merge:100; do
  s=${spec%%:*}; n=${spec##*:}
  out=data/set3_${s}_s4000
  [ -f $out/manifest.json ] && continue
  date +%s > $R/$s.start
  expertad-collect --scenario $s --episodes $n --seed 4000 --workers 2 --demonstrator teacher --out $out --force > $R/$s.log 2>&1
  echo $? > $R/$s.rc; date +%s > $R/$s.end
done
