#!/usr/bin/env bash
# one after the other: the old arm's two seeds (needs no new data)
bash /work/main/runs/exit_speeds/learn.sh old 1
bash /work/main/runs/exit_speeds/learn.sh old 2
