"""Why did the rule driver choose its action where the search teacher overruled it?

    python results/teacher/overrules/why.py SEEDS(a:b) [SCENARIO]    (default intersection)

At every overruled decision: the ego (position, lane, speed, set-speed index), IDM's acceleration toward the
top set speed, the leader (gap centre to centre, speed), the rule driver's proposals in order and, for each,
whether it passed the 4 s safety check and the long check (None: not reached). Counts by (rule, teacher,
whether the rule's first proposal was its action or failed a check) at the end.
"""
import collections, math, sys
from envs.make import make_raw_env
from envs.demonstrator import SearchDemonstrator
from expertad.contract import Action
scen = sys.argv[2] if len(sys.argv) > 2 else "intersection"
seeds = range(*map(int, sys.argv[1].split(":")))
reasons = collections.Counter()
for seed in seeds:
    env = make_raw_env(scen); env.reset(seed=seed); uw = env.unwrapped
    demo = SearchDemonstrator(scen, seed=seed); demo.reset(); done = False
    rule = demo.rule
    while not done:
        ego = uw.vehicle
        avail = list(uw.action_type.get_available_actions())
        before = demo.overruled
        # the rule driver's view, before the search; its rollouts draw from the rule driver's own generator,
        # so the state is put back afterwards and the episode stays the teacher's (as measure.py drives it)
        rng_state = rule._rng.get_state()
        try:
            props = rule._proposals(uw, avail)
            v_max = float(ego.target_speeds[-1])
            acc, front, rear = rule._lane_acc(uw, ego, ego.target_lane_index, v_max)
            fpa = int(uw.config["simulation_frequency"] // uw.config["policy_frequency"]); dt = 1.0 / uw.config["simulation_frequency"]
            evals = {}
            for a in props:
                r = rule._evaluate(uw, a, {}, dt, fpa, rule.params.horizon)
                evals[Action(a).name] = (r[0] == math.inf, rule._extra_check(uw, a, dt, fpa) if r[0] == math.inf else None)
        except Exception:  # nothing_to_decide states etc.
            props, evals, acc, front = [], {}, float('nan'), None
        rule._rng.set_state(rng_state)
        action = demo.act(uw)
        if demo.overruled > before:
            ra, ta = Action(int(demo.rule_action)).name, Action(int(action)).name
            first = Action(props[0]).name if props else None
            why = "proposed first" if first == ra else f"first {first} failed: {evals.get(first)}"
            reasons[(ra, ta, why.split(':')[0])] += 1
            gap = None if front is None else rule._gap(uw.road, ego, front, ego.target_lane_index)
            print(f"seed {seed} t={uw.time:.0f} x={ego.position.round(1)} lane={ego.lane_index} v={ego.speed:.1f} "
                  f"si={ego.speed_index} acc_here={acc:.2f} front={'-' if front is None else f'{gap:.1f}m v={front.speed:.1f}'} "
                  f"props={[Action(a).name for a in props]} evals={evals} rule={ra} teacher={ta}", flush=True)
        _, _r, term, trunc, _ = env.step(action); done = term or trunc
    env.close()
for k, n in reasons.most_common(): print(n, k)
