"""An accelerated highway-env traffic step with the same results as the stock one (`make_env(fast_sim=True)`).

`accelerate(env)` makes one highway-env env (a gymnasium env or wrapper around it) run its traffic on
the rewritten hot paths: as soon as a reset has built its road, the road and its network switch to the
subclasses of `envs.fast_sim.road` (a per-frame snapshot with a per-lane ordered index for the neighbour
search, cached lane projections, a broad phase for collisions, batched vehicle kinematics and closest-lane
search, cached trajectory predictions for intersection rules) and exact-`IDMVehicle` traffic decides
through `envs.fast_sim.idm` (plain-float IDM / MOBIL / steering). Other envs in the same process stay
stock highway-env. `upstream.check()` first refuses a highway-env (or numpy) whose sources differ from
the release reproduced. docs/simulator.md says what is replaced and why the results are identical.
"""

from __future__ import annotations

from typing import Any

from envs.fast_sim import road as _road
from envs.fast_sim.upstream import UnsupportedHighwayEnv, check

__all__ = ["accelerate", "is_accelerated", "UnsupportedHighwayEnv", "check"]

# highway-env's envs build their road in `_make_road` or `_create_road` (then place and, for
# intersection-v0, pre-run their traffic), both called from `_reset`: the road is switched as soon as it
# exists, so that the warm-up at reset is accelerated too; `_reset` covers an env with neither.
_ROAD_BUILDERS = ("_reset", "_make_road", "_create_road")


class _InstallAfter:
    """Instance attribute standing for `env.<name>`: the class's method, then `road.install(env)`.

    A plain object (not a closure or bound method), so that copy.deepcopy and pickle carry it along with
    the env it belongs to.
    """

    def __init__(self, env: Any, name: str) -> None:
        self.env, self.name = env, name

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        out = getattr(type(self.env), self.name)(self.env, *args, **kwargs)
        _road.install(self.env)
        return out


def accelerate(env: Any) -> Any:
    """Accelerate `env` (its unwrapped highway-env env) in place and return it; UnsupportedHighwayEnv if the
    installed highway-env is not one the fast step reproduces."""
    check()
    uw = env.unwrapped
    if not is_accelerated(env):
        for name in _ROAD_BUILDERS:  # instance attributes: only this env changes
            if hasattr(type(uw), name):
                setattr(uw, name, _InstallAfter(uw, name))
        _road.install(uw)
    return env


def is_accelerated(env: Any) -> bool:
    return isinstance(env.unwrapped.__dict__.get("_reset"), _InstallAfter)
