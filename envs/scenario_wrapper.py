"""`ScenarioWrapper` (gymnasium): one registered scenario's structured observation, the unified 5-action
space with its mask, scripted events (emergency brake), episode facts and the optional demonstrator label.

Layer 2 of `envs.make.make_env` (the raw highway-env env inside, torchrl's `GymWrapper` outside).
Masked actions: sending an action whose `action_mask` entry is False executes IDLE (keep lane and target
speed) instead; it never turns into another manoeuvre.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from torchrl.data import Bounded, Categorical, Composite, Unbounded

from envs.events import LeadBrakeEvent
from envs.observation import (
    ACCEL_CLIP,
    AGENT_FEATURES,
    COMMAND_FOLLOW,
    COMMAND_RIGHT,
    LATERAL_OFFSET_CLIP,
    N_COMMANDS,
    POSITION_CLIP,
    SPEED_CLIP,
    VELOCITY_CLIP,
    YAW_RATE_CLIP,
    ObservationBuilder,
    ObservationConfig,
)
from envs.scenarios import Scenario
from envs.simulator import in_exit_lane, lanes_to_exit, restore_vehicle_class_defaults
from envs.transforms import LANES_TO_GOAL_KEY
from expertad.contract import ACTION_NAMES, NUM_ACTIONS, Action

# intersection-v0's arrival test uses 25 m into the exit lane; we use the same for the roundabout.
ARRIVAL_DISTANCE = 25.0  # [m]
# exit: `nav.command` says "turn right" while the end of the exit lane is at most this far ahead and the ego
# is not in the exit lane yet (6 lane changes at ~25 m/s take ~150 m).
EXIT_COMMAND_DISTANCE = 300.0  # [m]
# Progress of the route goals ("exit", "pass") stays below this until the goal is reached.
PROGRESS_BEFORE_GOAL = 0.99
FACTS_KEY = "expertad"


def _box(low: list[float], high: list[float], shape: tuple[int, ...]) -> spaces.Box:
    """Box whose last axis has per-feature bounds."""
    lo = np.broadcast_to(np.asarray(low, dtype=np.float32), shape).copy()
    hi = np.broadcast_to(np.asarray(high, dtype=np.float32), shape).copy()
    return spaces.Box(lo, hi, shape=shape, dtype=np.float32)


def observation_space(config: ObservationConfig) -> spaces.Dict:
    s = config.shapes
    p, v = POSITION_CLIP, VELOCITY_CLIP
    intent = config.agent_features - AGENT_FEATURES  # the turn intent's one-hot, in [0, 1]
    return spaces.Dict(
        {
            "bev": spaces.Box(-1.0, 1.0, shape=s["bev"], dtype=np.float32),
            "agents": _box([0, -p, -p, -v, -v, -1, -1] + [0] * intent, [1, p, p, v, v, 1, 1] + [1] * intent, s["agents"]),
            "map": _box([0, -p, -p, -1, -1], [1, p, p, 1, 1], s["map"]),
            "ego": _box(
                [-SPEED_CLIP, -1, -1, -YAW_RATE_CLIP, -ACCEL_CLIP, -LATERAL_OFFSET_CLIP],
                [SPEED_CLIP, 1, 1, YAW_RATE_CLIP, ACCEL_CLIP, LATERAL_OFFSET_CLIP],
                s["ego"],
            ),
            "nav": spaces.Dict(
                {
                    "command": spaces.Box(0.0, 1.0, shape=s[("nav", "command")], dtype=np.float32),
                    "ref_points": _box([0, -p, -p], [1, p, p], s[("nav", "ref_points")]),
                }
            ),
        }
    )


def facts_spec(config: ObservationConfig, expert_labels: bool, lane_progress: bool = False) -> Composite:
    """Specs of the non-observation keys the wrapper writes at reset and every step (`lanes_to_goal`
    only with `lane_progress`, so that the env's keys are as before without it)."""
    K = config.agents_count
    spec = Composite(
        action_mask=Categorical(2, shape=(NUM_ACTIONS,), dtype=torch.bool),
        crashed=Categorical(2, shape=(1,), dtype=torch.bool),
        on_road=Categorical(2, shape=(1,), dtype=torch.bool),
        arrived=Categorical(2, shape=(1,), dtype=torch.bool),
        speed=Unbounded(shape=(1,), dtype=torch.float32),  # [m/s]
        route_progress=Bounded(0.0, 1.0, shape=(1,), dtype=torch.float32),
        ego_world=Unbounded(shape=(3,), dtype=torch.float32),  # x m, y m, heading rad
        agents_world=Unbounded(shape=(K, 3), dtype=torch.float32),
        agent_ids=Unbounded(shape=(K,), dtype=torch.int64),
    )
    if expert_labels:
        spec["expert_action"] = Categorical(NUM_ACTIONS, shape=(), dtype=torch.int64)
    if lane_progress:
        spec[LANES_TO_GOAL_KEY] = Unbounded(shape=(1,), dtype=torch.float32)  # lane changes still needed
    return spec


class ScenarioWrapper(gym.Wrapper):
    """Structured observation, unified masked action space, events and episode facts of one scenario.

    The facts (see `facts_spec`) travel in `info[FACTS_KEY]` as numpy arrays with their final dtypes.
    """

    def __init__(
        self,
        env: gym.Env,
        scenario: Scenario,
        obs_config: ObservationConfig | None = None,
        demonstrator: Any = None,
        lane_progress: bool = False,
    ) -> None:
        super().__init__(env)
        self.scenario = scenario
        self.lane_progress = bool(lane_progress)  # write the `lanes_to_goal` fact
        self._lanes_to_goal = 0
        self.obs_config = obs_config or ObservationConfig()
        self.builder = ObservationBuilder(self.obs_config)
        self.event = LeadBrakeEvent() if scenario.lead_brake else None
        self.demonstrator = demonstrator
        self.observation_space = observation_space(self.obs_config)
        self.action_space = spaces.Discrete(NUM_ACTIONS)
        self.action_mask = np.ones(NUM_ACTIONS, dtype=bool)
        self.executed_action = Action.IDLE
        self._route_lengths: np.ndarray = np.zeros(1)
        self._route_index = 0
        self._progress = 0.0
        self._reached = False
        self._exit_x = (0.0, 1.0)

    # -------------------------------------------------------------------- gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if self.event is not None and (seed is not None or not hasattr(self, "_event_seeded")):
            self.event.seed(seed)
            self._event_seeded = True
        restore_vehicle_class_defaults(self.env.unwrapped.config)
        _, info = self.env.reset(seed=seed, options=options)
        env = self.env.unwrapped
        obs = self.builder.reset(env)
        if self.event is not None:
            self.event.reset(env)
        self._reset_progress(env)
        if self.demonstrator is not None:
            self.demonstrator.reset()
        return self._finish(env, obs, truncated=False)

    def step(self, action):
        action = int(action)
        if not 0 <= action < NUM_ACTIONS:
            raise ValueError(f"action must be in 0..{NUM_ACTIONS - 1} ({', '.join(ACTION_NAMES)}), got {action}")
        env = self.env.unwrapped
        # A masked action is executed as IDLE, never as a different manoeuvre.
        self.executed_action = action if self.action_mask[action] else Action.IDLE
        if self.event is not None:
            self.event.before_step(env)
        _, reward, terminated, truncated, _ = self.env.step(self.executed_action)
        # Every scenario ends at its duration (merge-v0 and two-way-v0 never truncate by themselves).
        truncated = bool(truncated) or float(env.time) >= float(env.config["duration"])
        obs = self.builder.build(env)
        obs, info = self._finish(env, obs, truncated=bool(truncated))
        return obs, float(reward), bool(terminated), bool(truncated), info

    # -------------------------------------------------------------------- helpers
    def available_actions(self, env: Any) -> np.ndarray:
        mask = np.zeros(NUM_ACTIONS, dtype=bool)
        mask[list(env.action_type.get_available_actions())] = True
        if not self.scenario.lane_changes:
            mask[[Action.LANE_LEFT, Action.LANE_RIGHT]] = False
        mask[Action.IDLE] = True
        return mask

    def _finish(self, env: Any, obs: dict[str, Any], truncated: bool):
        self.action_mask = self.available_actions(env)
        ego = env.vehicle
        arrived = self._arrived(env, truncated)
        facts = {
            "action_mask": self.action_mask.copy(),
            "crashed": np.array([bool(ego.crashed)]),
            "on_road": np.array([bool(ego.on_road)]),
            "arrived": np.array([arrived]),
            "speed": np.array([ego.speed], dtype=np.float32),
            "route_progress": np.array([self._route_progress(env, arrived)], dtype=np.float32),
            "ego_world": obs.pop("ego_world"),
            "agents_world": obs.pop("agents_world"),
            "agent_ids": obs.pop("agent_ids"),
        }
        if self.scenario.goal_kind == "exit":
            command = np.zeros(N_COMMANDS, dtype=np.float32)
            command[self._exit_command(env, arrived)] = 1.0
            obs["nav"]["command"] = command
        if self.demonstrator is not None:
            facts["expert_action"] = np.asarray(int(self.demonstrator.act(env)), dtype=np.int64)
        if self.lane_progress:
            facts[LANES_TO_GOAL_KEY] = np.array([self._update_lanes_to_goal(env, arrived)], dtype=np.float32)
        return obs, {FACTS_KEY: facts}

    def _update_lanes_to_goal(self, env: Any, arrived: bool) -> int:
        """Lane changes the ego still needs toward its goal lane: in exit the lanes between its target
        lane and the exit lane (0 once there: `arrived` is exit's goal test, in_exit_lane), in every
        other scenario 0. After the ego has passed the exit on the highway the count keeps its last
        value: missing the exit is not reaching it."""
        if self.scenario.goal_kind != "exit" or arrived:
            self._lanes_to_goal = 0
        elif env.vehicle.target_lane_index[0] in ("0", "1"):  # before the exit
            self._lanes_to_goal = lanes_to_exit(env)
        return self._lanes_to_goal

    def _reset_progress(self, env: Any) -> None:
        network = env.road.network
        route = self.builder.route
        self._route_lengths = np.array([network.get_lane(i).length for i in route], dtype=np.float64)
        self._route_lengths[-1] = min(self._route_lengths[-1], ARRIVAL_DISTANCE) if len(route) > 1 else self._route_lengths[-1]
        self._route_index = 0
        self._progress = 0.0
        self._reached = False
        self._lanes_to_goal = 0  # (re)computed by _finish from this episode's start
        self._route_start = 0.0
        if self.scenario.goal_kind == "arrival":
            # measure from where the ego starts, so that every episode starts at progress 0
            self._route_start = float(np.clip(env.vehicle.lane.local_coordinates(env.vehicle.position)[0], 0.0, self._route_lengths[0]))
        if self.scenario.goal_kind == "exit":
            start = float(env.vehicle.position[0])
            try:
                end = float(network.get_lane(("2", "exit", 0)).position(0.0, 0.0)[0])
            except (KeyError, IndexError):
                end = start + 1.0
            self._exit_x = (start, max(end, start + 1.0))
        if self.scenario.goal_kind == "pass":
            start = float(env.vehicle.position[0])
            self._exit_x = (start, max(float(self.scenario.extra["goal_x"]), start + 1.0))

    def _exit_command(self, env: Any, arrived: bool) -> int:
        """exit: "turn right" while the exit is near ahead and the ego is not in the exit lane yet."""
        ego = env.vehicle
        ahead = self._exit_x[1] - float(ego.position[0])  # [m] to the end of the exit lane
        if not arrived and not in_exit_lane(env) and 0.0 < ahead <= EXIT_COMMAND_DISTANCE:
            return COMMAND_RIGHT
        return COMMAND_FOLLOW

    def _arrived(self, env: Any, truncated: bool) -> bool:
        """Goal reached: sticky within an episode once the destination / exit has been reached."""
        if self._reached:
            return True
        hit = self._goal_test(env, truncated)
        self._reached = hit and self.scenario.goal_kind != "duration"
        return hit

    def _goal_test(self, env: Any, truncated: bool) -> bool:
        ego = env.vehicle
        kind = self.scenario.goal_kind
        if kind == "duration":
            # goal = survive the whole episode
            return bool(truncated and not ego.crashed and env.time >= env.config["duration"])
        if kind == "pass":
            return bool(not ego.crashed and float(ego.position[0]) > float(self.scenario.extra["goal_x"]))
        if kind == "exit":
            return in_exit_lane(env)
        if hasattr(env, "has_arrived"):  # intersection-v0
            return bool(env.has_arrived(ego))
        route = self.builder.route
        if len(route) < 2:
            return False
        if ego.lane_index[0] == route[-1][1]:  # already on a road leaving the destination node
            return True
        if tuple(ego.lane_index[:2]) != tuple(route[-1][:2]):
            return False
        s = ego.lane.local_coordinates(ego.position)[0]
        return bool(s >= min(ARRIVAL_DISTANCE, ego.lane.length - 1e-3))

    def _route_progress(self, env: Any, arrived: bool) -> float:
        kind = self.scenario.goal_kind
        if arrived and kind != "duration":
            self._progress = 1.0
        elif kind == "duration":
            self._progress = min(1.0, float(env.time) / float(env.config["duration"]))
        elif kind in ("exit", "pass"):
            # along x from the start to the exit ramp / the goal point; below 1 until the goal is reached
            # (passing the exit on the highway is not taking it)
            start, end = self._exit_x
            frac = float(np.clip((env.vehicle.position[0] - start) / (end - start), 0.0, PROGRESS_BEFORE_GOAL))
            self._progress = max(self._progress, frac)
        else:
            route = self.builder.route
            ego = env.vehicle
            key = tuple(ego.lane_index[:2])
            for i in range(self._route_index, len(route)):
                if tuple(route[i][:2]) == key:
                    self._route_index = i
                    break
            else:
                return self._progress  # off the planned route: keep the progress made so far
            s = float(np.clip(ego.lane.local_coordinates(ego.position)[0], 0.0, self._route_lengths[self._route_index]))
            done = float(self._route_lengths[: self._route_index].sum()) + s - self._route_start
            total = float(self._route_lengths.sum()) - self._route_start
            self._progress = max(self._progress, min(1.0, done / max(total, 1e-6)))
        return self._progress
