"""The README's main job: demo dataset -> behaviour cloning -> PPO fine-tuning -> evaluation report.

    python trainers/pipeline.py                       # the embedded default, a few minutes on 2 cores
    python trainers/pipeline.py --out runs/quickstart --bc-epochs 20 --ppo-frames 2048 --eval-episodes 5

Each stage is the user-facing command itself (printed before it runs), so what the quick start
does is exactly what a user would type: `expertad-collect`, `python trainers/bc.py`,
`python trainers/ppo_finetune.py` and `expertad-eval-env`. A stage whose output already exists
is reused (delete the folder to start over), so an interrupted run continues where it stopped.
"""

from __future__ import annotations

import argparse
import shlex
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _run(cmd: list[str], what: str) -> None:
    print(f"\n== {what}\n$ {shlex.join(cmd)}", flush=True)
    start = time.perf_counter()
    proc = subprocess.run(cmd, cwd=ROOT)
    if proc.returncode != 0:
        raise SystemExit(f"pipeline: {what} failed (exit status {proc.returncode}); command: {shlex.join(cmd)}")
    print(f"== {what}: done in {time.perf_counter() - start:.0f} s", flush=True)


def _console(name: str) -> list[str]:
    """A console script of this package, run with the current interpreter (works without PATH)."""
    module = {"expertad-collect": "envs.collect", "expertad-eval-env": "trainers.evaluate"}[name]
    return [sys.executable, "-c", f"import sys; from {module} import main; sys.exit(main())"]


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="runs/quickstart", help="folder for the dataset, runs and report")
    ap.add_argument("--scenarios", default="highway,merge", help="demo dataset scenarios")
    ap.add_argument("--episodes", type=int, default=10, help="demo episodes per scenario")
    ap.add_argument("--seed", type=int, default=0, help="seed of every stage")
    ap.add_argument("--workers", type=int, default=2, help="processes for collection and evaluation")
    ap.add_argument("--bc-epochs", type=int, default=20)
    ap.add_argument("--ppo-frames", type=int, default=2048, help="PPO fine-tuning frames on highway")
    ap.add_argument("--eval-scenarios", default="highway,merge")
    ap.add_argument("--eval-episodes", type=int, default=10)
    ap.add_argument("--shipped", default="checkpoints/expert-ads.pt",
                    help="a shipped checkpoint evaluated beside the pipeline's own policies ('' = none)")
    args = ap.parse_args(argv)
    for name in ("episodes", "workers", "bc_epochs", "ppo_frames", "eval_episodes"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    out = (ROOT / args.out).resolve() if not Path(args.out).is_absolute() else Path(args.out)
    data, bc_dir, ppo_dir = out / "demo_data", out / "bc", out / "ppo"
    # BC: best by validation loss; PPO: the final fine-tuned policy (its best.pt needs periodic eval).
    bc_ckpt, ppo_ckpt = bc_dir / "checkpoints" / "best.pt", ppo_dir / "checkpoints" / "last.pt"
    py = sys.executable

    if not (data / "manifest.json").exists():
        _run(_console("expertad-collect") + [
            "--scenario", args.scenarios, "--episodes", str(args.episodes), "--seed", str(args.seed),
            "--out", str(data), "--workers", str(args.workers),
        ], "1/4 collect the demo dataset with the teacher (on highway and merge: the rule driver)")
    else:
        from envs.collect import stale_scenarios  # torch / highway-env only where a dataset exists to check
        from envs.dataset import read_manifest

        stale = stale_scenarios(read_manifest(data))
        if stale:  # its BC / PPO runs were trained on it too: nothing here is reusable
            print(f"pipeline: {data} holds episodes of {', '.join(stale)} as defined before (scenario or teacher); "
                  f"remove {out} or pass another --out to start again", file=sys.stderr)
            return 2
        print(f"== 1/4 demo dataset exists: {data}")

    if not bc_ckpt.exists():
        _run([py, "trainers/bc.py", f"data.path={data}", "model=expert", f"run_dir={bc_dir}",
              f"train.epochs={args.bc_epochs}", f"seed={args.seed}", "num_threads=1"],
             "2/4 behaviour cloning (Expert-ADS)")
    else:
        print(f"== 2/4 BC checkpoint exists: {bc_ckpt}")

    if not ppo_ckpt.exists():
        _run([py, "trainers/ppo_finetune.py", f"init={bc_ckpt}", f"run_dir={ppo_dir}",
              f"train.total_frames={args.ppo_frames}", f"seed={args.seed}",
              "train.warmup_frames=256", "train.actor_ramp_frames=256",
              "logger.eval_interval_frames=0", "checkpoint.interval_frames=512",
              # synchronous collection: the same seed gives the same checkpoint (asynchronous workers
              # do not: which weights collected a frame depends on timing)
              "collector.asynchronous=false", "collector.reset_at_each_iter=true"],
             "3/4 PPO fine-tuning on highway from the BC checkpoint")
    else:
        print(f"== 3/4 PPO checkpoint exists: {ppo_ckpt}")

    report = out / "report"
    checkpoints, labels = [str(bc_ckpt), str(ppo_ckpt)], ["expert-ads-bc", "expert-ads-bc+ppo"]
    shipped = ROOT / args.shipped if args.shipped else None
    if shipped is not None and shipped.is_file():  # the all-scenario policy of checkpoints/README.md
        checkpoints.append(str(shipped))
        labels.append("shipped:" + shipped.stem)
    _run(_console("expertad-eval-env") + [
        "--checkpoint", *checkpoints, "--labels", *labels,
        "--policy", "demonstrator",
        "--scenarios", args.eval_scenarios, "--episodes", str(args.eval_episodes), "--seed", "1000",
        "--workers", str(args.workers), "--json", str(report / "eval.json"), "--markdown", str(report / "eval.md"),
    ], "4/4 closed-loop evaluation on held-out seeds: demonstrator vs BC vs BC+PPO (vs the shipped policy)")
    print(f"\nreport: {report / 'eval.md'} and {report / 'eval.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
