"""Dataset round trip, BC targets, integrity checks (Minari-style) and clear errors."""

import json
import shutil
import subprocess
import sys
import warnings

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from envs.collect import _job, collect, collect_episode, dispatch_order, main as collect_main, unpack_episode
from envs.dataset import DatasetError, _to_ego_frame, load_dataset, write_dataset
from expertad.errors import InputError

warnings.filterwarnings("ignore", category=DeprecationWarning)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("ds") / "demo"
    # the rule driver: these tests are about the dataset, and it is the cheap driver (the teacher
    # of intersection is the search, 1 s per decision)
    manifest = collect(["intersection"], 2, 5, str(out), workers=1, progress=False, demonstrator="rule")
    return out, manifest


def _copy(dataset, tmp_path):
    dst = tmp_path / "copy"
    shutil.copytree(dataset[0], dst)
    return dst


def test_round_trip_and_counts(dataset):
    out, manifest = dataset
    ds = load_dataset(out, val_fraction=0.5, seed=0)
    data = torch.cat([ds.train, ds.val])
    assert data.batch_size[0] == manifest["transitions"] == sum(manifest["episode_lengths"])
    assert len(ds.train_episodes) == len(ds.val_episodes) == 1
    assert set(ds.train["episode"].tolist()).isdisjoint(ds.val["episode"].tolist())
    raw = TensorDict.load_memmap(str(out / "data"))
    order = torch.argsort(torch.cat([ds.train["episode"], ds.val["episode"]]), stable=True)
    assert (data[order] == raw).all()
    assert manifest["stats"]["intersection"]["episodes"] == 2
    assert set(manifest["files"]) and all(len(f["sha256"]) == 64 for f in manifest["files"].values())


def test_integrity_minari_style(dataset):
    out, manifest = dataset
    data = load_dataset(out, val_fraction=0.0).train
    a = data["action"]
    assert ((a >= 0) & (a < 5)).all()
    assert data["action_mask"].gather(-1, a.reshape(-1, 1)).all(), "an action outside its available set"
    done = data["next", "done"].squeeze(-1)
    ep = data["episode"]
    for e in ep.unique():
        idx = (ep == e).nonzero().squeeze(-1)
        assert done[idx[-1]] and not done[idx[:-1]].any(), "episode must end with exactly one done"
        for key in ("bev", "agents", "ego", "ego_world", ("nav", "ref_points")):
            assert torch.equal(data["next", key][idx[:-1]], data[key][idx[1:]]), f"next {key} != obs at t+1"


def test_waypoints_equal_logged_future(dataset):
    out, _ = dataset
    data = load_dataset(out, val_fraction=0.0).train
    ep = data["episode"]
    for e in ep.unique():
        d = data[ep == e]
        T = d.batch_size[0]
        world = torch.cat([d["ego_world"], d["next", "ego_world"][-1:]])
        for t in range(T):
            for j, h in enumerate((1, 2, 3)):
                if t + h <= T:
                    assert d["future_ego_mask"][t, j]
                    want = _to_ego_frame(world[t + h, :2].double(), world[t].double()).float()
                    torch.testing.assert_close(d["future_ego"][t, j], want, atol=1e-3, rtol=0)
                else:
                    assert not d["future_ego_mask"][t, j]
        # an agent that is still in the K slots one step later has its logged position as target
        k_ok = d["future_agents_mask"][:-1, :, 0]
        assert k_ok.any()


def test_agent_targets_synthetic(tmp_path):
    T = 4
    ego = torch.tensor([[float(t), 0.0, 0.0] for t in range(T)])
    agents = torch.tensor([[[10.0 + t, 1.0, 0.0], [0.0, 0.0, 0.0]] for t in range(T)])
    ids = torch.tensor([[7, -1]] * T)
    ids[2] = torch.tensor([-1, 7])  # the agent moves to slot 1 at t=2
    agents[2] = torch.tensor([[0.0, 0.0, 0.0], [12.0, 1.0, 0.0]])
    nxt = lambda x: torch.cat([x[1:], x[-1:]])
    ep = TensorDict({
        "action": torch.ones(T, dtype=torch.int64), "ego_world": ego, "agents_world": agents, "agent_ids": ids,
        "next": {"ego_world": nxt(ego), "agents_world": nxt(agents), "agent_ids": nxt(ids),
                 "reward": torch.zeros(T, 1), "done": torch.zeros(T, 1, dtype=torch.bool),
                 "terminated": torch.zeros(T, 1, dtype=torch.bool), "truncated": torch.zeros(T, 1, dtype=torch.bool)},
    }, batch_size=[T])
    write_dataset(tmp_path / "syn", [ep])
    d = load_dataset(tmp_path / "syn", val_fraction=0.0).train
    # at t=0, the agent (id 7, slot 0) is at world (12, 1) at t=2: 12 m ahead of the ego at the
    # origin and, highway-env's world y pointing to the ego's right, 1 m to its right (ego y = -1)
    assert d["future_agents_mask"][0, 0].tolist() == [True, True, True]
    torch.testing.assert_close(d["future_agents"][0, 0, 1], torch.tensor([12.0, -1.0]))
    torch.testing.assert_close(d["future_ego"][0], torch.tensor([[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]]))
    assert d["future_ego_mask"][2].tolist() == [True, True, False]
    assert not d["future_agents_mask"][0, 1].any()


def test_refuses_overwrite_and_no_partial(dataset, tmp_path):
    out, _ = dataset
    assert collect_main(["--scenario", "intersection", "--episodes", "1", "--out", str(out)]) == 2
    with pytest.raises(DatasetError, match="not empty"):
        collect(["intersection"], 1, 0, str(out))
    assert not list(out.parent.glob(".*partial*"))


def test_user_errors_are_input_errors_and_exit_2(tmp_path, capsys):
    assert issubclass(DatasetError, InputError)
    assert collect_main(["--scenario", "autobahn", "--episodes", "1", "--out", str(tmp_path / "a")]) == 2
    assert collect_main(["--scenario", "merge", "--episodes", "0", "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 2 and "unknown scenario 'autobahn'" in err[0] and "--episodes must be >= 1" in err[1]


def test_missing_folder(tmp_path):
    with pytest.raises(DatasetError, match="does not exist"):
        load_dataset(tmp_path / "nope")


def test_missing_manifest(dataset, tmp_path):
    dst = _copy(dataset, tmp_path)
    (dst / "manifest.json").unlink()
    with pytest.raises(DatasetError, match="manifest.json"):
        load_dataset(dst)


def test_missing_file(dataset, tmp_path):
    dst = _copy(dataset, tmp_path)
    (dst / "data" / "action.memmap").unlink()
    with pytest.raises(DatasetError, match="action.memmap.*missing"):
        load_dataset(dst)


def test_truncated_file(dataset, tmp_path):
    dst = _copy(dataset, tmp_path)
    f = dst / "data" / "bev.memmap"
    f.write_bytes(f.read_bytes()[:100])
    with pytest.raises(DatasetError, match="bev.memmap.*truncated"):
        load_dataset(dst)


def test_checksum_mismatch(dataset, tmp_path):
    dst = _copy(dataset, tmp_path)
    f = dst / "data" / "ego.memmap"
    b = bytearray(f.read_bytes())
    b[10] ^= 0xFF
    f.write_bytes(bytes(b))
    with pytest.raises(DatasetError, match="ego.memmap.*checksum"):
        load_dataset(dst)
    load_dataset(dst, verify_checksums=False)  # same size, so only the checksum catches it


def test_schema_mismatch(dataset, tmp_path):
    dst = _copy(dataset, tmp_path)
    m = json.loads((dst / "manifest.json").read_text())
    m["schema_version"] = 99
    (dst / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(DatasetError, match="schema_version 99"):
        load_dataset(dst)


def test_expected_shapes(dataset):
    out, _ = dataset
    load_dataset(out, expected_shapes={"bev": (4, 4, 32, 32), ("nav", "ref_points"): (5, 3)})
    with pytest.raises(DatasetError, match="'bev'.*expects \\[4, 4, 64, 64\\]"):
        load_dataset(out, expected_shapes={"bev": (4, 4, 64, 64)})
    with pytest.raises(DatasetError, match="'lidar'.*missing"):
        load_dataset(out, expected_shapes={"lidar": (16,)})


def test_manifest_names_who_drove(dataset, tmp_path):
    assert dataset[1]["demonstrator"] == "rule" and dataset[1]["demonstrator_per_scenario"] == {"intersection": "rule"}
    manifest = collect(["merge"], 1, 0, str(tmp_path / "t"), progress=False)  # the default: each scenario's teacher
    assert manifest["demonstrator"] == "teacher" and manifest["demonstrator_per_scenario"] == {"merge": "rule"}
    with pytest.raises(ValueError, match="--demonstrator 'oracle'"):
        collect(["merge"], 1, 0, str(tmp_path / "o"), demonstrator="oracle")
    assert not (tmp_path / "o").exists()  # refused before anything is written


def test_two_workers_collect_the_same_episodes(dataset, tmp_path):
    """Seed ranges per worker: the parallel collection equals the serial one, episode by episode."""
    out, manifest = dataset
    collect(["intersection"], 2, 5, str(tmp_path / "par"), workers=2, progress=False, demonstrator="rule")
    serial = load_dataset(out, val_fraction=0.0).train
    parallel = load_dataset(tmp_path / "par", val_fraction=0.0).train
    assert serial.batch_size == parallel.batch_size
    for key in ("action", "ego_world", "bev", ("next", "reward")):
        assert torch.equal(serial[key], parallel[key]), key


def _leaves(obj):
    if isinstance(obj, (tuple, list)):
        for x in obj:
            yield from _leaves(x)
    else:
        yield obj


def test_worker_results_are_plain_numpy():
    """What a worker sends back must not be a torch tensor (shared through one file descriptor each)."""
    index, scenario, seed, packed = _job((7, "two-way", 3, "rule"))
    assert (index, scenario, seed) == (7, "two-way", 3)
    leaves = list(_leaves(packed))
    assert not any(isinstance(x, torch.Tensor) for x in leaves)
    assert any(isinstance(x, np.ndarray) for x in leaves)
    td, ref = unpack_episode(packed), collect_episode("two-way", 3)
    assert td.batch_size == ref.batch_size and set(td.keys(True, True)) == set(ref.keys(True, True))
    for key in ref.keys(True, True):
        assert td[key].dtype == ref[key].dtype and torch.equal(td[key], ref[key]), key


def test_dispatch_interleaves_scenarios():
    jobs = [("a", 0, "rule"), ("a", 1, "rule"), ("a", 2, "rule"), ("b", 0, "rule"), ("b", 1, "rule")]
    assert dispatch_order(jobs) == [0, 3, 1, 4, 2]


_FD_SCRIPT = """
import resource, sys
from envs.collect import run_jobs
soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
resource.setrlimit(resource.RLIMIT_NOFILE, (min(128, hard), hard))
jobs = [(name, s, "rule") for name in ("two-way", "merge") for s in range(5)]
res = run_jobs(jobs, 2, progress=False)
assert [(n, s) for n, s, _ in res] == [(n, s) for n, s, _ in jobs], res
print("OK", sum(td.batch_size[0] for _, _, td in res))
"""


def test_two_workers_many_episodes_under_a_low_open_file_limit():
    """Episodes through 2 workers with only 128 open files allowed (tensors sent back through the pool
    keep one descriptor each in the parent: ~50 fields x 10 episodes would exceed it); results come
    back in (scenario, seed) order."""
    r = subprocess.run([sys.executable, "-c", _FD_SCRIPT], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0 and "OK" in r.stdout, r.stderr[-2000:]


def test_per_group_balances_skill_groups():
    from envs.collect import episodes_per_scenario

    all8 = ["highway", "highway-dense", "merge", "roundabout", "intersection", "exit", "two-way", "emergency-brake"]
    counts = episodes_per_scenario(all8, 10, per_group=True)
    # overtake = highway, highway-dense, two-way (4 + 3 + 3); give_way = roundabout, intersection (5 + 5)
    assert counts == {"highway": 4, "highway-dense": 3, "merge": 10, "roundabout": 5, "intersection": 5,
                      "exit": 10, "two-way": 3, "emergency-brake": 10}
    assert episodes_per_scenario(["highway", "merge"], 3) == {"highway": 3, "merge": 3}
    with pytest.raises(InputError, match="no episode for two-way"):
        episodes_per_scenario(["highway", "highway-dense", "two-way"], 2, per_group=True)


def test_stale_scenarios_compare_config_and_driver_parameters(monkeypatch):
    """A manifest entry is stale when the scenario's config or the rule driver's parameters differ
    from today's; a manifest without recorded parameters reads as PARAMS_BEFORE_RECORDING."""
    import copy

    from envs.collect import stale_scenarios
    from envs.scenarios import scenario_definition
    import dataclasses

    from envs.demonstrator.params import SCENARIO_PARAMS, driver_params

    # as if highway's teacher had moved to the smooth speed choice after the manifests began recording
    monkeypatch.setitem(SCENARIO_PARAMS, "highway", dataclasses.replace(SCENARIO_PARAMS["highway"],
                                                                        speed_choice="sustainable"))

    names = ["highway", "roundabout"]
    fresh = {"scenarios": {n: scenario_definition(n) for n in names}, "driver_params": {n: driver_params(n) for n in names}}
    assert stale_scenarios(fresh) == []
    other_config = copy.deepcopy(fresh)
    other_config["scenarios"]["roundabout"]["config"]["duration"] = 99
    assert stale_scenarios(other_config) == ["roundabout"]
    other_params = copy.deepcopy(fresh)
    other_params["driver_params"]["highway"]["horizon"] = 9.0
    assert stale_scenarios(other_params) == ["highway"]
    unrecorded = {"scenarios": fresh["scenarios"]}  # written before the manifests recorded the parameters
    expected = sorted(n for n in names if SCENARIO_PARAMS[n].speed_choice != "threshold")
    assert expected == ["highway"] and stale_scenarios(unrecorded) == expected
    # a parameter added after the manifest was written reads as PARAMS_BEFORE_RECORDING (idle_above_top_speed
    # False): stale only where today's value differs (intersection), not everywhere
    names = ["highway", "intersection"]
    older = {"scenarios": {n: scenario_definition(n) for n in names},
             "driver_params": {n: {k: v for k, v in driver_params(n).items() if k != "idle_above_top_speed"} for n in names}}
    assert stale_scenarios(older) == ["intersection"]
    del older["driver_params"]["highway"]  # a scenario the record leaves out
    assert stale_scenarios(older) == ["highway", "intersection"]


def test_stale_scenarios_compare_the_search_parameters_where_the_search_labelled(monkeypatch):
    """A search-labelled scenario is stale when the search's parameters differ from today's; a manifest
    without them reads as SEARCH_PARAMS_BEFORE_RECORDING; a rule-labelled scenario ignores them."""
    import copy
    import dataclasses

    from envs.collect import stale_scenarios
    from envs.demonstrator.params import (SCENARIO_SEARCH_PARAMS, SEARCH_PARAMS_BEFORE_RECORDING, SearchParams,
                                          driver_params, search_params)
    from envs.scenarios import scenario_definition

    names = ["exit", "intersection"]
    manifest = {"scenarios": {n: scenario_definition(n) for n in names},
                "driver_params": {n: driver_params(n) for n in names},
                "demonstrator": "teacher", "demonstrator_per_scenario": {"exit": "search", "intersection": "rule"},
                "search_params": {"exit": search_params("exit")}}
    assert stale_scenarios(manifest) == []
    monkeypatch.setitem(SCENARIO_SEARCH_PARAMS, "exit", dataclasses.replace(SCENARIO_SEARCH_PARAMS["exit"], depth=7))
    monkeypatch.setitem(SCENARIO_SEARCH_PARAMS, "intersection", SearchParams(depth=7))
    assert stale_scenarios(manifest) == ["exit"]  # intersection was labelled by the rule driver
    unrecorded = copy.deepcopy(manifest)
    del unrecorded["search_params"]
    monkeypatch.setitem(SCENARIO_SEARCH_PARAMS, "exit", SearchParams(**SEARCH_PARAMS_BEFORE_RECORDING))
    assert stale_scenarios(unrecorded) == []
    monkeypatch.setitem(SCENARIO_SEARCH_PARAMS, "exit", SearchParams(beam=2))
    assert stale_scenarios(unrecorded) == ["exit"]
