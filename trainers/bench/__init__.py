"""`expertad-bench SUBCOMMAND ...`: benchmarks that print their figures.

Each subcommand is a module `trainers.bench.<name>` with a `main(argv) -> int`.
Figures compared against each other are measured side by side in one run.
"""

from __future__ import annotations

import importlib
import sys

from envs.exits import run_interruptible
from expertad.errors import EXIT_BAD_INPUT, InputError

SUBCOMMANDS = {
    "env": "observation overhead vs raw env.step per scenario, 2-worker collector scaling",
    "latency": "Expert-ADS vs all-experts dense vs DenseADS vs the token-MLP expert: latency, GFLOPs, params",
    "collect": "dataset collection speed with 1 vs 2 workers",
    "throughput": "PPO training frames/s vs raw env.step and the collector alone, 1 vs 2 workers (and SB3 if installed)",
    "sim": "stock vs accelerated (fast_sim) highway-env step time per scenario, interleaved",
    "train": "PPO update cost per frame and BC samples/s: previous code + model, current code, current model; interleaved",
}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print("usage: expertad-bench {" + ",".join(SUBCOMMANDS) + "} [options]\n")
        for name, text in SUBCOMMANDS.items():
            print(f"  {name:<11} {text}")
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name not in SUBCOMMANDS:
        print(f"expertad-bench: unknown subcommand {name!r}; expected one of {sorted(SUBCOMMANDS)}", file=sys.stderr)
        return 2
    # Imported on demand: each subcommand pulls in different heavy modules (torchrl, highway-env, SB3).
    module = importlib.import_module(f"trainers.bench.{name}")
    prog = f"expertad-bench {name}"

    def body() -> int:
        try:
            return int(module.main(rest) or 0)
        except InputError as err:  # a bad option value reaching the trainer's config check
            print(f"{prog}: error: {' '.join(str(err).split())}", file=sys.stderr)
            return EXIT_BAD_INPUT

    # Ctrl-C / SIGTERM: collectors and envs shut down in `finally`, exit 130 / 143
    return run_interruptible(body, prog)


if __name__ == "__main__":
    raise SystemExit(main())
