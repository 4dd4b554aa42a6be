"""The paper's experiments: every variant x training seed trained by the recipe, evaluated, tested.

    python trainers/experiments.py experiment=table1 size=smoke          # < 3 minutes, end to end
    python trainers/experiments.py experiment=top_k size=full workers=2
    python trainers/experiments.py experiment=tau dry_run=true           # the plan and its time estimate
    python trainers/experiments.py experiment=transfer recipe.data.path=data/all8

Experiments: table1, top_k, tau, ablation, transfer, specialisation (configs/experiment/); sizes:
smoke, reduced, full (configs/experiments.yaml). Writes results/NAME/: cells.jsonl, episodes.jsonl,
table.md, claims.json and PNGs; finished cells are skipped on a rerun. docs/experiments.md.
"""

from __future__ import annotations

import sys
from pathlib import Path

if __package__ in (None, ""):  # `python trainers/experiments.py` from the repository root
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from omegaconf import DictConfig  # noqa: E402

from trainers.common.cli import run_trainer  # noqa: E402
from trainers.experiments.runner import run_experiment  # noqa: E402
from trainers.experiments.schema import register_experiments_schema  # noqa: E402

register_experiments_schema()


def _run(cfg: DictConfig) -> None:
    run_experiment(cfg)


main = run_trainer(_run, config_name="experiments", trainer="experiments", prog="experiments.py")

if __name__ == "__main__":
    main()
