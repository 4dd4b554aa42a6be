"""One scenario's episodes of a dataset, written as a dataset of their own (BC targets recomputed):

    python results/teacher_learnability/subset.py data/all8_teacher_g100 highway-dense data/hd_search_s0
    python results/teacher_learnability/subset.py data/exit_v2_s0 exit data/exit_old_s0 33   # the first 33 only

The manifest keeps the source's fields for that scenario (definition, seeds, who labelled it, search
parameters) and names the source, so BC's stale-scenario check reads it as it read the source.
"""
import sys

from envs.dataset import load_dataset, read_manifest, write_dataset

TARGETS = ("future_ego", "future_ego_mask", "future_agents", "future_agents_mask", "episode")


def main(src: str, scenario: str, out: str, first: str | None = None) -> None:
    manifest = read_manifest(src)
    picked = [e["episode"] for e in manifest["episode_index"] if e["scenario"] == scenario]
    if first is not None:
        picked = picked[:int(first)]
    if not picked:
        raise SystemExit(f"{src} has no {scenario!r} episodes")
    data = load_dataset(src, val_fraction=0.0).train
    episodes = [data[data["episode"] == i].exclude(*TARGETS) for i in picked]
    extra = {f: {scenario: manifest[f][scenario]} for f in ("scenarios", "seeds", "demonstrator_per_scenario", "driver_params", "search_params")
             if manifest.get(f) and scenario in manifest[f]}
    seeds = {e["episode"]: e["seed"] for e in manifest["episode_index"]}
    write_dataset(out, episodes, {
        **extra, "demonstrator": manifest.get("demonstrator"),
        "episode_index": [{"episode": j, "scenario": scenario, "seed": seeds[i]} for j, i in enumerate(picked)],
        "recipe": {"subset_of": src, "scenario": scenario, "source_episodes": picked},
    }, stats_by={scenario: list(range(len(picked)))})
    print(f"{out}: {len(picked)} {scenario} episodes of {src}")


if __name__ == "__main__":
    main(*sys.argv[1:5])
