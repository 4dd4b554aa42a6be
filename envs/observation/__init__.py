"""The structured observation (docs/CONTRACTS.md, "Observation"), built from highway-env's road state.

Everything is expressed in the *current ego frame*: origin at the ego's centre, x forward, y to the
driver's left, metres. highway-env's world frame draws y downwards (lane 0 is the leftmost lane and
has the smallest y), so the driver's left is the world's clockwise side; the ego frame here is the
mirror image that makes "y left" true on screen. Relative headings follow the same convention:
positive = pointing to the ego's left.

Modules, by what they build:

- `config`: sizes, feature counts, value ranges (the observation spec bounds) and `ObservationConfig`;
- `geometry`: `EgoFrame` (world -> ego frame) and angle helpers;
- `lanes`: lane centre-lines sampled once per road into a tiled `LaneCache`; `lane_pool`: the per-process
  pool that shares one cache between roads of the same geometry (highway-env rebuilds the road every reset);
- `world`: `WorldRecorder`, the world state of one policy step as a `WorldFrame` (vehicle ids, footprints);
  `intent`: the other vehicles' turn intent (only with `ObservationConfig.agent_intent`);
- `bev`: `BevRasterizer`, the `bev` field; `navigation`: `Navigator`, the route, `nav.command` and
  `nav.ref_points`;
- `builder`: `ObservationBuilder`, which keeps the last T frames and builds `ego`, `agents` and `map`.

Cost: lane centre-lines are static within an episode, so they are sampled once per reset (world frame,
every `lane_sample_spacing` m) and bucketed into square tiles; each step only gathers the block of tiles
around the ego's tile (cached per tile) and transforms/rasterises with numpy. `ObservationBuilder.build` is
the only per-step entry point. Per step the cost is mostly numpy's per-call overhead (a few hundred points
at most besides the BEV's), so the code favours few numpy calls over fewer element operations: python
floats for the few-value parts (ego rows, reference points, agent distances), stacked coordinates, in-place
operations, `take` / `compress` rather than fancy / boolean indexing. Every change to these computations
must keep the outputs bit-identical (the same floating-point operations in the same order per value).

Fields (float32, shapes with the default `ObservationConfig`):

- `bev` [T=4, C=4, H=32, W=32]: rows = ego x from -16 m (row 0, rear) to +48 m in 2 m cells, cols = ego y
  from +16 m (col 0, left) to -16 m in 1 m cells. Channels: 0 occupancy {0, 1} of other vehicles' and
  obstacles' footprints; 1 relative longitudinal velocity (v_other - v_ego, ego x axis) / 20 m/s clipped
  to [-1, 1] on occupied cells; 2 the same for the lateral (ego y) component; 3 drivable area {0, 1}
  (within half a lane width of a lane centre-line). Every frame t-3..t is drawn in the current ego frame.
- `agents` [K=8, T=4, F=7]: the K nearest other vehicles at t (sorted by distance), over frames t-3..t:
  [present {0, 1}, x m, y m, vx m/s, vy m/s, cos h, sin h] in the current ego frame (v is the agent's own
  velocity expressed in ego axes, not relative). x, y clipped to [-100, 100] m, v to [-50, 50] m/s.
  Absent rows (no vehicle, or the vehicle was not there in that frame) are all zero. With
  `ObservationConfig(agent_intent=True)` F=10: features 7..9 are the vehicle's turn intent at that frame,
  one-hot [left, straight, right] (`intent`: what a turn indicator shows, from its planned route).
- `map` [M=6, P=12, F=5]: the M lanes nearest the ego (within `map_radius` m); per lane P centre-line
  points every 5 m from -10 m to +45 m along the lane, measured from the ego's projection onto it:
  [valid {0, 1}, x m, y m, cos h, sin h]; x, y clipped to [-100, 100] m. Points beyond a lane's ends and
  missing lanes are all zero.
- `ego` [T=4, F=6]: [speed m/s in [-40, 40], cos h, sin h (heading relative to the current heading),
  yaw rate rad/s in [-pi, pi] (per policy step), acceleration m/s² in [-20, 20] (speed change per policy
  step), lateral offset from the lane centre m in [-10, 10] (positive = left of centre)].
- `nav`: `command` [4] one-hot (0 follow lane, 1 turn left, 2 turn right, 3 go straight — decided by the
  heading change between the ego's lane and the end of its planned route; routes only exist in the
  intersection and roundabout; in the exit scenario envs.make's wrapper sets it per step: 2 "turn right"
  while the exit is near ahead and the ego is not in the exit lane yet); `ref_points` [R=5, 3]: [valid {0, 1}, x m, y m] on the route ahead at
  10, 20, ..., 50 m (following the ego's target lane, then its planned route), clipped to [-100, 100] m.

Besides the observation, `build` returns world-frame facts the episode bookkeeping needs:
`ego_world` [3] (x m, y m, heading rad), `agents_world` [K, 3] (x, y, heading of the agents in `agents`
slot order, zeros where absent) and `agent_ids` [K] int64 (stable per-vehicle id within an episode, -1
where absent).
"""

from envs.observation.builder import ObservationBuilder
from envs.observation.config import (
    ACCEL_CLIP,
    AGENT_FEATURES,
    BEV_CHANNELS,
    COMMAND_FOLLOW,
    COMMAND_LEFT,
    COMMAND_RIGHT,
    COMMAND_STRAIGHT,
    EGO_FEATURES,
    LATERAL_OFFSET_CLIP,
    MAP_FEATURES,
    N_COMMANDS,
    POSITION_CLIP,
    REF_FEATURES,
    SPEED_CLIP,
    STAMPS_ACROSS,
    VELOCITY_CLIP,
    YAW_RATE_CLIP,
    ObservationConfig,
)
from envs.observation.geometry import EgoFrame, wrap_to_pi
from envs.observation.lane_pool import SHARED_LANE_CACHES_MAX, lane_cache_for
from envs.observation.lanes import LaneCache

__all__ = [
    "ObservationBuilder",
    "ObservationConfig",
    "EgoFrame",
    "LaneCache",
    "lane_cache_for",
    "SHARED_LANE_CACHES_MAX",
    "wrap_to_pi",
    "ACCEL_CLIP",
    "AGENT_FEATURES",
    "BEV_CHANNELS",
    "COMMAND_FOLLOW",
    "COMMAND_LEFT",
    "COMMAND_RIGHT",
    "COMMAND_STRAIGHT",
    "EGO_FEATURES",
    "LATERAL_OFFSET_CLIP",
    "MAP_FEATURES",
    "N_COMMANDS",
    "POSITION_CLIP",
    "REF_FEATURES",
    "SPEED_CLIP",
    "STAMPS_ACROSS",
    "VELOCITY_CLIP",
    "YAW_RATE_CLIP",
]
