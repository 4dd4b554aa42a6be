"""Direct access to the highway-env simulator behind a `make_env` env.

What the closed-loop evaluation needs that the TorchRL interface does not give: a scenario's
effective highway-env config (to check override values), the highway-env env inside the wrappers,
headless RGB rendering, the gap to the vehicle ahead (for time to collision), ego-frame points in
world coordinates and world points in the viewer's pixels. Everything here reads (or, for
rendering, configures) highway-env internals, so it lives in `envs` next to `make_env`, not in the
evaluation code that calls it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
from highway_env import utils as highway_utils
from highway_env.envs.common.graphics import EnvViewer  # importing highway_env registers its env ids
from highway_env.vehicle.behavior import IDMVehicle

from envs.scenarios import Scenario

__all__ = [
    "in_exit_lane",
    "lanes_to_exit",
    "restore_vehicle_class_defaults",
    "scenario_defaults",
    "unwrapped_env",
    "enable_headless_rendering",
    "lead_gap",
    "ego_frame_to_world",
    "route_pixels",
]


# highway-env's intersection-v0 tunes its traffic by assigning IDM parameters to the vehicle *class*
# (IntersectionEnv._make_vehicles: DISTANCE_WANTED = 7, COMFORT_ACC_MAX = 6, COMFORT_ACC_MIN = -3), so
# every later episode in the same process, of any scenario, would drive with them. Each class's own
# values as imported, restored before every reset (intersection sets its values again in its reset).
_CLASS_TUNED_PARAMS = ("DISTANCE_WANTED", "COMFORT_ACC_MAX", "COMFORT_ACC_MIN")
_MISSING = object()


def _behaviour_classes(root: type) -> list[type]:
    out, todo = [], [root]
    while todo:
        cls = todo.pop()
        out.append(cls)
        todo.extend(cls.__subclasses__())
    return out


_IMPORTED_PARAMS = {cls: {name: cls.__dict__.get(name, _MISSING) for name in _CLASS_TUNED_PARAMS}
                    for cls in _behaviour_classes(IDMVehicle)}


def restore_vehicle_class_defaults(config: dict[str, Any]) -> None:
    """Undo class-wide IDM tuning left by an earlier env in this process, for the traffic class of `config`."""
    cls = highway_utils.class_from_path(config["other_vehicles_type"])
    imported = _IMPORTED_PARAMS.get(cls)
    if imported is None:  # a class defined after import: its own values are its defaults
        return
    for name, value in imported.items():
        if value is _MISSING:
            if name in cls.__dict__:
                delattr(cls, name)  # inherit again, as at import
        elif cls.__dict__.get(name, _MISSING) != value:
            setattr(cls, name, value)


def in_exit_lane(env: Any) -> bool:
    """exit-v0: the ego is in the exit lane (the extra lane of the exit segment "1" -> "2") or on the ramp."""
    index = tuple(env.vehicle.lane_index)
    return index[:2] == ("2", "exit") or index == ("1", "2", env.config["lanes_count"])


def lanes_to_exit(env: Any) -> int:
    """exit-v0: lane changes the ego still needs to reach the exit lane (0 once on it or past it)."""
    _from, _to, _id = env.vehicle.target_lane_index
    if _from in ("0", "1"):
        return len(env.road.network.graph["1"]["2"]) - 1 - _id
    return 0


def scenario_defaults(scenario: Scenario) -> dict[str, Any]:
    """The highway-env config a scenario runs with before overrides: its env class's
    `default_config()` updated with the registry's config (top-level keys)."""
    creator = gym.envs.registration.load_env_creator(gym.spec(scenario.env_id).entry_point)
    return {**creator.default_config(), **scenario.full_config()}


def unwrapped_env(env) -> Any:
    """The highway-env env inside a TorchRL env (TransformedEnv -> GymEnv -> gymnasium wrappers)."""
    base = env
    while hasattr(base, "base_env"):
        base = base.base_env
    gym_env = getattr(base, "_env", base)
    return gym_env.unwrapped


def enable_headless_rendering(uw) -> None:
    """Make `uw.render()` return RGB frames without a display.

    highway-env picks offscreen rendering at construction (render_mode None -> offscreen) and
    render() only reads render_mode, so switching it afterwards is enough; but its viewer turns
    drawing off altogether under SDL_VIDEODRIVER=dummy (black frames), so the viewer is built here
    and drawing switched back on: it draws into an off-screen pygame Surface, no display needed.
    """
    uw.render_mode = "rgb_array"
    if uw.viewer is None:
        uw.viewer = EnvViewer(uw)
    uw.viewer.enabled = True


def lead_gap(uw) -> tuple[float, float, float] | None:
    """(gap [m] bumper to bumper, ego speed, lead speed [m/s]) to the vehicle ahead in the ego's lane.

    Speeds are along the ego's lane (oncoming traffic counts negative); None when the ego has no
    lane or nothing is ahead of it.
    """
    ego = uw.vehicle
    if ego is None or not ego.lane_index:
        return None
    front, _ = uw.road.neighbour_vehicles(ego, ego.lane_index)
    if front is None:
        return None
    gap = ego.lane_distance_to(front) - (ego.LENGTH + front.LENGTH) / 2.0
    lane = uw.road.network.get_lane(ego.lane_index)
    heading = lane.heading_at(lane.local_coordinates(ego.position)[0])
    direction = (math.cos(heading), math.sin(heading))

    def along(v) -> float:
        return float(v.velocity[0] * direction[0] + v.velocity[1] * direction[1])

    return float(gap), along(ego), along(front)


def ego_frame_to_world(points, ego_world) -> list[tuple[float, float]]:
    """Ego-frame points (x forward, y left) [m] -> highway-env world (x, y) [m].

    highway-env's world y grows to the right of a vehicle heading along +x (down on screen),
    so the ego's left is (sin h, -cos h).
    """
    x0, y0, h = (float(v) for v in ego_world)
    c, s = math.cos(h), math.sin(h)
    return [(x0 + c * px + s * py, y0 + s * px - c * py) for px, py in points]


def route_pixels(uw, points_world: Sequence[tuple[float, float]]) -> list[tuple[int, int]]:
    """Pixels, in the last rendered frame, of the ego's position followed by `points_world` ([] when
    there is nothing to draw: no points, no ego, or no viewer)."""
    surface = uw.viewer.sim_surface if getattr(uw, "viewer", None) is not None else None
    if surface is None or not points_world or uw.vehicle is None:
        return []
    ego = uw.vehicle
    pixels = [surface.pos2pix(float(ego.position[0]), float(ego.position[1]))]
    return pixels + [surface.pos2pix(x, y) for x, y in points_world]
