"""`RuleDemonstrator`: the IDM/MOBIL rule driver with a predictive time-to-collision check (see envs.demonstrator)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from envs.demonstrator.params import SCENARIO_PARAMS, DriverParams
from envs.demonstrator.prediction import VEHICLE_LENGTH, VEHICLE_WIDTH, EgoModel, extrapolate, other_routes
from envs.observation.geometry import wrap_to_pi
from envs.scenarios import get_scenario
from envs.simulator import lanes_to_exit
from expertad.contract import Action


def nothing_to_decide(env: Any) -> int | None:
    """The action for a state with no decision to make (no ego, or it has crashed): IDLE where available;
    None when there is a decision to make."""
    if env.vehicle is None or env.vehicle.crashed:
        avail = list(env.action_type.get_available_actions())
        return Action.IDLE if Action.IDLE in avail else avail[0]
    return None


class RuleDemonstrator:
    """IDM/MOBIL rule driver with a predictive TTC safety check (see the envs.demonstrator docstring)."""

    kind = "rule"

    def __init__(self, scenario_name: str, seed: int | None = None, params: DriverParams | None = None):
        self.scenario = get_scenario(scenario_name)
        self.params = params or SCENARIO_PARAMS.get(scenario_name, DriverParams())
        self.seed = seed
        # The road's generator is swapped for this one while the ego model is rolled out, so that
        # predictions never consume the simulator's random numbers.
        self._rng = np.random.RandomState(0 if seed is None else seed)

    def reset(self) -> None:
        self._rng = np.random.RandomState(0 if self.seed is None else self.seed)

    # ------------------------------------------------------------------ IDM / MOBIL
    def _idm(self, speed: float, target: float, lead: Any | None, gap: float | None) -> float:
        """IDM acceleration [m/s2]: a(1 - (v/v0)^4 - (s*/s)^2), s* = s0 + vT + v dv / 2 sqrt(ab)."""
        p = self.params
        acc = p.idm_acc * (1 - (max(speed, 0.0) / max(target, 1e-3)) ** 4)
        if lead is not None and gap is not None:
            dv = speed - lead.speed
            s_star = p.idm_min_gap + speed * p.idm_time_gap + speed * dv / (2 * math.sqrt(p.idm_acc * p.idm_dec))
            acc -= p.idm_acc * (max(s_star, 0.0) / max(gap, 1e-3)) ** 2
        return acc

    @staticmethod
    def _gap(road: Any, behind: Any, front: Any, lane_index: Any) -> float:
        lane = road.network.get_lane(lane_index)
        return lane.local_coordinates(front.position)[0] - lane.local_coordinates(behind.position)[0]

    def _lane_acc(self, env: Any, ego: Any, lane_index: Any, speed_target: float) -> tuple[float, Any, Any]:
        road = env.road
        front, rear = road.neighbour_vehicles(ego, lane_index)
        gap = self._gap(road, ego, front, lane_index) if front is not None else None
        return self._idm(ego.speed, speed_target, front, gap), front, rear

    def _follower_acc(self, env: Any, follower: Any, front: Any, lane_index: Any) -> float:
        if follower is None:
            return 0.0
        target = getattr(follower, "target_speed", follower.speed)
        gap = self._gap(env.road, follower, front, lane_index) if front is not None else None
        return self._idm(follower.speed, target, front, gap)

    def _proposals(self, env: Any, avail: list[int]) -> list[int]:
        """Candidate actions, most wanted first (IDM longitudinal + MOBIL lateral)."""
        p = self.params
        ego = env.vehicle
        speeds = ego.target_speeds
        v_max = float(speeds[-1])
        if p.idle_above_top_speed:  # IDM's free-road term is then 0 (DriverParams.idle_above_top_speed)
            v_max = max(v_max, float(ego.speed))
        lane_idx = ego.target_lane_index
        acc_here, front_here, rear_here = self._lane_acc(env, ego, lane_idx, v_max)

        lateral: list[tuple[float, int]] = []
        if self.scenario.lane_changes and p.lateral:
            to_exit = bool(p.exit_lane_bias) and lanes_to_exit(env) > 0
            for action, delta in ((Action.LANE_LEFT, -1), (Action.LANE_RIGHT, +1)):
                if action not in avail or ego.lane_index != ego.target_lane_index:
                    continue
                if to_exit and delta < 0:
                    continue  # heading for the exit: never move away from it (only as a last resort, below)
                side = (lane_idx[0], lane_idx[1], lane_idx[2] + delta)
                try:
                    env.road.network.get_lane(side)
                except (KeyError, IndexError):
                    continue
                acc_side, front_side, rear_side = self._lane_acc(env, ego, side, v_max)
                # MOBIL safety criterion: the new follower must not brake harder than allowed.
                new_rear_after = self._follower_acc(env, rear_side, ego, side)
                if rear_side is not None and new_rear_after < -p.max_braking_imposed:
                    continue
                new_rear_before = self._follower_acc(env, rear_side, front_side, side)
                old_rear_before = self._follower_acc(env, rear_here, ego, lane_idx)
                old_rear_after = self._follower_acc(env, rear_here, front_here, lane_idx)
                gain = acc_side - acc_here + p.mobil_politeness * (
                    new_rear_after - new_rear_before + old_rear_after - old_rear_before
                )
                gain += self._lane_bias(env, ego, side, delta)
                if p.exit_lane_bias and delta > 0 and lanes_to_exit(env) > 0:
                    # Route-driven MOBIL (as highway-env's IDM with a route): toward the exit the
                    # acceleration advantage does not matter; the new follower's braking (above)
                    # and the TTC check (in act) decide.
                    lateral.append((math.inf, action))
                elif gain > p.mobil_gain:
                    lateral.append((gain, action))
        lateral.sort(reverse=True)

        if p.exit_lane_bias and lanes_to_exit(env) > 0:
            # Heading for the exit through slower right lanes: cruise at the second-highest set speed
            # (fast enough to reach the exit in time, slow enough to find gaps on the right), below
            # it where IDM has to follow a slower leader.
            cruise = len(ego.target_speeds) - 2
            if ego.speed_index > cruise or acc_here < p.slower_threshold:
                longitudinal = [Action.SLOWER, Action.IDLE, Action.FASTER]
            elif ego.speed_index < cruise and acc_here > p.faster_threshold:
                longitudinal = [Action.FASTER, Action.IDLE, Action.SLOWER]
            else:
                longitudinal = [Action.IDLE, Action.SLOWER, Action.FASTER]
        elif acc_here > p.faster_threshold and self._faster_sustainable(env, ego, lane_idx, front_here):
            longitudinal = [Action.FASTER, Action.IDLE, Action.SLOWER]
        elif acc_here < p.slower_threshold and self._slowing_needed(env, ego, lane_idx, front_here):
            longitudinal = [Action.SLOWER, Action.IDLE, Action.FASTER]
        else:
            longitudinal = [Action.IDLE, Action.SLOWER, Action.FASTER]
        order = [a for _, a in lateral] + longitudinal + ([Action.LANE_RIGHT, Action.LANE_LEFT] if p.lateral else [])
        self._committed = False
        if self.scenario.name == "two-way":
            if lane_idx[2] == 0 or ego.lane_index[2] == 0:
                # In the oncoming lane: return to our lane as soon as the safety check allows; while
                # the pass can still be completed, commit to it (only imminent oncoming conflicts count).
                self._committed = self._overtake_feasible(env, forced=True)
                order = [Action.LANE_RIGHT, Action.FASTER, Action.IDLE] + order
            elif not self._overtake_feasible(env, forced=ego.speed_index == 0 and acc_here < p.slower_threshold):
                order = [a for a in order if a != Action.LANE_LEFT]
            elif acc_here < p.faster_threshold:
                order = [Action.LANE_LEFT] + order
        seen: list[int] = []
        for a in order:
            if a in avail and a not in seen:
                seen.append(a)
        return seen

    def _slowing_needed(self, env: Any, ego: Any, lane_index: Any, front: Any | None) -> bool:
        """Where IDM brakes below slower_threshold: does the set speed have to drop? Always, unless
        `slower_closing_time` > 0: then only where the leader, at the current set speed, would be within
        idm_min_gap (centre to centre) in under that time."""
        p = self.params
        if p.slower_closing_time <= 0 or front is None:
            return True
        closing = float(ego.target_speed) - float(front.speed)  # [m/s] holding the current set speed
        if closing <= 0.0:
            return False
        return (self._gap(env.road, ego, front, lane_index) - p.idm_min_gap) / closing < p.slower_closing_time

    def _faster_sustainable(self, env: Any, ego: Any, lane_index: Any, front: Any | None) -> bool:
        """speed_choice "sustainable": would IDM still accelerate (>= 0) at the next set speed, with the
        leader's gap and speed as they are now? With "threshold" (always True) the driver cycles
        FASTER, SLOWER, FASTER behind a leader between two set speeds: 20-27 % of consecutive
        decisions of the teacher data in highway, highway-dense, merge and intersection were such
        reversals, which a student observing one frame a second cannot time."""
        if self.params.speed_choice == "threshold" or front is None:
            return True
        speeds = ego.target_speeds
        higher = float(speeds[min(int(ego.speed_index) + 1, len(speeds) - 1)])
        gap = self._gap(env.road, ego, front, lane_index)
        return self._idm(higher, float(speeds[-1]), front, gap) >= 0.0

    def _overtake_feasible(self, env: Any, forced: bool = False) -> bool:
        """Two-way: can we pass the vehicles ahead and be back in our lane before oncoming traffic arrives?

        The ego passes at its top target speed and pulls back in `return_gap` metres ahead of the
        last vehicle it passes, into a gap where it can wait `harbour_wait` seconds (or past the last vehicle);
        the meeting time with every oncoming vehicle must exceed the pass time plus
        `oncoming_margin` (`forced_margin` when the ego is already at its lowest target speed and
        closing in, or already out in the oncoming lane: then pulling out/going on is the lesser risk).
        """
        p = self.params
        ego = env.vehicle
        road = env.road
        _from, _to, _ = ego.lane_index
        own = road.network.get_lane((_from, _to, len(road.network.graph[_from][_to]) - 1))  # our (right) lane
        s_ego = own.local_coordinates(ego.position)[0]
        v_pass = max(float(ego.target_speeds[-1]), ego.speed)
        v_min = float(ego.target_speeds[0])
        ahead, oncoming = [], []
        for v in road.vehicles:
            if v is ego:
                continue
            s_v, lat_v = own.local_coordinates(v.position)
            if abs(wrap_to_pi(v.heading - ego.heading)) > np.pi / 2:
                if s_v > s_ego - VEHICLE_LENGTH:
                    oncoming.append((s_v, v.speed))
            elif abs(lat_v) < 2.0 and s_v > s_ego - VEHICLE_LENGTH:
                ahead.append((s_v, v.speed))
        if not ahead:
            return ego.lane_index[2] == 0  # nothing to overtake from our lane; out there: go back
        ahead.sort()
        t_pass = None
        for i, (s_i, v_i) in enumerate(ahead):
            if s_i - s_ego > p.look_range:
                break
            closing = v_pass - v_i
            if closing < 2.0:
                return False  # cannot out-pace it
            t_i = max(s_i - s_ego + VEHICLE_LENGTH + p.return_gap, 0.0) / closing
            if i + 1 == len(ahead):
                t_pass = t_i + p.lane_change_time
                break
            next_s, next_v = ahead[i + 1]
            # A gap is a harbour if the ego fits in and, following at its lowest target speed, can
            # wait there `harbour_wait` seconds before closing in on the next vehicle.
            need = 2 * VEHICLE_LENGTH + 2 * p.return_gap + max(v_min - next_v, 0.0) * p.harbour_wait
            if (next_s + next_v * t_i) - (s_i + v_i * t_i) > need:
                t_pass = t_i + p.lane_change_time
                break
        if t_pass is None:
            return False
        margin = p.forced_margin if forced else p.oncoming_margin
        for s_o, v_o in oncoming:
            t_meet = (s_o - s_ego) / max(v_pass + v_o, 1.0)
            if t_meet < t_pass + margin:
                return False
        return True

    def _lane_bias(self, env: Any, ego: Any, side: Any, delta: int) -> float:
        p = self.params
        bias = p.keep_right_bias * delta
        if p.exit_lane_bias and self.scenario.goal_kind == "exit":
            bias += p.exit_lane_bias * delta
        return bias

    # ------------------------------------------------------------------ prediction
    def _others(self, env: Any, times: np.ndarray) -> list[tuple[Any, np.ndarray]]:
        """Extrapolated (x, y, heading) [S, 3] of every relevant vehicle, along its lane/route."""
        ego = env.vehicle
        road = env.road
        out = []
        for v in road.vehicles:
            if v is ego:
                continue
            if np.linalg.norm(v.position - ego.position) > self.params.look_range:
                continue
            out.append((v, extrapolate(road, v, times)))
            if self.params.route_blind:  # every turn it may take, not only the planned one the student cannot see
                out.extend((v, extrapolate(road, v, times, route=r)) for r in other_routes(road, v))
            if self.params.sibling_lanes and getattr(v, "lane_index", None) is not None:
                # Roundabout: a vehicle entering or driving on the ring may take either ring lane
                # on the segments ahead (it swaps lanes to reach its exit): predict each choice.
                n_max = max(len(lanes) for to in road.network.graph.values() for lanes in to.values())
                for pref in range(n_max):
                    if pref != v.lane_index[2]:
                        out.append((v, extrapolate(road, v, times, pref_id=pref)))
        for obj in getattr(road, "objects", []):
            if np.linalg.norm(obj.position - ego.position) > self.params.look_range:
                continue
            still = np.tile([obj.position[0], obj.position[1], obj.heading], (len(times), 1))
            out.append((obj, still))
        return out

    def _rollout_ego(self, env: Any, plan: list[int], dt: float, frames_per_action: int) -> np.ndarray:
        """The ego's own dynamics for a sequence of meta-actions: [S, 4] (x, y, heading, speed)."""
        model = EgoModel(env.vehicle).v
        names = env.action_type.actions
        road = env.road
        saved_rng = road.np_random
        road.np_random = self._rng
        try:
            states = []
            for a in plan:
                model.act(names[int(a)])
                for _ in range(frames_per_action):
                    model.act()
                    model.step(dt)
                    states.append((model.position[0], model.position[1], model.heading, model.speed))
        finally:
            road.np_random = saved_rng
        return np.asarray(states)

    def _clearance(self, env: Any, ego_traj: np.ndarray, others: list, times: np.ndarray, plan: list[int]) -> tuple[float, float]:
        """(time of first predicted conflict or inf, minimal clearance [m]) of one ego rollout."""
        p = self.params
        ego = env.vehicle
        changes_lane = plan[0] in (Action.LANE_LEFT, Action.LANE_RIGHT) or ego.lane_index != ego.target_lane_index
        first_conflict = math.inf
        min_clear = math.inf
        eh0 = ego.heading
        half_l, half_w = VEHICLE_LENGTH / 2, VEHICLE_WIDTH / 2
        for v, traj in others:
            dx0 = (v.position - ego.position) @ np.array([math.cos(eh0), math.sin(eh0)])
            same_dir = abs(wrap_to_pi(v.heading - eh0)) < np.pi / 4
            if dx0 < 0 and same_dir and not changes_lane and getattr(v, "lane_index", None) == ego.lane_index:
                continue  # the follower in our lane is responsible for its own gap (it runs IDM)
            oncoming = abs(wrap_to_pi(v.heading - eh0)) > 3 * np.pi / 4
            rel = traj[:, :2] - ego_traj[:, :2]
            eh = ego_traj[:, 2]
            c, s = np.cos(eh), np.sin(eh)
            dx = rel[:, 0] * c + rel[:, 1] * s
            dy = -rel[:, 0] * s + rel[:, 1] * c
            dh = traj[:, 2] - eh
            ext_x = np.abs(np.cos(dh)) * half_l + np.abs(np.sin(dh)) * half_w
            ext_y = np.abs(np.sin(dh)) * half_l + np.abs(np.cos(dh)) * half_w
            length = getattr(v, "LENGTH", VEHICLE_LENGTH) / VEHICLE_LENGTH
            gx = np.abs(dx) - (half_l + ext_x * length)
            gy = np.abs(dy) - (half_w + ext_y)
            mx = p.margin_long0 + p.margin_long_rate * times
            my = p.margin_lat0 + p.margin_lat_rate * times
            limit = len(times)
            if oncoming and getattr(self, "_committed", False):
                limit = int(np.searchsorted(times, p.commit_horizon, side="right"))
            score = np.maximum(gx - mx, gy - my)[:limit]
            if score.size == 0:
                continue
            bad = np.nonzero(score < 0)[0]
            if bad.size:
                first_conflict = min(first_conflict, float(times[bad[0]]))
            min_clear = min(min_clear, float(score.min()))
        return first_conflict, min_clear

    def _evaluate(self, env: Any, action: int, others_cache: dict, dt: float, fpa: int, horizon: float) -> tuple[float, float]:
        n_actions = max(1, int(round(horizon)))
        n_steps = n_actions * fpa
        times = dt * np.arange(1, n_steps + 1)
        key = n_steps
        if key not in others_cache:
            others_cache[key] = self._others(env, times)
        others = others_cache[key]
        best = (-math.inf, -math.inf)
        # The candidate is safe if some continuation keeps it safe: hold, slow down, or (where
        # lane changes exist) move over one lane and hold, e.g. to complete an overtake.
        plans = [[action] + [cont] * (n_actions - 1) for cont in (Action.IDLE, Action.SLOWER)]
        if self.scenario.lane_changes and self.params.lateral and n_actions > 1:
            # Swerving into the oncoming lane (two-way) is no escape.
            sides = (Action.LANE_RIGHT,) if self.scenario.name == "two-way" else (Action.LANE_RIGHT, Action.LANE_LEFT)
            for side in sides:
                if side != action:
                    plans.append([action, side] + [Action.IDLE] * (n_actions - 2))
        for plan in plans:
            traj = self._rollout_ego(env, plan, dt, fpa)
            res = self._clearance(env, traj, others, times, plan)
            if res > best:
                best = res
            if best[0] == math.inf:
                break
        return best

    def act(self, env_unwrapped: Any) -> int:
        env = env_unwrapped
        if (trivial := nothing_to_decide(env)) is not None:
            return trivial
        avail = list(env.action_type.get_available_actions())
        fpa = int(env.config["simulation_frequency"] // env.config["policy_frequency"])
        dt = 1.0 / env.config["simulation_frequency"]
        proposals = self._proposals(env, avail)
        horizon = self.params.horizon
        cache: dict = {}
        results: dict[int, tuple[float, float]] = {}
        for a in proposals:
            results[a] = self._evaluate(env, a, cache, dt, fpa, horizon)
            if results[a][0] == math.inf and self._extra_check(env, a, dt, fpa):
                return a
            if results[a][0] == math.inf:
                results[a] = (horizon, results[a][1])  # safe short-term, unsafe over the long check
        return max(proposals, key=lambda a: (results[a], -proposals.index(a)))

    def _extra_check(self, env: Any, action: int, dt: float, fpa: int) -> bool:
        """Long-horizon check against oncoming (two-way) or crossing (junction) traffic."""
        p = self.params
        horizon = max(p.oncoming_horizon, p.crossing_horizon)
        if horizon <= p.horizon:
            return True
        ego = env.vehicle
        if p.oncoming_horizon and action not in (Action.LANE_LEFT,) and ego.target_lane_index[2] != 0:
            return True  # only pulling out into / staying in the oncoming lane needs the long check
        res = self._evaluate(env, action, {}, dt, fpa, horizon)
        return res[0] == math.inf
