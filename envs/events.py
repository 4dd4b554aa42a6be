"""Scripted traffic events layered on top of highway-env scenarios.

`LeadBrakeEvent` (the emergency-brake scenario): at a random moment of the episode, drawn from a generator
seeded by the env seed, the vehicle directly ahead of the ego in the ego's lane brakes hard to a standstill
and stays stopped. If no vehicle is ahead at that moment the event stays armed and fires on the first later
policy step that has one.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

BRAKE_DECELERATION = 8.0  # [m/s²], roughly a full emergency stop on dry asphalt
_BRAKING_CLASSES: dict[type, type] = {}


def _braking_class(cls: type) -> type:
    """A subclass of the vehicle's own class whose `act` keeps its steering but brakes at full strength."""
    if cls not in _BRAKING_CLASSES:

        def act(self: Any, action: Any = None) -> None:
            cls.act(self, action)
            # stop exactly at 0 m/s instead of reversing: never ask for more than the speed left this sim step
            max_decel = self.speed / self._brake_dt if self._brake_dt > 0 else BRAKE_DECELERATION
            self.action["acceleration"] = -min(self._brake_deceleration, max(max_decel, 0.0))

        _BRAKING_CLASSES[cls] = type(f"Braking{cls.__name__}", (cls,), {"act": act, "braking": True})
    return _BRAKING_CLASSES[cls]


def make_vehicle_brake(vehicle: Any, deceleration: float, dt: float) -> None:
    """Turn `vehicle` into one that brakes at `deceleration` m/s² to 0 m/s (dt: simulation step, s)."""
    vehicle._brake_deceleration = float(deceleration)
    vehicle._brake_dt = float(dt)
    if hasattr(vehicle, "target_speed"):
        vehicle.target_speed = 0.0
    if hasattr(vehicle, "enable_lane_change"):
        vehicle.enable_lane_change = False
    vehicle.__class__ = _braking_class(type(vehicle))


class LeadBrakeEvent:
    """Makes the ego's lead vehicle brake hard once per episode, at a seeded random time.

    earliest/latest: the window of the trigger time, as fractions of the episode duration.
    """

    def __init__(self, deceleration: float = BRAKE_DECELERATION, earliest: float = 0.1, latest: float = 0.6) -> None:
        if not 0.0 <= earliest <= latest <= 1.0:
            raise ValueError(f"need 0 <= earliest <= latest <= 1, got earliest={earliest}, latest={latest}")
        self.deceleration = deceleration
        self.earliest, self.latest = earliest, latest
        self.rng = np.random.default_rng()
        self.trigger_time = math.inf  # [s]
        self.fired = False
        self.braking_vehicle: Any = None

    def seed(self, seed: int | None) -> None:
        # a stream of its own so that the event does not shift highway-env's np_random draws
        self.rng = np.random.default_rng(None if seed is None else [int(seed) & 0xFFFFFFFF, 0xB4A4E])

    def reset(self, env: Any) -> None:
        duration = float(env.config["duration"])  # [s]
        self.trigger_time = float(self.rng.uniform(self.earliest * duration, self.latest * duration))
        self.fired = False
        self.braking_vehicle = None

    def before_step(self, env: Any) -> None:
        """Fire the brake once the episode clock has reached the trigger time (call before env.step)."""
        if self.fired or env.time < self.trigger_time:
            return
        ego = env.vehicle
        lead, _ = env.road.neighbour_vehicles(ego, ego.lane_index)
        if lead is None:
            return
        make_vehicle_brake(lead, self.deceleration, 1.0 / float(env.config["simulation_frequency"]))
        self.fired = True
        self.braking_vehicle = lead
