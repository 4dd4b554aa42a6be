"""PPO fine-tuning's parts (TorchRL sota layout): envs, the learner's modules, schedules, diagnostics.

`trainers/ppo_finetune.py` reads top to bottom; everything it builds is made here by `make_*`
functions that the tests and the throughput benchmark use too, so nothing is built differently
between training, testing and benchmarking.
"""
