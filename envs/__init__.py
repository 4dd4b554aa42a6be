"""Driving scenarios, the structured observation, transforms, demonstrator and trajectory logging."""

from envs.scenarios import SCENARIOS, SKILL_GROUPS, Scenario, get_scenario, scenarios_in_group

__all__ = ["SCENARIOS", "SKILL_GROUPS", "Scenario", "get_scenario", "scenarios_in_group"]

try:  # make_env arrives with the environment module; keep the registry importable on its own.
    from envs.make import make_env  # noqa: F401

    __all__.append("make_env")
except ImportError:  # pragma: no cover - only while envs/make.py does not exist yet
    pass
