"""trainers/experiments.py: the table1 smoke end to end (and its resume), config checks, stats and verdicts."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

from trainers.common.cli import compose_config
from trainers.experiments.runner import prepare
from trainers.experiments.schema import register_experiments_schema
from trainers.experiments.spec import ConfigError, resolve_plan
from trainers.experiments.stats import (
    FAILS,
    HOLDS,
    UNDECIDED,
    combine,
    episode_test,
    mutual_information,
    seed_level,
    seed_test,
    verdict,
)
from trainers.experiments.store import ResultStore

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENTS = ("table1", "top_k", "tau", "ablation", "transfer", "specialisation")
CELL_FIELDS = {"variant", "seed", "config", "config_hash", "checkpoint_sha256", "metrics", "wall_s", "model", "times"}


def _run(args: list[str], timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "trainers/experiments.py", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


def test_config_cost_is_counted_once_per_config(monkeypatch):
    """prepare() asks for every variant's cost each time it runs; a config's FLOPs are counted once
    per process (a forward pass under FlopCounterMode, 1-4 s each), and callers get a copy."""
    from trainers.experiments import costs

    built = []
    real_build = costs.build_model
    monkeypatch.setattr(costs, "build_model", lambda cfg: built.append(cfg) or real_build(cfg))
    cfg = {"kind": "dense", "d_model": 32, "heads": 2}
    first = costs.config_cost(cfg)
    first["params"] = -1  # a caller's change must not reach the cache
    second = costs.config_cost(dict(reversed(list(cfg.items()))))  # the same config, keys in another order
    assert len(built) <= 1 and second["params"] > 0 and second["gflops"] > 0
    assert costs.config_cost({**cfg, "d_model": 48})["params"] > second["params"]


def _compose(*overrides: str):
    register_experiments_schema()
    return compose_config("experiments", list(overrides))


def test_table1_smoke_end_to_end_then_resume_skips_finished_cells(tmp_path, capsys):
    args = ["experiment=table1", "size=smoke", "workers=1", f"out_dir={tmp_path / 'res'}",
            f"work_dir={tmp_path / 'work'}", f"recipe.data.collect.out={tmp_path / 'data'}"]
    first = _run(args)
    assert first.returncode == 0, first.stderr[-3000:]
    assert "estimated run time" in first.stderr
    res = tmp_path / "res"
    cells = [json.loads(line) for line in (res / "cells.jsonl").read_text().splitlines()]
    assert [(c["variant"], c["seed"]) for c in cells] == [("expert-ads", 0), ("dense-params", 0), ("dense-compute", 0)]
    for c in cells:
        assert CELL_FIELDS <= set(c), CELL_FIELDS - set(c)
        assert len(c["checkpoint_sha256"]) == 64
        assert c["metrics"]["heldout"]["overall"]["episodes"] == 2
    episodes = (res / "episodes.jsonl").read_text().splitlines()
    assert len(episodes) == 3 * 2
    row = json.loads(episodes[0])
    assert {"variant", "seed", "scenario", "eval_seed", "collision", "driving_score", "expert_counts"} <= set(row)
    table = (res / "table.md").read_text()
    assert "| expert-ads |" in table and "## Claims" in table and "GFLOPs" in table
    claims = json.loads((res / "claims.json").read_text())
    assert {c["verdict"] for c in claims["claims"]} <= {HOLDS, FAILS, UNDECIDED}
    assert (res / "metrics.png").read_bytes()[:4] == b"\x89PNG"
    assert (res / "specialisation.png").exists()

    before = (res / "cells.jsonl").read_bytes()
    # the rerun through run_experiment in this process (the command line itself ran just above): the
    # same skip of finished cells, without a second interpreter start-up
    from trainers.experiments.runner import run_experiment

    capsys.readouterr()
    run_experiment(_compose(*args))
    second = capsys.readouterr()
    assert "3 already done" in second.err and "cell expert-ads seed 0 done" not in second.err
    assert (res / "cells.jsonl").read_bytes() == before  # nothing appended, nothing rewritten
    assert len((res / "episodes.jsonl").read_text().splitlines()) == 6


BAD_CONFIGS = {
    "experiment": (["experiment=nope"], "experiment"),
    "size": (["size=huge"], "size='huge': expected one of smoke, reduced, full"),
    "workers": (["workers=0"], "workers=0: expected an integer >= 1"),
}
IN_PROCESS = {"experiment"}  # refused by run_trainer's check before Hydra runs: the same main() in this process


@pytest.fixture(scope="module")
def bad_config_runs(tmp_path_factory):
    """The bad command lines that Hydra runs (the plan's checks), as subprocesses side by side
    (tests/_concurrent.py): each is an interpreter start-up and a one-line error."""
    from _concurrent import run_side_by_side

    out = tmp_path_factory.mktemp("bad")
    return run_side_by_side({case: (lambda args=args: _run([*args, "dry_run=true", f"out_dir={out}"], timeout=60))
                             for case, (args, _message) in BAD_CONFIGS.items() if case not in IN_PROCESS})


def _run_in_process(args: list[str], monkeypatch, capsys) -> SimpleNamespace:
    """trainers/experiments.py's main() in this process, for a command line refused before Hydra runs."""
    import runpy

    main = runpy.run_path(str(ROOT / "trainers" / "experiments.py"), run_name="experiments_cli")["main"]
    monkeypatch.setattr(sys, "argv", ["experiments.py", *args])
    capsys.readouterr()
    with pytest.raises(SystemExit) as exit_info:
        main()
    return SimpleNamespace(returncode=exit_info.value.code, stderr=capsys.readouterr().err)


@pytest.mark.parametrize("case", list(BAD_CONFIGS))
def test_bad_config_is_one_line_and_exit_2(case, request, tmp_path, monkeypatch, capsys):
    args, message = BAD_CONFIGS[case]
    if case in IN_PROCESS:
        proc = _run_in_process([*args, "dry_run=true", f"out_dir={tmp_path}"], monkeypatch, capsys)
    else:
        proc = request.getfixturevalue("bad_config_runs")[case]
    assert proc.returncode == 2, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("experiments.py: error:") and message in lines[0], lines


@pytest.mark.parametrize("name", EXPERIMENTS)
def test_every_experiment_expands_and_checks_at_every_size(name):
    for size in ("smoke", "full"):
        plan, cells, costs = prepare(_compose(f"experiment={name}", f"size={size}"))
        assert plan.name == name and len(cells) == len(plan.variants) * len(plan.seeds)
        assert set(costs) == set(plan.variants) and all(c["params"] > 0 for c in costs.values())
        assert len({c.work_dir for c in cells}) == len(cells)
        if size != "smoke":
            assert len(plan.seeds) >= 3
        for cell in cells:
            assert any(o.startswith("data.path=") for o in cell.bc_overrides)


def test_a_changed_default_model_changes_the_cell_hash(monkeypatch):
    """The work folders key on the resolved model, not only on the overrides: when a default model
    field changes (here: expert_ffn, as it did on 2026-12-21) an old run is not reused."""
    from trainers.experiments import cells as cells_module

    _plan, before, _costs = prepare(_compose("experiment=top_k", "size=smoke"))
    real = cells_module.model_config
    monkeypatch.setattr(cells_module, "model_config",
                        lambda cfg: real(cfg).replace(expert_ffn=not real(cfg).expert_ffn))
    _plan, after, _costs = prepare(_compose("experiment=top_k", "size=smoke"))
    assert [c.variant for c in before] == [c.variant for c in after]
    assert all(b.config_hash != a.config_hash and b.work_dir != a.work_dir for b, a in zip(before, after))


def test_table1_dense_baselines_match_parameters_and_compute():
    _plan, _cells, costs = prepare(_compose("experiment=table1", "size=full"))
    expert, same_params, same_compute = costs["expert-ads"], costs["dense-params"], costs["dense-compute"]
    assert abs(same_params["params"] / expert["params"] - 1) < 0.05
    assert abs(same_compute["gflops"] / expert["gflops"] - 1) < 0.10


def test_plan_rejects_bad_claims_and_variants():
    cfg = _compose("experiment=top_k", "size=smoke", "sizes.smoke.variants=[top-3]")
    with pytest.raises(ConfigError, match="sizes.smoke.variants"):
        resolve_plan(cfg)
    cfg = _compose("experiment=top_k", "experiment.claims=[{id: x, a: top-9, b: top-4, metric: ds, better: up}]")
    with pytest.raises(ConfigError) as err:
        resolve_plan(cfg)
    text = str(err.value)
    assert "a='top-9'" in text and "metric='ds'" in text and "better='up'" in text
    cfg = _compose("experiment=top_k", "recipe.eval.splits.heldout.scenarios=[moon]")
    with pytest.raises(ConfigError, match="unknown scenario"):
        resolve_plan(cfg)
    cfg = _compose("experiment=top_k", "size=smoke", "+recipe.eval.splits.heldout.overrides.lanes_count=4")
    with pytest.raises(ConfigError, match="lanes_count"):
        resolve_plan(cfg)


def _rows(variant, outcomes, seeds=(0, 1, 2), metric="collision"):
    return [{"variant": variant, "seed": s, "split": "heldout", "scenario": "highway", "eval_seed": i,
             metric: v} for s in seeds for i, v in enumerate(outcomes)]


def test_paired_tests_and_verdicts():
    dense = _rows("dense", [1] * 12 + [0] * 8)
    expert = _rows("expert", [0] * 12 + [0] * 8)
    ep = episode_test(dense, expert, "collision")
    assert ep["pairs"] == 60 and ep["b_lower"] == 36 and ep["p_value"] < 1e-6
    seeds = seed_test(seed_level(dense, "collision")["per_seed"], seed_level(expert, "collision")["per_seed"])
    assert seeds["seeds"] == 3 and seeds["mean_diff"] == pytest.approx(-0.6)
    assert verdict("lower", ep, seeds, 0.05)[0] == HOLDS
    assert verdict("higher", ep, seeds, 0.05)[0] == FAILS  # significant, the other way
    tiny = episode_test(_rows("a", [1, 0]), _rows("b", [0, 0]), "collision")
    assert verdict("lower", tiny, seed_test({0: 0.5, 1: 0.5}, {0: 0.0, 1: 0.5}), 0.05)[0] == UNDECIDED
    one_seed = seed_test({0: 0.5}, {0: 0.0})
    assert verdict("lower", ep, one_seed, 0.05) == (UNDECIDED, "fewer than 2 training seeds")
    ds_a = _rows("a", [0.5 + 0.01 * i for i in range(20)], metric="driving_score")
    ds_b = _rows("b", [0.5 + 0.01 * i + 0.001 for i in range(20)], metric="driving_score")
    cont = episode_test(ds_a, ds_b, "driving_score")
    assert cont["test"] == "Wilcoxon signed-rank" and cont["p_value"] < 0.05
    assert verdict("higher", cont, seed_test({0: 0.6, 1: 0.6}, {0: 0.601, 1: 0.601}), 0.05, margin=0.05)[0] == HOLDS
    flat = episode_test(ds_a, ds_a, "driving_score")
    assert verdict("higher", flat, seed_test({0: 0.6, 1: 0.6}, {0: 0.6, 1: 0.6}), 0.05, margin=0.05)[0] == FAILS
    results = {"x": {"verdict": HOLDS}, "y": {"verdict": UNDECIDED}, "z": {"verdict": FAILS}}
    assert combine({"id": "c", "all_of": ["x", "x"]}, results)["verdict"] == HOLDS
    assert combine({"id": "c", "all_of": ["x", "y"]}, results)["verdict"] == UNDECIDED
    assert combine({"id": "c", "all_of": ["y", "z"]}, results)["verdict"] == FAILS


def test_mutual_information_of_specialised_and_shared_experts():
    special = [{"scenario": s, "expert_counts": [10, 0] if s == "a" else [0, 10]} for s in "ab" * 10]
    mi = mutual_information(special, permutations=200)
    assert mi["mi_bits"] == pytest.approx(1.0) and mi["normalised"] == pytest.approx(1.0) and mi["p_value"] < 0.01
    shared = [{"scenario": s, "expert_counts": [5, 5]} for s in "ab" * 10]
    assert mutual_information(shared, permutations=50)["mi_bits"] == pytest.approx(0.0)


def test_store_appends_whole_lines_and_drops_a_torn_tail(tmp_path):
    store = ResultStore(tmp_path)
    store.add({"variant": "v", "seed": 0, "config_hash": "h"}, [{"variant": "v", "seed": 0}])
    with open(store.cells_path, "a") as fh:
        fh.write('{"variant": "w", "se')  # killed mid-write
    assert store.finished() == {("v", 0, "h")}
    store.add({"variant": "v", "seed": 1, "config_hash": "h"}, [])
    lines = store.cells_path.read_text().splitlines()
    assert [json.loads(line)["seed"] for line in lines] == [0, 1]
    assert len(store.rebuild_episodes(store.current({("v", 0, "h"), ("v", 1, "h")}))) == 1
