"""`expertad-eval-env` end to end on short episodes (duration 3 s): JSON keys, shared seeds, bad
inputs (exit code + one-line message, no traceback), GIF and PNG output, open-loop on a dataset."""

from __future__ import annotations

import copy
import json
import os
import re
from pathlib import Path
from types import SimpleNamespace

import imageio.v3 as iio
import pytest
import torch
from PIL import Image

from envs import make_env
from envs.dataset import write_dataset
from envs.demonstrator_policy import DemonstratorPolicy
from expertad.contract import DEFAULT_OBS_SHAPES
from expertad.errors import InputError
from policies import make_actor_critic_from_config, save_policy
from policies.checkpoint import load_checkpoint, save_checkpoint
from trainers import evaluate
from trainers.evaluate import _policies_from_args, _unique_labels, main
from trainers.evaluation.rollout import EpisodeTask, PolicySpec, load_checkpoint_policy, run_episode
from trainers.evaluation.runner import EvalInputError

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning", "ignore::UserWarning")

SHORT = ["--override", "duration=3", "--no-progress"]
SMALL_MODEL = {"d_model": 16, "heads": 2, "planner_hidden": 32, "bev_hidden": 4, "pa_iters": 10, "tau": 8}
SUMMARY_KEYS = {
    "collision_rate", "success_rate", "route_completion", "driving_score", "mean_speed", "mean_return",
    "episodes", "latency_ms", "expert_usage", "ttc_violation_rate", "mean_abs_jerk",
    "collision_rate_ci", "success_rate_ci", "route_completion_ci", "driving_score_ci", "mean_speed_ci",
    "mean_return_ci",
}


def _save_small_policy(path: Path, obs_shapes: dict | None = None, **cfg) -> Path:
    torch.manual_seed(0)
    actor, _ = make_actor_critic_from_config({**SMALL_MODEL, **cfg}, {**DEFAULT_OBS_SHAPES, **(obs_shapes or {})})
    save_policy(path, actor, kind="bc", counters={"epoch": 1}, config={"test": True})
    return path


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    return _save_small_policy(tmp_path_factory.mktemp("ckpt") / "best.pt")


@pytest.fixture(scope="module")
def compared(tmp_path_factory, checkpoint):
    """Demonstrator vs a checkpoint on two scenarios x 2 episodes, with every output written."""
    out = tmp_path_factory.mktemp("eval")
    argv = ["--policy", "demonstrator", "--checkpoint", str(checkpoint), "--scenarios", "highway,roundabout",
            "--episodes", "2", "--seed", "7", *SHORT, "--json", str(out / "r.json"), "--markdown",
            str(out / "r.md"), "--plots", str(out / "plots"), "--video", str(out / "ep.gif")]
    code = main(argv)
    assert code == 0
    return out, json.loads((out / "r.json").read_text())


def _one_line_error(capsys, code: int, *needles: str) -> str:
    captured = capsys.readouterr()
    assert code == 2, captured.err
    assert "Traceback" not in captured.err
    lines = [ln for ln in captured.err.splitlines() if ln.strip()]
    assert lines and all(ln.startswith("expertad-eval-env:") for ln in lines), captured.err
    for needle in needles:
        assert needle in captured.err, captured.err
    return captured.err


def test_demonstrator_two_episodes_writes_every_json_key(tmp_path, capsys):
    out = tmp_path / "demo.json"
    assert main(["--policy", "demonstrator", "--scenarios", "highway", "--episodes", "2", *SHORT,
                 "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "Table 1" in printed and "demonstrator(teacher)" in printed
    results = json.loads(out.read_text())
    policy = results["policies"]["demonstrator(teacher)"]
    for level in (policy["scenarios"]["highway"], policy["groups"]["overtake"], policy["overall"]):
        assert SUMMARY_KEYS <= set(level), SUMMARY_KEYS - set(level)
        assert level["episodes"] == 2
        assert set(level["latency_ms"]) >= {"median", "p90"} and level["latency_ms"]["median"] > 0
        assert level["expert_usage"] == {}  # the demonstrator has no router
        assert 0.0 <= level["driving_score"] <= 1.0 and level["mean_speed"] > 0
    assert results["config"]["seeds"] == [1000, 1001]
    assert [r["steps"] for r in policy["episode_records"]] == [3, 3]  # duration=3 at 1 Hz, no crash


def test_policies_share_seeds_and_episodes_are_reproducible(compared, checkpoint):
    _, results = compared
    seeds = {label: [(r["scenario"], r["seed"]) for r in res["episode_records"]]
             for label, res in results["policies"].items()}
    expected = [(s, 7 + i) for s in ("highway", "roundabout") for i in range(2)]
    assert all(v == expected for v in seeds.values()), seeds
    assert results["comparisons"][0]["overall"]["pairs"] == 4
    assert set(results["comparisons"][0]["scenarios"]) == {"highway", "roundabout"}
    ckpt = results["policies"]["best.pt"]
    usage = ckpt["overall"]["expert_usage"]
    assert len(usage) == 8 and sum(usage.values()) == pytest.approx(4.0)  # top-4 of 8 experts
    # Same seed, same deterministic policy -> the very same episode again.
    again = run_episode(EpisodeTask(PolicySpec("best.pt", "checkpoint", str(checkpoint)), "roundabout", 8,
                                    (("duration", 3),))).to_dict()
    first = next(r for r in ckpt["episode_records"] if r["scenario"] == "roundabout" and r["seed"] == 8)
    for key in ("steps", "speeds", "rewards", "crashed", "route_progress", "expert_counts"):
        assert again[key] == pytest.approx(first[key]), key


def test_markdown_table_shape(compared):
    out, _ = compared
    text = (out / "r.md").read_text()
    assert "| policy | episodes | DS ↑ | SR ↑ | CR ↓ | RC ↑ |" in text
    assert "| policy | overtake | give_way | overall |" in text  # Table 2, skill-group order
    assert "Paired comparison" in text and "| demonstrator(teacher) | best.pt | 4 |" in text
    assert "Expert usage" in text


def test_gif_and_pngs_are_written_and_readable(compared):
    out, _ = compared
    frames = iio.imread(out / "ep.gif", index=None)
    assert frames.ndim == 4 and frames.shape[0] == 4  # 3 decisions + the final state
    assert frames.std() > 10  # the road was drawn, not a blank frame
    pngs = sorted(p.name for p in (out / "plots").glob("*.png"))
    assert pngs == ["expert_usage_by_skill_group.png", "expert_usage_heatmap.png", "scenario_highway.png", "scenario_roundabout.png"]
    for name in pngs:
        with Image.open(out / "plots" / name) as image:
            image.verify()
        with Image.open(out / "plots" / name) as image:
            assert image.size[0] > 100 and image.size[1] > 100


def test_worker_processes_give_the_same_episode(tmp_path):
    """--workers runs episodes in spawned processes (picklable tasks); same seed, same episode.
    One episode, so the pool spawns a single process (keeps the test cheap)."""
    out = tmp_path / "w2.json"
    assert main(["--policy", "demonstrator", "--scenarios", "highway", "--episodes", "1", "--seed", "3",
                 "--override", "duration=2", "--no-progress", "--workers", "2", "--json", str(out)]) == 0
    pooled = json.loads(out.read_text())["policies"]["demonstrator(teacher)"]["episode_records"]
    inline = run_episode(EpisodeTask(PolicySpec("d", "demonstrator"), "highway", 3, (("duration", 2),)))
    assert len(pooled) == 1 and pooled[0]["seed"] == 3
    assert pooled[0]["speeds"] == pytest.approx(inline.speeds) and pooled[0]["rewards"] == pytest.approx(inline.rewards)


# ----------------------------------------------------------------------------- bad input


def test_missing_truncated_and_foreign_files_all_reported_before_running(tmp_path, capsys, checkpoint):
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(checkpoint.read_bytes()[:5000])
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": torch.zeros(3)}, foreign)
    text = tmp_path / "notes.pt"
    text.write_text("not a checkpoint\n")
    out = tmp_path / "never.json"
    code = main(["--checkpoint", str(tmp_path / "missing.pt"), str(checkpoint), str(truncated), str(foreign),
                 str(text), "--scenarios", "highway", "--episodes", "1", *SHORT, "--json", str(out)])
    err = _one_line_error(capsys, code, "missing.pt: checkpoint file not found", "truncated.pt", "foreign.pt",
                          "notes.pt", "4 of 5 checkpoints are unusable; nothing was run")
    assert str(checkpoint) not in err  # the valid one is fine, and nothing silently ran
    assert not out.exists()


def test_incompatible_observation_spec(tmp_path, capsys):
    other = _save_small_policy(tmp_path / "nine_features.pt", {"agents": (8, 4, 9)}, agent_features=9)
    code = main(["--checkpoint", str(other), "--scenarios", "highway", *SHORT])
    _one_line_error(capsys, code, "nine_features.pt", "agents has 9 features, expected 7 or 10")


def test_a_checkpoint_of_other_observation_sizes_runs_in_envs_of_its_sizes(tmp_path, capsys):
    """6 agent slots instead of 8: each checkpoint's episodes run in envs that build its observation."""
    other = _save_small_policy(tmp_path / "six_agents.pt", {"agents": (6, 4, 7)}, num_agents=6)
    code = main(["--checkpoint", str(other), "--checkpoint", str(_save_small_policy(tmp_path / "eight.pt")),
                 "--scenarios", "highway", "--episodes", "1", *SHORT])
    assert code == 0, capsys.readouterr().err


def test_incompatible_model_weights(tmp_path, capsys, checkpoint):
    tensors, meta = load_checkpoint(checkpoint)
    meta["model_cfg"]["d_model"] = 32  # the stored weights are d_model=16
    bad = save_checkpoint(tmp_path / "wrong_size.pt", tensors, meta)
    code = main(["--checkpoint", str(bad), "--scenarios", "highway", *SHORT])
    _one_line_error(capsys, code, "wrong_size.pt", "weights do not match")


def test_unknown_scenario(capsys):
    code = main(["--policy", "demonstrator", "--scenarios", "highway,moon-base", *SHORT])
    _one_line_error(capsys, code, "unknown scenario(s) 'moon-base'")


def test_unknown_override_key(capsys):
    code = main(["--policy", "demonstrator", "--scenarios", "highway", "--override", "lanes_cuont=3",
                 "--no-progress"])
    _one_line_error(capsys, code, "'lanes_cuont'", "highway")


def test_malformed_override_and_arguments(capsys):
    _one_line_error(capsys, main(["--policy", "demonstrator", "--override", "duration"]), "KEY=VALUE")
    with pytest.raises(SystemExit) as exc:
        main(["--policy", "demonstrator", "--episodes", "many"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "--episodes" in err


# ----------------------------------------------------------------------------- open loop


def test_open_loop_on_a_logged_dataset(tmp_path, capsys, checkpoint):
    episodes = []
    for seed in (0, 1):
        env = make_env("highway", seed=seed, overrides={"duration": 4}, expert_labels=True)
        try:
            episodes.append(env.rollout(10, DemonstratorPolicy(), break_when_any_done=True))
        finally:
            env.close()
    write_dataset(tmp_path / "data", episodes, {"scenarios": ["highway"]})
    out = tmp_path / "ol.json"
    assert main(["--checkpoint", str(checkpoint), "--dataset", str(tmp_path / "data"), "--json", str(out),
                 "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "| policy | L2 1s | L2 2s | L2 3s |" in printed
    report = json.loads(out.read_text())
    assert "policies" not in report or "open_loop" in report  # closed loop skipped without --scenarios
    metrics = report["open_loop"]["policies"]["best.pt"]
    for key in ("l2_1s", "l2_2s", "l2_3s", "l2_mean", "collision_1s", "collision_2s", "collision_3s",
                "action_accuracy"):
        assert key in metrics, key
    assert metrics["l2_1s"] > 0 and 0.0 <= metrics["action_accuracy"] <= 1.0
    assert metrics["collision_1s"] <= metrics["collision_2s"] <= metrics["collision_3s"]  # cumulative
    assert report["open_loop"]["transitions"] == sum(int(ep.batch_size[0]) for ep in episodes)


def test_bad_dataset_folder(tmp_path, capsys, checkpoint):
    code = main(["--checkpoint", str(checkpoint), "--dataset", str(tmp_path / "nothing"), "--no-progress"])
    assert code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and "does not exist" in err and len(err.strip().splitlines()) == 1


def test_checkpoint_labels_stay_apart():
    assert _unique_labels(["runs/a/best.pt", "runs/b/best.pt"]) == ["a/best.pt", "b/best.pt"]
    assert _unique_labels(["x/best.pt", "x/best.pt"]) == ["x/best.pt", "x/best.pt #2"]


def test_labels_name_the_checkpoints_and_are_checked(checkpoint, capsys):
    args = SimpleNamespace(policy=None, demonstrator_kind="rule", checkpoint=[str(checkpoint)] * 2, labels=["bc", "bc+ppo"])
    assert [p.label for p in _policies_from_args(args)] == ["bc", "bc+ppo"]
    code = main(["--checkpoint", str(checkpoint), str(checkpoint), "--labels", "bc", "--no-progress"])
    _one_line_error(capsys, code, "--labels gives 1 names for 2 checkpoints")


def test_policy_cache_reloads_a_checkpoint_overwritten_in_place(tmp_path):
    path = _save_small_policy(tmp_path / "last.pt")
    first, _ = load_checkpoint_policy(str(path), None)
    assert load_checkpoint_policy(str(path), None)[0] is first  # cached
    _save_small_policy(path)  # training writes last.pt again
    stat = os.stat(path)
    os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns + 1_000_000))
    assert load_checkpoint_policy(str(path), None)[0] is not first


def test_ill_typed_override_value_is_an_input_error(capsys):
    code = main(["--policy", "demonstrator", "--scenarios", "highway", "--override", "lanes_count=abc",
                 "--no-progress"])
    _one_line_error(capsys, code, "--override lanes_count='abc'", "a number", "defaults to 3")
    assert issubclass(EvalInputError, InputError)


def test_numbers_of_either_kind_are_accepted_as_overrides(tmp_path):
    out = tmp_path / "f.json"
    assert main(["--policy", "demonstrator", "--scenarios", "highway", "--episodes", "1", "--no-progress",
                 "--override", "duration=2.0", "vehicles_density=1.5", "--json", str(out)]) == 0
    assert json.loads(out.read_text())["config"]["overrides"] == {"duration": 2.0, "vehicles_density": 1.5}


def test_an_unexpected_error_keeps_its_traceback(monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("a bug in the evaluation")

    monkeypatch.setattr(evaluate, "evaluate_policies", broken)
    with pytest.raises(RuntimeError, match="a bug in the evaluation"):
        main(["--policy", "demonstrator", "--scenarios", "highway", "--episodes", "1", *SHORT])


def test_lookahead_demonstrator_runs_through_the_same_metrics(tmp_path):
    out = tmp_path / "look.json"
    assert main(["--policy", "demonstrator", "--demonstrator-kind", "lookahead", "--scenarios", "highway",
                 "--episodes", "1", "--override", "duration=2", "--no-progress", "--json", str(out)]) == 0
    policy = json.loads(out.read_text())["policies"]["demonstrator(lookahead)"]
    assert policy["policy"] == {"kind": "demonstrator", "path": None, "demonstrator": "lookahead"}
    assert policy["overall"]["episodes"] == 1 and SUMMARY_KEYS <= set(policy["overall"])


def test_compare_named_pairs_from_the_saved_json(compared, capsys):
    """python -m trainers.evaluation.compare: B - A on the shared (scenario, seed) episodes, overall and
    per scenario; a pair with itself is all ties; an unknown label is one line, exit 2."""
    from trainers.evaluation.compare import compare_pairs, main as compare_main

    out, results = compared
    a, b = list(results["policies"])
    (same,) = compare_pairs(results, [(b, b)])
    assert same["overall"]["pairs"] == 4 and same["overall"]["collision"]["mean_diff"] == 0.0
    assert same["overall"]["driving_score"]["ties"] == 4
    (comp,) = compare_pairs(results, [(a, b)])
    crashes = comp["overall"]["crashes"]
    assert comp["overall"]["collision"]["mean_diff"] == (crashes["b"] - crashes["a"]) / 4
    assert set(comp["scenarios"]) == {"highway", "roundabout"} and comp["scenarios"]["highway"]["pairs"] == 2
    assert compare_main([str(out / "r.json"), "--pair", a, b, "--markdown", str(out / "pairs.md")]) == 0
    assert f"| {a} | {b} | overall | 4 |" in (out / "pairs.md").read_text()
    capsys.readouterr()
    assert compare_main([str(out / "r.json"), "--pair", a, "nope"]) == 2
    assert "policy 'nope' is not in the results" in capsys.readouterr().err


def test_compare_joins_evaluations_of_the_same_seeds(compared, tmp_path, capsys):
    """Two saved evaluations on the same seeds are joined (the slow teacher evaluated once); a
    different seed list or a repeated label is refused with the file and the field named."""
    from trainers.evaluation.compare import main as compare_main, merge_results
    from trainers.evaluation.report import markdown_report

    out, results = compared
    a, b = list(results["policies"])
    first = {**results, "policies": {a: results["policies"][a]}}
    second = {**results, "policies": {"renamed": results["policies"][b]}}
    merged = merge_results([first, second], ["first.json", "second.json"])
    assert list(merged["policies"]) == [a, "renamed"] and merged["config"] == results["config"]
    assert "| renamed |" in markdown_report(merged)
    for name, data in (("first.json", first), ("second.json", second)):
        (tmp_path / name).write_text(json.dumps(data))
    argv = [str(tmp_path / "first.json"), str(tmp_path / "second.json"), "--pair", a, "renamed",
            "--merged-json", str(tmp_path / "all.json"), "--merged-markdown", str(tmp_path / "all.md"),
            "--merged-plots", str(tmp_path / "plots")]
    assert compare_main(argv) == 0
    joined = json.loads((tmp_path / "all.json").read_text())
    assert set(joined["policies"]) == {a, "renamed"} and joined["comparisons"][0]["overall"]["pairs"] == 4
    assert f"| {a} | renamed | 4 |" in (tmp_path / "all.md").read_text()
    assert (tmp_path / "plots" / "expert_usage_by_skill_group.png").is_file()  # the checkpoint has a router
    with pytest.raises(InputError, match="second.json: config seeds"):
        merge_results([first, {**second, "config": {**second["config"], "seeds": [5, 6]}}], ["first.json", "second.json"])
    with pytest.raises(InputError, match=re.escape(f"policy label '{a}' is already")):
        merge_results([first, first], ["first.json", "again.json"])
    # an evaluation of a scenario defined otherwise (e.g. emergency-brake before its set speeds were fixed)
    assert results["config"]["scenario_definitions"]["highway"]["env_id"] == "highway-fast-v0"
    older = copy.deepcopy(second)
    older["config"]["scenario_definitions"]["highway"]["config"]["duration"] = 99
    with pytest.raises(InputError, match="second.json: scenario.s. highway were defined otherwise"):
        merge_results([first, older], ["first.json", "second.json"])
    del older["config"]["scenario_definitions"]  # a file written before evaluations recorded them
    assert set(merge_results([first, older], ["first.json", "second.json"])["policies"]) == {a, "renamed"}
    # leaving the changed scenario out: pairs on the rest, summaries recomputed from the episodes
    from trainers.evaluation.compare import without_scenarios

    older["config"]["scenario_definitions"] = copy.deepcopy(second["config"]["scenario_definitions"])
    older["config"]["scenario_definitions"]["highway"]["config"]["duration"] = 99
    (tmp_path / "older.json").write_text(json.dumps(older))
    assert compare_main([str(tmp_path / "first.json"), str(tmp_path / "older.json"), "--pair", a, "renamed",
                         "--exclude-scenario", "highway", "--json", str(tmp_path / "rest.json")]) == 0
    (rest,) = json.loads((tmp_path / "rest.json").read_text())
    assert rest["overall"]["pairs"] == 2 and set(rest["scenarios"]) == {"roundabout"}
    only = without_scenarios(first, ["highway"])
    kept = [r for r in first["policies"][a]["episode_records"] if r["scenario"] == "roundabout"]
    assert only["policies"][a]["overall"]["episodes"] == len(kept) == 2
    assert only["policies"][a]["overall"]["collision_rate"] == sum(r["crashed"] for r in kept) / 2
    with pytest.raises(InputError, match="--exclude-scenario exit: not in its scenarios"):
        without_scenarios(first, ["exit"])
    capsys.readouterr()
    assert compare_main([str(tmp_path / "first.json"), str(tmp_path / "first.json"), "--pair", a, a]) == 2
    assert "already in an earlier file" in capsys.readouterr().err
