"""`expertad-bench collect`: dataset collection speed with 1 vs 2 workers, side by side.

expertad-bench collect [--scenario highway] [--episodes 4] [--repeats 2]

Each repeat runs the 1-worker and the 2-worker collection of the same seeds back to back
(interleaved A B A B), into throw-away folders; prints transitions/s per setting (median over
repeats, worker start-up included) and the 2-vs-1 speed-up ratio (target >= 1.8x on 2 cores).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from envs.collect import collect


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="expertad-bench collect", description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="highway")
    ap.add_argument("--episodes", type=int, default=4, help="episodes per measurement")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    rates: dict[int, list[float]] = {1: [], 2: []}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.repeats):
            for workers in (1, 2):
                out = Path(tmp) / f"w{workers}-r{r}"
                t0 = time.perf_counter()
                m = collect(args.scenario.split(","), args.episodes, args.seed, str(out), workers=workers, progress=False)
                rates[workers].append(m["transitions"] / (time.perf_counter() - t0))
    one, two = statistics.median(rates[1]), statistics.median(rates[2])
    print(f"scenario {args.scenario}, {args.episodes} episodes x {args.repeats} repeats (interleaved)")
    print(f"1 worker : {one:7.1f} transitions/s  {[round(x, 1) for x in rates[1]]}")
    print(f"2 workers: {two:7.1f} transitions/s  {[round(x, 1) for x in rates[2]]}")
    print(f"ratio 2/1: {two / one:.2f}x (target >= 1.8x)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
