"""`expertad-eval-env`: closed-loop evaluation of checkpoints (and the demonstrator) in highway-env.

    expertad-eval-env --checkpoint runs/a/checkpoints/best.pt runs/b/checkpoints/best.pt \\
        --scenarios highway,merge --episodes 20 --seed 1000 --json eval.json --markdown eval.md
    expertad-eval-env --policy demonstrator --episodes 5 --override duration=10 lanes_count=4
    expertad-eval-env --checkpoint best.pt --dataset data/val      # open-loop metrics only
    expertad-eval-env --checkpoint best.pt --scenarios exit --video exit.gif --plots plots/
    expertad-eval-env --policy demonstrator --backend ray --workers 8 --ray-address auto   # on a Ray cluster

The command line only: the evaluation itself is the library `trainers.evaluation` (metric
definitions in docs/evaluation.md). Every input problem (missing / truncated / foreign checkpoint,
incompatible model or observation spec, unknown scenario, override key or ill-typed override value)
is found before anything runs, all of them reported, one line each on stderr, exit status 2. Any
other exception is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
import yaml

from envs.demonstrator import DEMONSTRATOR_KINDS
from envs.exits import run_interruptible
from envs.make import scenario_config
from envs.parallel import add_backend_arguments, import_ray
from envs.scenarios import SCENARIOS, get_scenario
from expertad.contract import SKILL_GROUPS
from expertad.errors import EXIT_BAD_INPUT, InputError
from trainers.evaluation.plots import write_plots
from trainers.evaluation.report import markdown_report, open_loop_markdown, write_json
from trainers.evaluation.runner import (
    EvalInputError,
    PolicySpec,
    evaluate_dataset,
    evaluate_policies,
    one_line,
    validate_checkpoints,
)
from trainers.evaluation.video import write_video

PROG = "expertad-eval-env"

# ----------------------------------------------------------------------------- inputs


def parse_override(text: str) -> tuple[str, Any]:
    """KEY=VALUE with VALUE a YAML/JSON literal (`duration=5`, `lanes_count=4`, `offroad_terminal=true`)."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise EvalInputError(f"--override {text!r}: expected KEY=VALUE")
    try:
        value = yaml.safe_load(raw) if raw.strip() else None
    except yaml.YAMLError as err:
        first = str(err).strip().splitlines()[0]
        raise EvalInputError(f"--override {text!r}: value is not a YAML/JSON literal ({first})") from None
    return key, value


def check_overrides(scenarios: Sequence[str], overrides: dict[str, Any]) -> None:
    """The overrides must be valid for every selected scenario, checked up front by the one check
    every env path shares (`envs.make.scenario_config`: keys, and values by their type against the
    scenario's default), so `lanes_count=abc` fails here, not inside highway-env after episodes ran."""
    for name in scenarios:
        try:
            scenario_config(get_scenario(name), overrides)
        except InputError as err:
            raise EvalInputError(f"--override {one_line(str(err))}") from None


def parse_scenarios(text: str | None) -> list[str]:
    if text is None:  # every scenario, grouped by skill (Table 2 order)
        return [name for group in SKILL_GROUPS for name, sc in SCENARIOS.items() if sc.skill == group]
    names = [s.strip() for s in text.split(",") if s.strip()]
    if not names:
        raise EvalInputError("--scenarios: empty list")
    unknown = [n for n in names if n not in SCENARIOS]
    if unknown:
        raise EvalInputError(
            f"--scenarios: unknown scenario(s) {', '.join(map(repr, unknown))}; valid: {', '.join(SCENARIOS)}"
        )
    return list(dict.fromkeys(names))


# ----------------------------------------------------------------------------- CLI


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, not usage + message
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: {message} (see --help)\n")


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(
        prog=PROG,
        description="Closed-loop evaluation of expertad checkpoints (and the demonstrator) in highway-env.",
    )
    ap.add_argument("--checkpoint", nargs="+", default=[], metavar="CKPT", help="checkpoint file(s) to evaluate")
    ap.add_argument("--labels", nargs="+", default=[], metavar="NAME",
                    help="names for the checkpoints in the tables, one per --checkpoint (default: their paths)")
    ap.add_argument("--policy", choices=["demonstrator"], default=None,
                    help="also (or only) evaluate the demonstrator, listed first (the baseline of the paired tests)")
    ap.add_argument("--demonstrator-kind", choices=list(DEMONSTRATOR_KINDS), default="teacher",
                    help="which demonstrator --policy demonstrator runs (envs.demonstrator.make_demonstrator; "
                         "teacher: each scenario's teacher, the rule driver or the search)")
    ap.add_argument("--scenarios", default=None, help="comma-separated scenario names (default: all, grouped by skill)")
    ap.add_argument("--episodes", type=int, default=10, help="episodes per scenario and policy")
    ap.add_argument("--seed", type=int, default=1000, help="episode i is reset with seed S+i, for every policy")
    ap.add_argument("--workers", type=int, default=1,
                    help="processes running episodes (spawned), or CPUs of the local Ray / episodes in flight (ray)")
    add_backend_arguments(ap, same="same results",
                          address_note="; checkpoints must be at the same path on every node")
    ap.add_argument("--override", nargs="+", default=[], metavar="KEY=VALUE",
                    help="highway-env config overrides; VALUE is a YAML/JSON literal")
    ap.add_argument("--json", default=None, metavar="OUT", help="write all results as JSON")
    ap.add_argument("--markdown", default=None, metavar="OUT", help="write the tables as markdown")
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--deterministic", dest="deterministic", action="store_true", default=True,
                      help="greedy (mode) actions (default)")
    mode.add_argument("--sample", dest="deterministic", action="store_false", help="sample actions from the policy")
    ap.add_argument("--dataset", default=None, metavar="DIR",
                    help="open-loop metrics on a logged dataset (closed loop runs only with --scenarios)")
    ap.add_argument("--dataset-split", choices=["all", "val"], default="all",
                    help="all transitions (a held-out dataset) or load_dataset's validation episodes")
    ap.add_argument("--video", default=None, metavar="OUT.gif",
                    help="render one episode (first checkpoint, else the demonstrator; first scenario; seed S) "
                         "with the selected experts, their weights and the planned waypoints")
    ap.add_argument("--plots", default=None, metavar="DIR", help="expert-usage heatmap and per-scenario bar charts")
    ap.add_argument("--threads", type=int, default=1,
                    help="torch threads per process (default 1: batch-1 decisions, comparable latencies)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    return ap


def _policies_from_args(args) -> list[PolicySpec]:
    policies: list[PolicySpec] = []
    if args.policy == "demonstrator":
        policies.append(PolicySpec(f"demonstrator({args.demonstrator_kind})", "demonstrator",
                                   demonstrator=args.demonstrator_kind))
    if args.labels and len(args.labels) != len(args.checkpoint):
        raise EvalInputError(f"--labels gives {len(args.labels)} names for {len(args.checkpoint)} checkpoints; "
                             "expected one name per checkpoint")
    labels = list(args.labels) if args.labels else _unique_labels([str(p) for p in args.checkpoint])
    if len(set(labels)) != len(labels):
        raise EvalInputError(f"--labels must be distinct, got {labels}")
    for path, label in zip(args.checkpoint, labels):
        policies.append(PolicySpec(label, "checkpoint", path=str(path)))
    return policies


def _unique_labels(paths: Sequence[str]) -> list[str]:
    """Shortest path suffixes that tell the checkpoints apart (`a/best.pt`, `b/best.pt`)."""
    parts = [Path(p).parts for p in paths]
    labels = list(paths)
    for depth in range(1, max((len(p) for p in parts), default=1) + 1):
        candidate = ["/".join(p[-depth:]) for p in parts]
        if len(set(candidate)) == len(candidate):
            return candidate
    # The same file given twice: number the repeats so their results stay apart.
    seen: dict[str, int] = {}
    for i, label in enumerate(labels):
        seen[label] = seen.get(label, 0) + 1
        if seen[label] > 1:
            labels[i] = f"{label} #{seen[label]}"
    return labels


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)

    def body() -> int:
        try:
            return _main(args)
        except InputError as err:
            print(f"{PROG}: {one_line(str(err))}", file=sys.stderr)
            return EXIT_BAD_INPUT

    return run_interruptible(body, PROG)  # Ctrl-C / SIGTERM: pools and envs shut down in `finally`, 130 / 143


def _main(args) -> int:
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    policies = _policies_from_args(args)
    if not policies:
        raise EvalInputError("nothing to evaluate: give --checkpoint CKPT [CKPT ...] and/or --policy demonstrator")
    for name in ("episodes", "workers", "threads"):
        if getattr(args, name) < 1:
            raise EvalInputError(f"--{name} must be >= 1, got {getattr(args, name)}")
    torch.set_num_threads(args.threads)
    closed_loop = args.dataset is None or args.scenarios is not None
    scenarios = parse_scenarios(args.scenarios)
    overrides = dict(parse_override(text) for text in args.override)
    check_overrides(scenarios, overrides)
    if args.backend == "ray":
        import_ray()  # not installed: one line, before anything runs
    if args.dataset is not None and any(p.kind != "checkpoint" for p in policies):
        raise EvalInputError("--dataset needs --checkpoint (the demonstrator has no logits or waypoints)")

    paths = [p.path for p in policies if p.kind == "checkpoint"]
    errors = validate_checkpoints(paths, scenarios[0], args.seed, overrides) if paths else []
    if errors:
        for message in errors:
            print(f"{PROG}: {message}", file=sys.stderr)
        if len(errors) < len(paths):
            print(f"{PROG}: {len(errors)} of {len(paths)} checkpoints are unusable; nothing was run", file=sys.stderr)
        return EXIT_BAD_INPUT

    report: dict[str, Any] = {}
    text_parts: list[str] = []
    if args.dataset is not None:
        report["open_loop"] = evaluate_dataset(policies, args.dataset, args.dataset_split,
                                               deterministic=args.deterministic)
        text_parts.append(open_loop_markdown(report["open_loop"]))
    if closed_loop:
        results = evaluate_policies(policies, scenarios, args.episodes, args.seed, overrides,
                                    args.deterministic, args.workers, progress=not args.no_progress,
                                    threads=args.threads, backend=args.backend, ray_address=args.ray_address)
        report.update(results)
        text_parts.append(markdown_report(results))
        if args.plots:
            for path in write_plots(results, args.plots):
                print(f"wrote {path}", file=sys.stderr)
    if args.video:
        # The routed policy is the interesting one to watch: the first checkpoint, else the demonstrator.
        watched = next((p for p in policies if p.kind == "checkpoint"), policies[0])
        frames = write_video(watched, scenarios[0], args.seed, overrides, args.deterministic, args.video)
        print(f"wrote {args.video} ({frames} frames)", file=sys.stderr)
    text = "\n".join(text_parts)
    print(text)
    if args.markdown:
        Path(args.markdown).parent.mkdir(parents=True, exist_ok=True)
        Path(args.markdown).write_text(text)
    if args.json:
        write_json(report, args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
