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
