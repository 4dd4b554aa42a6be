"""`expertad-eval-env`: closed-loop evaluation of checkpoints (and the demonstrator) in highway-env.

    expertad-eval-env --checkpoint runs/a/checkpoints/best.pt runs/b/checkpoints/best.pt \\
        --scenarios highway,merge --episodes 20 --seed 1000 --json eval.json --markdown eval.md
    expertad-eval-env --policy demonstrator --episodes 5 --override duration=10 lanes_count=4
    expertad-eval-env --checkpoint best.pt --dataset data/val      # open-loop metrics only
    expertad-eval-env --checkpoint best.pt --scenarios exit --video exit.gif --plots plots/

Every policy sees the same seeds: episode i of every scenario is reset with seed S+i, so the
per-seed paired comparison (trainers/metrics.py, `paired_comparison`) compares like with like.
Metrics are those of DESIGN.md ("Metrics"), per scenario, per skill group and overall, with 95 %
intervals (Wilson for rates, Student-t for means). Every input problem (missing / truncated /
foreign checkpoint, incompatible model or observation spec, unknown scenario or override key) is
found before anything runs, all of them reported, one line each on stderr, exit status 2.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from envs.scenarios import SCENARIOS, SKILL_GROUPS, get_scenario
from trainers.metrics import EpisodeRecord, aggregate, offroad_events, paired_comparison, time_to_collision

ACTION_NAMES = ("LANE_LEFT", "IDLE", "LANE_RIGHT", "FASTER", "SLOWER")
EXIT_BAD_INPUT = 2
EXIT_RUN_FAILED = 1


class EvalInputError(ValueError):
    """A user input problem; its message is printed as one line."""


@dataclass(frozen=True)
class PolicySpec:
    """What a worker needs to rebuild a policy (picklable)."""

    label: str
    kind: str  # "demonstrator" | "checkpoint"
    path: str | None = None
    demonstrator: str = "rule"


@dataclass(frozen=True)
class EpisodeTask:
    policy: PolicySpec
    scenario: str
    seed: int
    overrides: tuple[tuple[str, Any], ...] = ()
    deterministic: bool = True


@dataclass
class Frame:
    """One decision's view for the video: the rendered image plus what the policy decided."""

    image: Any
    action: int | None = None
    expert_weights: list[float] = field(default_factory=list)
    waypoints_world: list[tuple[float, float]] = field(default_factory=list)
    t: float = 0.0


# ----------------------------------------------------------------------------- inputs


def parse_override(text: str) -> tuple[str, Any]:
    """KEY=VALUE with VALUE a YAML/JSON literal (`duration=5`, `lanes_count=4`, `offroad_terminal=true`)."""
    import yaml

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
    """The overrides must be valid for every selected scenario (make_env's own check, run up front)."""
    from envs.make import scenario_config

    for name in scenarios:
        try:
            scenario_config(get_scenario(name), overrides)
        except ValueError as err:
            raise EvalInputError(f"--override: {_one_line(str(err))}") from None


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


# ----------------------------------------------------------------------------- env and policy access


def make_eval_env(scenario: str, seed: int, overrides: dict[str, Any], render: bool = False):
    from envs import make_env

    env = make_env(scenario, seed=seed, overrides=dict(overrides) or None)
    if render:
        enable_headless_rendering(unwrapped_env(env))
    return env


def enable_headless_rendering(uw) -> None:
    """Make `uw.render()` return RGB frames without a display.

    highway-env picks offscreen rendering at construction (render_mode None -> offscreen) and
    render() only reads render_mode, so switching it afterwards is enough; but its viewer turns
    drawing off altogether under SDL_VIDEODRIVER=dummy (black frames), so the viewer is built here
    and drawing switched back on: it draws into an off-screen pygame Surface, no display needed.
    """
    from highway_env.envs.common.graphics import EnvViewer

    uw.render_mode = "rgb_array"
    if uw.viewer is None:
        uw.viewer = EnvViewer(uw)
    uw.viewer.enabled = True


def unwrapped_env(env) -> Any:
    """The highway-env env inside a TorchRL env (TransformedEnv -> GymEnv -> gymnasium wrappers)."""
    base = env
    while hasattr(base, "base_env"):
        base = base.base_env
    gym_env = getattr(base, "_env", base)
    return gym_env.unwrapped


def lead_time_to_collision(uw) -> float:
    """TTC [s] of the ego to the vehicle ahead in its own lane (highway-env road state)."""
    ego = uw.vehicle
    if ego is None or not ego.lane_index:
        return math.inf
    front, _ = uw.road.neighbour_vehicles(ego, ego.lane_index)
    if front is None:
        return math.inf
    gap = ego.lane_distance_to(front) - (ego.LENGTH + front.LENGTH) / 2.0  # bumper to bumper [m]
    lane = uw.road.network.get_lane(ego.lane_index)
    heading = lane.heading_at(lane.local_coordinates(ego.position)[0])
    direction = (math.cos(heading), math.sin(heading))

    def along(v) -> float:  # speed along the lane [m/s]; oncoming traffic counts negative
        return float(v.velocity[0] * direction[0] + v.velocity[1] * direction[1])

    return time_to_collision(float(gap), along(ego), along(front))


def ego_frame_to_world(points, ego_world) -> list[tuple[float, float]]:
    """Ego-frame points (x forward, y left) [m] -> highway-env world (x, y) [m].

    highway-env's world y grows to the right of a vehicle heading along +x (down on screen),
    so the ego's left is (sin h, -cos h).
    """
    x0, y0, h = (float(v) for v in ego_world)
    c, s = math.cos(h), math.sin(h)
    return [(x0 + c * px + s * py, y0 + s * px - c * py) for px, py in points]


# Per-process caches: a worker rebuilds each policy once, not once per episode. Keyed on the
# file's identity too, so a checkpoint overwritten in place (last.pt during training) is reloaded.
_POLICY_CACHE: dict[tuple[str, int, int], Any] = {}


def _cache_key(path: str) -> tuple[str, int, int]:
    stat = os.stat(path)
    return (os.path.abspath(path), stat.st_mtime_ns, stat.st_size)


def load_checkpoint_policy(path: str, env):
    """(actor, meta) for a checkpoint; cached per process."""
    key = _cache_key(path)
    if key not in _POLICY_CACHE:
        from policies import load_policy

        actor, _critic, meta = load_policy(path, env)
        actor.eval()
        _POLICY_CACHE[key] = (actor, meta)
    return _POLICY_CACHE[key]


def _to_list(value) -> list[float]:
    return [float(x) for x in value.reshape(-1).tolist()]


def _action_index(action) -> int:
    flat = action.reshape(-1)
    if flat.numel() == 1:
        return int(flat.item())
    return int(flat.argmax().item())  # one-hot encoding


def _write_action(td, env, index: int) -> None:
    """Write a categorical action index in the env's action encoding (index, or one-hot)."""
    import torch

    spec = env.action_spec
    if "OneHot" in type(spec).__name__:
        value = torch.nn.functional.one_hot(torch.tensor(index), spec.shape[-1]).to(spec.dtype)
    else:
        value = torch.tensor(index, dtype=spec.dtype).reshape(spec.shape)
    td.set("action", value)


def _fact(td, key: str, default=None):
    value = td.get(key, None)
    if value is None:
        if default is None:
            raise KeyError(f"the env does not write the episode fact {key!r} (docs/CONTRACTS.md)")
        return default
    return value


def run_episode(task: EpisodeTask, on_frame: Callable[[Frame, Any], None] | None = None) -> EpisodeRecord:
    """One closed-loop episode of `task.policy` in `task.scenario` reset with `task.seed`.

    With `on_frame`, every decision (and the final state) is rendered headless and passed, with the
    highway-env env whose viewer drew it, to `on_frame(frame, env_unwrapped)` before the next step.
    """
    render = on_frame is not None
    import torch
    from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

    torch.manual_seed(task.seed)  # --sample draws are reproducible per episode
    scenario = get_scenario(task.scenario)
    env = make_eval_env(task.scenario, task.seed, dict(task.overrides), render=render)
    try:
        uw = unwrapped_env(env)
        td = env.reset()
        dt = 1.0 / float(uw.config["policy_frequency"])  # [s]
        max_steps = int(round(float(uw.config["duration"]) * float(uw.config["policy_frequency"])))
        demo = actor = None
        if task.policy.kind == "demonstrator":
            from envs.demonstrator import make_demonstrator

            demo = make_demonstrator(task.scenario, kind=task.policy.demonstrator, seed=task.seed)
            demo.reset()
        else:
            actor, _meta = load_checkpoint_policy(task.policy.path, env)
        exploration = ExplorationType.DETERMINISTIC if task.deterministic else ExplorationType.RANDOM

        speeds, rewards, ttcs, accels, latencies = [], [], [], [], []
        expert_counts: list[int] = []
        on_road_flags: list[bool] = []
        prev_speed = float(_fact(td, "speed").reshape(-1)[0])
        crashed = arrived = False
        on_road = True
        progress = 0.0
        steps = 0
        # The env ends every episode (a crash, its goal, or truncation at the registry's duration); the
        # bound only guards against a broken env.
        for steps in range(1, max_steps + 1):
            t0 = time.perf_counter()
            if demo is not None:
                index = int(demo.act(uw))
                _write_action(td, env, index)
            else:
                with torch.no_grad(), set_exploration_type(exploration):
                    td = actor(td)
                index = _action_index(td["action"])
            latencies.append((time.perf_counter() - t0) * 1e3)
            weights: list[float] = []
            mask = td.get("expert_mask", None) if actor is not None else None
            if mask is not None:
                selected = [int(x > 0.5) for x in _to_list(mask)]
                expert_counts = [a + b for a, b in zip(expert_counts, selected)] if expert_counts else selected
                if td.get("expert_weights", None) is not None:
                    weights = _to_list(td["expert_weights"])
            if render:
                waypoints = []
                if actor is not None and td.get("waypoints", None) is not None:
                    wp = td["waypoints"].reshape(-1, 2).tolist()
                    waypoints = ego_frame_to_world(wp, _to_list(_fact(td, "ego_world")))
                on_frame(Frame(uw.render(), index, weights, waypoints, (steps - 1) * dt), uw)

            td = env.step(td)
            nxt = td["next"]
            speed = float(_fact(nxt, "speed").reshape(-1)[0])
            speeds.append(speed)
            accels.append((speed - prev_speed) / dt)
            prev_speed = speed
            rewards.append(float(nxt["reward"].reshape(-1)[0]))
            ttcs.append(lead_time_to_collision(uw))
            crashed = crashed or bool(_fact(nxt, "crashed").reshape(-1)[0])
            on_road = bool(_fact(nxt, "on_road").reshape(-1)[0])
            on_road_flags.append(on_road)
            arrived = arrived or bool(_fact(nxt, "arrived").reshape(-1)[0])
            progress = max(progress, float(_fact(nxt, "route_progress").reshape(-1)[0]))
            done = bool(nxt["done"].reshape(-1)[0])
            td = step_mdp(td)
            if done:
                break
        if render:
            on_frame(Frame(uw.render(), None, [], [], steps * dt), uw)
    finally:
        env.close()

    record = EpisodeRecord(
        scenario=task.scenario,
        seed=task.seed,
        goal_kind=scenario.goal_kind,
        steps=steps,
        max_steps=max_steps,
        crashed=crashed,
        vehicle_collisions=int(crashed),  # highway-env ends the episode at the first collision
        offroad_events=offroad_events(on_road_flags),
        on_road_at_end=on_road,
        arrived=arrived,
        route_progress=progress,
        # one definition: the env's facts (for duration goals `arrived` = survived to the time limit)
        reached_end=arrived and not crashed,
        speeds=speeds,
        rewards=rewards,
        ttc=ttcs,
        accelerations=accels,
        latencies_ms=latencies,
        expert_counts=expert_counts,
        dt=dt,
    )
    return record


def _init_worker(threads: int = 1) -> None:
    import torch

    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    torch.set_num_threads(threads)


def _run_task(task: EpisodeTask) -> dict[str, Any]:
    return run_episode(task).to_dict()


# ----------------------------------------------------------------------------- validation


def _one_line(text: str) -> str:
    return " ".join(text.split()) or "no message"


def validate_checkpoints(paths: Sequence[str], scenario: str, seed: int, overrides: dict[str, Any]) -> list[str]:
    """Every checkpoint is checked (file, format, model build, obs spec against the env, weights).

    Returns one message per bad checkpoint, so a bad one never hides the problems of the next.
    """
    from trainers.checkpoint import CheckpointError, load_checkpoint

    errors: list[str] = []
    env = None
    try:
        for path in paths:
            try:
                load_checkpoint(path)  # file-level problems first: no env needed to find them
                if env is None:
                    env = make_eval_env(scenario, seed, overrides)
                load_checkpoint_policy(path, env)  # model_cfg, obs spec against the env, weights
            except CheckpointError as err:
                errors.append(_one_line(str(err)))
            except Exception as err:  # noqa: BLE001 - any failure to rebuild the model is a bad checkpoint
                errors.append(f"{path}: incompatible checkpoint ({type(err).__name__}: {_one_line(str(err))})")
    finally:
        if env is not None:
            env.close()
    return errors


# ----------------------------------------------------------------------------- running


def expert_names_for(policy: PolicySpec, n_experts: int) -> list[str]:
    """Router-output order names of the experts (expertad.config.EXPERT_NAMES)."""
    from expertad.config import EXPERT_NAMES

    if n_experts == len(EXPERT_NAMES):
        return list(EXPERT_NAMES)
    return [f"expert_{i}" for i in range(n_experts)]


def run_all(tasks: Sequence[EpisodeTask], workers: int, progress: bool = True, threads: int = 1) -> list[EpisodeRecord]:
    """Run the episodes inline (workers=1) or in a pool of spawned processes; results in task order."""
    from tqdm import tqdm

    bar = tqdm(total=len(tasks), desc="episodes", unit="ep", disable=None if progress else True, file=sys.stderr)
    results: dict[int, EpisodeRecord] = {}
    try:
        if workers <= 1:
            for i, task in enumerate(tasks):
                results[i] = run_episode(task)
                bar.update(1)
        else:
            ctx = get_context("spawn")
            with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker,
                                     initargs=(threads,)) as pool:
                futures = {pool.submit(_run_task, task): i for i, task in enumerate(tasks)}
                for future in as_completed(futures):
                    results[futures[future]] = EpisodeRecord.from_dict(future.result())
                    bar.update(1)
    finally:
        bar.close()
    return [results[i] for i in range(len(tasks))]


def evaluate_policies(
    policies: Sequence[PolicySpec],
    scenarios: Sequence[str],
    episodes: int,
    seed: int,
    overrides: dict[str, Any],
    deterministic: bool = True,
    workers: int = 1,
    progress: bool = True,
    threads: int = 1,
) -> dict[str, Any]:
    """Run every policy on every scenario with seeds seed..seed+episodes-1; the results dict (JSON-ready)."""
    frozen = tuple(sorted(overrides.items()))
    tasks = [
        EpisodeTask(policy, scenario, seed + i, frozen, deterministic)
        for policy in policies
        for scenario in scenarios
        for i in range(episodes)
    ]
    records = run_all(tasks, workers, progress, threads)
    skill_of = {name: get_scenario(name).skill for name in scenarios}
    out: dict[str, Any] = {
        "config": {
            "scenarios": list(scenarios),
            "episodes": episodes,
            "seeds": [seed + i for i in range(episodes)],
            "overrides": dict(overrides),
            "deterministic": deterministic,
            "workers": workers,
            "metric_notes": "95% CIs: Wilson for rates, Student-t for means; groups pool episodes; "
            "DS = RC * 0.60^collisions * 0.65^offroad per episode; TTC threshold 1.5 s",
        },
        "policies": {},
        "comparisons": [],
    }
    by_policy: dict[str, list[EpisodeRecord]] = {}
    for task, record in zip(tasks, records):
        by_policy.setdefault(task.policy.label, []).append(record)
    for policy in policies:
        recs = by_policy[policy.label]
        n_experts = max((len(r.expert_counts) for r in recs), default=0)
        names = expert_names_for(policy, n_experts) if n_experts else None
        result = aggregate(recs, skill_of, names)
        result["policy"] = {"kind": policy.kind, "path": policy.path, "demonstrator": policy.demonstrator}
        result["episode_records"] = [r.to_dict() for r in recs]
        out["policies"][policy.label] = result
    base = policies[0]
    for other in policies[1:]:
        a, b = by_policy[base.label], by_policy[other.label]
        comparison = {"a": base.label, "b": other.label, "overall": paired_comparison(a, b), "scenarios": {}}
        for name in scenarios:
            comparison["scenarios"][name] = paired_comparison(
                [r for r in a if r.scenario == name], [r for r in b if r.scenario == name]
            )
        out["comparisons"].append(comparison)
    return out


# ----------------------------------------------------------------------------- reports


def _fmt(value: float | None, digits: int = 2) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    return f"{value:.{digits}f}"


def _with_ci(summary: dict[str, Any], key: str, digits: int = 2, percent: bool = False) -> str:
    scale = 100.0 if percent else 1.0
    value = summary[key] * scale
    ci = summary.get(f"{key}_ci")
    text = f"{value:.{0 if percent else digits}f}{'%' if percent else ''}"
    if ci is not None:
        lo, hi = ci[0] * scale, ci[1] * scale
        text += f" [{lo:.{0 if percent else digits}f}, {hi:.{0 if percent else digits}f}]"
    return text


def _table_head(title: str, columns: Sequence[str]) -> list[str]:
    """Markdown lines opening a titled table: blank, title, blank, header row, separator row."""
    return ["", title, "", "| " + " | ".join(columns) + " |", "| " + " | ".join("---" for _ in columns) + " |"]


def markdown_report(results: dict[str, Any]) -> str:
    """The paper's Table 1 (metrics per policy) and Table 2 (DS per skill group), per scenario, paired tests."""
    policies = results["policies"]
    cfg = results["config"]
    lines = [
        f"Closed loop: {len(cfg['scenarios'])} scenario(s) x {cfg['episodes']} episode(s), seeds "
        f"{cfg['seeds'][0]}..{cfg['seeds'][-1]}, {'deterministic' if cfg['deterministic'] else 'sampled'} actions"
        + (f", overrides {json.dumps(cfg['overrides'])}" if cfg["overrides"] else "")
        + ". Brackets: 95% CI (Wilson for rates, Student-t for means).",
    ]
    lines += _table_head("**Table 1 — overall**", ["policy", "episodes", "DS ↑", "SR ↑", "CR ↓", "RC ↑", "speed [m/s]",
                                                   "return", "TTC<1.5s ↓", "abs jerk [m/s³]", "latency [ms]"])
    for label, res in policies.items():
        o = res["overall"]
        lines.append(
            f"| {label} | {o['episodes']} | {_with_ci(o, 'driving_score')} | {_with_ci(o, 'success_rate', percent=True)} | "
            f"{_with_ci(o, 'collision_rate', percent=True)} | {_with_ci(o, 'route_completion')} | "
            f"{_with_ci(o, 'mean_speed', 1)} | {_with_ci(o, 'mean_return', 1)} | "
            f"{100 * o['ttc_violation_rate']:.1f}% | {_fmt(o['mean_abs_jerk'])} | "
            f"{_fmt(o['latency_ms']['median'], 2)} (p90 {_fmt(o['latency_ms']['p90'], 2)}) |"
        )
    groups = [g for g in SKILL_GROUPS if any(g in res["groups"] for res in policies.values())]
    lines += _table_head("**Table 2 — driving score per skill group**", ["policy", *groups, "overall"])
    for label, res in policies.items():
        cells = [_fmt(res["groups"][g]["driving_score"]) if g in res["groups"] else "–" for g in groups]
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {_fmt(res['overall']['driving_score'])} |")
    lines += _table_head("**Per scenario**", ["scenario", "skill", "policy", "DS", "SR", "CR", "RC", "speed [m/s]",
                                              "return", "TTC<1.5s"])
    for name in cfg["scenarios"]:
        for label, res in policies.items():
            s = res["scenarios"][name]
            lines.append(
                f"| {name} | {get_scenario(name).skill} | {label} | {_with_ci(s, 'driving_score')} | "
                f"{100 * s['success_rate']:.0f}% | {100 * s['collision_rate']:.0f}% | {_fmt(s['route_completion'])} | "
                f"{_fmt(s['mean_speed'], 1)} | {_fmt(s['mean_return'], 1)} | {100 * s['ttc_violation_rate']:.1f}% |"
            )
    routed = {label: res for label, res in policies.items() if res["overall"]["expert_usage"]}
    if routed:
        names = list(next(iter(routed.values()))["overall"]["expert_usage"])
        lines += _table_head("**Expert usage (share of decisions selecting each expert)**", ["policy", "scenario", *names])
        for label, res in routed.items():
            for name in [*cfg["scenarios"], "overall"]:
                usage = res["overall" if name == "overall" else "scenarios"]
                usage = usage["expert_usage"] if name == "overall" else usage[name]["expert_usage"]
                lines.append(f"| {label} | {name} | " + " | ".join(_fmt(usage.get(n), 2) for n in names) + " |")
    if results["comparisons"]:
        lines += _table_head("**Paired comparison on shared seeds (B − A; sign test, ties dropped)**",
                             ["A", "B", "pairs", "ΔDS [95% CI]", "W/L/T", "p", "Δreturn [95% CI]", "p"])
        for comp in results["comparisons"]:
            o = comp["overall"]
            ds, ret = o["driving_score"], o["return"]

            def diff(d: dict[str, Any]) -> str:
                ci = d["mean_diff_ci"]
                return f"{d['mean_diff']:+.3f}" + (f" [{ci[0]:+.3f}, {ci[1]:+.3f}]" if ci else "")

            lines.append(
                f"| {comp['a']} | {comp['b']} | {o['pairs']} | {diff(ds)} | {ds['wins']}/{ds['losses']}/{ds['ties']} | "
                f"{ds['p_value']:.3f} | {diff(ret)} | {ret['p_value']:.3f} |"
            )
    return "\n".join(lines) + "\n"


def _finite(obj: Any) -> Any:
    """NaN / inf -> None, recursively (strict JSON)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


def write_json(results: dict[str, Any], path: str | os.PathLike) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as f:
        json.dump(_finite(results), f, indent=2, allow_nan=False)


# ----------------------------------------------------------------------------- pictures


def write_plots(results: dict[str, Any], out_dir: str | os.PathLike) -> list[Path]:
    """Scenario x expert usage heatmap (one panel per routed policy) and one bar chart per scenario (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    policies = results["policies"]
    scenarios = results["config"]["scenarios"]
    routed = {label: res for label, res in policies.items() if res["overall"]["expert_usage"]}
    if routed:
        fig, axes = plt.subplots(1, len(routed), figsize=(1.0 + 5.5 * len(routed), 1.5 + 0.5 * len(scenarios)), squeeze=False)
        for ax, (label, res) in zip(axes[0], routed.items()):
            names = list(res["overall"]["expert_usage"])
            grid = [[res["scenarios"][s]["expert_usage"].get(n, 0.0) for n in names] for s in scenarios]
            image = ax.imshow(grid, vmin=0.0, vmax=1.0, cmap="viridis", aspect="auto")
            ax.set_xticks(range(len(names)), names, rotation=45, ha="right")
            ax.set_yticks(range(len(scenarios)), scenarios)
            for i, row in enumerate(grid):
                for j, v in enumerate(row):
                    ax.text(j, i, f"{v:.2f}", ha="center", va="center", color="w" if v < 0.6 else "k", fontsize=7)
            ax.set_title(f"expert usage: {label}", fontsize=9)
            fig.colorbar(image, ax=ax, label="share of decisions")
        fig.tight_layout()
        path = out / "expert_usage_heatmap.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        written.append(path)
    metric_keys = [("driving_score", "DS"), ("success_rate", "SR"), ("collision_rate", "CR"), ("route_completion", "RC")]
    for name in scenarios:
        panels = 2 if routed else 1
        fig, axes = plt.subplots(1, panels, figsize=(5.5 * panels, 3.6), squeeze=False)
        ax = axes[0][0]
        width = 0.8 / max(len(policies), 1)
        for p, (label, res) in enumerate(policies.items()):
            s = res["scenarios"][name]
            values = [s[k] for k, _ in metric_keys]
            errors = []
            for k, _ in metric_keys:
                ci = s.get(f"{k}_ci")
                errors.append((s[k] - ci[0], ci[1] - s[k]) if ci else (0.0, 0.0))
            xs = [i + p * width for i in range(len(metric_keys))]
            ax.bar(xs, values, width, label=label, yerr=list(zip(*errors)), capsize=2)
        ax.set_xticks([i + width * (len(policies) - 1) / 2 for i in range(len(metric_keys))], [t for _, t in metric_keys])
        ax.set_ylim(0, 1.05)
        ax.set_title(f"{name} ({get_scenario(name).skill})", fontsize=9)
        ax.legend(fontsize=7)
        if routed:
            ax = axes[0][1]
            width = 0.8 / len(routed)
            for p, (label, res) in enumerate(routed.items()):
                usage = res["scenarios"][name]["expert_usage"]
                ax.bar([i + p * width for i in range(len(usage))], list(usage.values()), width, label=label)
                ax.set_xticks(range(len(usage)), list(usage), rotation=45, ha="right", fontsize=7)
            ax.set_ylim(0, 1.05)
            ax.set_title("share of decisions per expert", fontsize=9)
        fig.tight_layout()
        path = out / f"scenario_{name}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        written.append(path)
    return written


def draw_frame(frame: Frame, uw, label: str, expert_names: Sequence[str]):
    """The rendered image with the planned waypoints drawn on the road, and a panel below it with
    the decision and one bar per expert (routing weight; selected experts filled, their weight written)."""
    import numpy as np
    from PIL import Image, ImageDraw

    road = Image.fromarray(np.asarray(frame.image, dtype=np.uint8)).convert("RGB")
    n = len(expert_names)  # fixed per video, so every frame has the same size
    weights = list(frame.expert_weights) or [0.0] * n
    panel = 18 + (46 if n else 0)
    image = Image.new("RGB", (road.width, road.height + panel), (20, 20, 20))
    image.paste(road, (0, 0))
    draw = ImageDraw.Draw(image)
    surface = uw.viewer.sim_surface if getattr(uw, "viewer", None) is not None else None
    if surface is not None and frame.waypoints_world and uw.vehicle is not None:
        ego = uw.vehicle
        pixels = [surface.pos2pix(float(ego.position[0]), float(ego.position[1]))]
        pixels += [surface.pos2pix(x, y) for x, y in frame.waypoints_world]
        draw.line(pixels, fill=(255, 0, 200), width=2)
        for px, py in pixels[1:]:
            draw.ellipse([px - 3, py - 3, px + 3, py + 3], fill=(255, 0, 200))
    action = ACTION_NAMES[frame.action] if frame.action is not None else "episode end"
    top = road.height
    draw.text((4, top + 3), f"{label}   t = {frame.t:.0f} s   action: {action}", fill=(255, 255, 255))
    if n:
        slot = road.width // n
        for i, w in enumerate(weights[:n]):
            x0, x1 = i * slot + 3, (i + 1) * slot - 3
            y0, y1 = top + 18, top + panel - 14
            draw.rectangle([x0, y0, x1, y1], outline=(160, 160, 160))
            if w > 0:
                draw.rectangle([x0, y1 - int((y1 - y0) * min(w, 1.0)), x1, y1], fill=(255, 160, 0))
                draw.text((x0 + 2, y0 + 1), f"{w:.2f}", fill=(255, 255, 255))
            draw.text((x0, y1 + 1), expert_names[i][:12], fill=(200, 200, 200))
    return np.asarray(image)


def write_video(policy: PolicySpec, scenario: str, seed: int, overrides: dict[str, Any], deterministic: bool,
                path: str | os.PathLike) -> int:
    """Render one episode headless into a GIF (two frames per second); returns the number of frames."""
    import imageio.v2 as imageio

    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    images: list[Any] = []
    names: list[str] = []

    def overlay(frame: Frame, uw) -> None:
        if frame.expert_weights and not names:
            names.extend(expert_names_for(policy, len(frame.expert_weights)))
        images.append(draw_frame(frame, uw, policy.label, names))

    task = EpisodeTask(policy, scenario, seed, tuple(sorted(overrides.items())), deterministic)
    run_episode(task, on_frame=overlay)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    imageio.mimsave(path, images, duration=500, loop=0)  # [ms per frame]
    return len(images)


# ----------------------------------------------------------------------------- open loop


def evaluate_dataset(policies: Sequence[PolicySpec], directory: str, split: str = "all",
                     batch_size: int = 64, deterministic: bool = True) -> dict[str, Any]:
    """Open-loop metrics (trainers/open_loop.py, `OpenLoopMetrics`) of every checkpoint on a logged dataset.

    split "all" scores every transition (a held-out dataset); "val" only the validation episodes of
    `load_dataset`'s default split (the one BC validates on).
    """
    import torch
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from envs.dataset import DatasetError, load_dataset
    from trainers.open_loop import OpenLoopMetrics

    try:
        loaded = load_dataset(directory, val_fraction=0.0 if split == "all" else 0.1)
    except DatasetError as err:
        raise EvalInputError(f"--dataset: {err}") from None
    data = loaded.train if split == "all" else loaded.val
    keys = set(data.keys(True, True))
    missing = [k for k in ("action", "future_ego", "future_ego_mask", "future_agents", "future_agents_mask") if k not in keys]
    if missing:
        raise EvalInputError(f"--dataset {directory}: lacks the BC target field(s) {', '.join(missing)}")
    out: dict[str, Any] = {"dataset": str(directory), "split": split, "transitions": int(data.batch_size[0]),
                           "policies": {}}
    exploration = ExplorationType.DETERMINISTIC if deterministic else ExplorationType.RANDOM
    for policy in policies:
        actor, _meta = load_checkpoint_policy(policy.path, None)  # validated (and cached) up front
        metrics = OpenLoopMetrics()
        with torch.no_grad(), set_exploration_type(exploration):
            for start in range(0, data.batch_size[0], batch_size):
                batch = data[start : start + batch_size].to_tensordict()
                target_action = batch["action"].clone()
                result = actor(batch.exclude("action"))
                metrics.update(
                    result,
                    target_action,
                    future_ego=batch["future_ego"],
                    future_ego_valid=batch["future_ego_mask"],
                    agents_xy=batch["future_agents"],
                    agents_valid=batch["future_agents_mask"],
                )
        out["policies"][policy.label] = metrics.compute()
    return out


def open_loop_markdown(report: dict[str, Any]) -> str:
    lines = [
        f"Open loop on {report['dataset']} ({report['split']}, {report['transitions']} transitions): "
        "L2 [m] and planned-trajectory collision (cumulative) at 1/2/3 s, action accuracy.",
        "",
        "| policy | L2 1s | L2 2s | L2 3s | L2 mean | Col 1s | Col 2s | Col 3s | action acc. |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for label, m in report["policies"].items():
        cells = [_fmt(m.get(k)) for k in ("l2_1s", "l2_2s", "l2_3s", "l2_mean")]
        cells += [f"{100 * m[k]:.2f}%" if k in m else "–" for k in ("collision_1s", "collision_2s", "collision_3s")]
        cells.append(f"{100 * m['action_accuracy']:.1f}%" if "action_accuracy" in m else "–")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- CLI


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, not usage + message
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: {message} (see --help)\n")


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(
        prog="expertad-eval-env",
        description="Closed-loop evaluation of expertad checkpoints (and the demonstrator) in highway-env.",
    )
    ap.add_argument("--checkpoint", nargs="+", default=[], metavar="CKPT", help="checkpoint file(s) to evaluate")
    ap.add_argument("--labels", nargs="+", default=[], metavar="NAME",
                    help="names for the checkpoints in the tables, one per --checkpoint (default: their paths)")
    ap.add_argument("--policy", choices=["demonstrator"], default=None,
                    help="also (or only) evaluate the demonstrator, listed first (the baseline of the paired tests)")
    ap.add_argument("--demonstrator-kind", choices=["rule", "lookahead"], default="rule")
    ap.add_argument("--scenarios", default=None, help="comma-separated scenario names (default: all, grouped by skill)")
    ap.add_argument("--episodes", type=int, default=10, help="episodes per scenario and policy")
    ap.add_argument("--seed", type=int, default=1000, help="episode i is reset with seed S+i, for every policy")
    ap.add_argument("--workers", type=int, default=1, help="processes running episodes (spawned)")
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
    try:
        return _main(args)
    except EvalInputError as err:
        print(f"expertad-eval-env: {_one_line(str(err))}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("expertad-eval-env: interrupted", file=sys.stderr)
        return 130


def _main(args) -> int:
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    policies = _policies_from_args(args)
    if not policies:
        raise EvalInputError("nothing to evaluate: give --checkpoint CKPT [CKPT ...] and/or --policy demonstrator")
    if args.episodes < 1:
        raise EvalInputError(f"--episodes must be >= 1, got {args.episodes}")
    if args.workers < 1:
        raise EvalInputError(f"--workers must be >= 1, got {args.workers}")
    if args.threads < 1:
        raise EvalInputError(f"--threads must be >= 1, got {args.threads}")
    import torch

    torch.set_num_threads(args.threads)
    closed_loop = args.dataset is None or args.scenarios is not None
    scenarios = parse_scenarios(args.scenarios)
    overrides = dict(parse_override(text) for text in args.override)
    check_overrides(scenarios, overrides)
    if args.dataset is not None and any(p.kind != "checkpoint" for p in policies):
        raise EvalInputError("--dataset needs --checkpoint (the demonstrator has no logits or waypoints)")

    paths = [p.path for p in policies if p.kind == "checkpoint"]
    errors = validate_checkpoints(paths, scenarios[0], args.seed, overrides) if paths else []
    if errors:
        for message in errors:
            print(f"expertad-eval-env: {message}", file=sys.stderr)
        if len(errors) < len(paths):
            print(f"expertad-eval-env: {len(errors)} of {len(paths)} checkpoints are unusable; nothing was run",
                  file=sys.stderr)
        return EXIT_BAD_INPUT

    report: dict[str, Any] = {}
    text_parts: list[str] = []
    try:
        if args.dataset is not None:
            report["open_loop"] = evaluate_dataset(policies, args.dataset, args.dataset_split,
                                                   deterministic=args.deterministic)
            text_parts.append(open_loop_markdown(report["open_loop"]))
        if closed_loop:
            results = evaluate_policies(policies, scenarios, args.episodes, args.seed, overrides,
                                        args.deterministic, args.workers, progress=not args.no_progress,
                                        threads=args.threads)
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
    except EvalInputError:
        raise
    except Exception as err:  # noqa: BLE001 - a failure while running: one line, not a traceback
        print(f"expertad-eval-env: evaluation failed: {type(err).__name__}: {_one_line(str(err))}", file=sys.stderr)
        return EXIT_RUN_FAILED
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
