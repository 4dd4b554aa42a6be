#!/usr/bin/env bash
# exit alone: BC (no DAgger) on 33 + 33 teacher episodes of one definition, then 50 test episodes.
# ARM=old: exit as defined in 0c8fd56 ([18, 24, 30], 18 s); ARM=new: the candidate ([0..30], 25 s, ends at goal).
ARM=$1; S=$2
if [ "$ARM" = old ]; then WT=/work/wt_v3; else WT=/work/wt_exit; fi
cd $WT && . /work/main/.venv/bin/activate && export PYTHONPATH=$WT
R=/work/main/runs/exit_speeds
date +%s > $R/bc_$ARM-s$S.start
python trainers/bc.py model=expert seed=$S "data.path=[data/exit_${ARM}33_s0,data/exit_${ARM}33_s2000]" train.epochs=30 \
  run_dir=$R/$ARM-s$S num_threads=1 logger.progress_bar=false > $R/bc_$ARM-s$S.log 2>&1
echo $? > $R/bc_$ARM-s$S.rc; date +%s > $R/bc_$ARM-s$S.end
OMP_NUM_THREADS=1 expertad-eval-env --checkpoint $R/$ARM-s$S/checkpoints/last.pt --labels exit-bc-$ARM-s$S --scenarios exit \
  --episodes 50 --seed 1000 --workers 1 --json $R/eval_$ARM-s$S.json --markdown $R/eval_$ARM-s$S.md > $R/eval_$ARM-s$S.log 2>&1
date +%s > $R/eval_$ARM-s$S.end
