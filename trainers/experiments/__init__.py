"""The paper's experiments (`python trainers/experiments.py experiment=NAME`, docs/experiments.md).

spec.py the resolved plan (experiment x size x recipe) and its checks; data.py the shared dataset;
cells.py one variant x training seed (BC + DAgger, PPO, evaluation); store.py results/NAME/ files;
estimate.py the run-time model; costs.py params / GFLOPs / latency; stats.py intervals, paired tests,
verdicts, mutual information; tables.py table.md; plots.py the PNGs; runner.py the whole run.
"""
