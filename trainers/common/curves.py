"""Training curves from the csv logger's files (`RUN_DIR/logs/<exp_name>/scalars/<group>/<name>.csv`).

    python -m trainers.common.curves --run expert=runs/all8/expert-ads-ppo --run dense=runs/all8/dense-ads-ppo \
        --metric train/explained_variance --metric train/explained_variance_rollout --out ev.png

One panel per metric, one line per run (x: the logged step, frames for PPO and epochs for BC); the
points are also written as CSV next to the PNG (`--out` with .csv) so the figure can be redrawn.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path
from typing import Sequence

from expertad.errors import EXIT_BAD_INPUT, InputError

__all__ = ["read_scalar", "plot_curves", "main"]


def read_scalar(run_dir: str | Path, metric: str) -> list[tuple[float, float]]:
    """(step, value) rows of one scalar of a csv-logged run; InputError naming what is missing."""
    matches = sorted(Path(run_dir).glob(f"logs/*/scalars/{metric}.csv"))
    if not matches:
        raise InputError(f"{run_dir}: no csv log of {metric!r} (expected logs/<exp_name>/scalars/{metric}.csv)")
    with open(matches[0], newline="", encoding="utf-8") as f:
        return [(float(step), float(value)) for step, value in csv.reader(f) if step]


def plot_curves(runs: dict[str, str], metrics: Sequence[str], out: str | Path, xlabel: str = "frames") -> Path:
    """A PNG with one panel per metric and one line per run, plus the same points as CSV."""
    from matplotlib.figure import Figure  # only this command needs matplotlib

    data = {(label, m): read_scalar(path, m) for label, path in runs.items() for m in metrics}
    fig = Figure(figsize=(5.0 * len(metrics), 3.4))
    axes = fig.subplots(1, len(metrics), squeeze=False)[0]
    for ax, metric in zip(axes, metrics):
        for label in runs:
            rows = data[(label, metric)]
            ax.plot([s for s, _ in rows], [v for _, v in rows], marker=".", label=label)
        ax.set_title(metric, fontsize=9)
        ax.set_xlabel(xlabel)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    with open(out.with_suffix(".csv"), "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(["run", "metric", "step", "value"])
        for (label, metric), rows in data.items():
            writer.writerows([label, metric, s, v] for s, v in rows)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m trainers.common.curves", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", action="append", required=True, metavar="LABEL=RUN_DIR")
    ap.add_argument("--metric", action="append", required=True, metavar="GROUP/NAME")
    ap.add_argument("--out", required=True, help="PNG path (the points go to the same name with .csv)")
    ap.add_argument("--xlabel", default="frames")
    args = ap.parse_args(argv)
    try:
        runs = {}
        for item in args.run:
            if "=" not in item:
                raise InputError(f"--run {item!r}: expected LABEL=RUN_DIR")
            label, path = item.split("=", 1)
            runs[label] = path
        print(plot_curves(runs, args.metric, args.out, args.xlabel))
    except InputError as err:
        print(f"curves: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    return 0


if __name__ == "__main__":
    sys.exit(main())
