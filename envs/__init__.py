"""Driving scenarios, the structured observation, transforms, demonstrator and trajectory logging."""

from envs.make import make_env
from envs.observation import ObservationConfig
from envs.scenarios import SCENARIOS, SKILL_GROUPS, Scenario, get_scenario, scenarios_in_group

__all__ = ["SCENARIOS", "SKILL_GROUPS", "Scenario", "get_scenario", "scenarios_in_group", "make_env", "ObservationConfig"]
