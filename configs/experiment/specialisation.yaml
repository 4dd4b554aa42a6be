# @package _global_
# Which experts drive which skills: expert choice x skill group heatmap and the mutual information
# between expert choice and scenario, for the final Expert-ADS (a permutation test over episodes).
experiment:
  name: specialisation
  title: "Expert specialisation: expert choice x skill group"
  kind: specialisation
  variants:
    expert-ads: [model=expert]
  claims: []
  permutations: 2000       # scenario labels shuffled over episodes, for the MI's p-value
# The final Expert-ADS is table1's: the same variant, recipe and training seeds give the same cell
# folders (their names hash exactly those), so with table1's work_dir the finished BC runs are
# resumed as done and this experiment only evaluates and analyses them (run table1 first to share;
# otherwise the cells are trained here).
work_dir: runs/experiments/table1
