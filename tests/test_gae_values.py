"""trainers/rl/values.py: GAE values from one critic pass equal stock GAE(value_network=critic)."""

from __future__ import annotations

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.objectives.value import GAE

from trainers.rl.learner import BatchAdvantage
from trainers.rl.values import next_is_following_root, write_gae_values


class CountingCritic(TensorDictModule):
    """A value network over two observation keys that counts the rows it is called on."""

    def __init__(self):
        torch.manual_seed(0)
        net = nn.Linear(5, 1)
        super().__init__(lambda a, b: net(torch.cat([a, b.flatten(-2)], -1)), in_keys=["obs", ("nav", "pts")],
                         out_keys=["state_value"])
        self.net, self.rows = net, 0

    def forward(self, td, *args, **kwargs):
        self.rows += td.numel()
        return super().forward(td, *args, **kwargs)


def trajectories(envs=3, steps=7, resets=((0, 2), (2, 5)), seed=0):
    """[envs, steps] batch whose next obs of t is the root obs of t + 1 except after the (env, t)
    pairs in `resets`, where the env was reset (a fresh random observation follows)."""
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(envs, steps + 1, 3, generator=g)
    pts = torch.randn(envs, steps + 1, 1, 2, generator=g)
    nxt_obs, nxt_pts = obs[:, 1:].clone(), pts[:, 1:].clone()
    done = torch.zeros(envs, steps, 1, dtype=torch.bool)
    for e, t in resets:  # the episode ended at t: its final obs is not the next root
        nxt_obs[e, t] = torch.randn(3, generator=g)
        nxt_pts[e, t] = torch.randn(1, 2, generator=g)
        done[e, t] = True
    reward = torch.randn(envs, steps, 1, generator=g)
    return TensorDict({
        "obs": obs[:, :-1], "nav": {"pts": pts[:, :-1]},
        "next": {"obs": nxt_obs, "nav": {"pts": nxt_pts}, "reward": reward, "done": done, "terminated": done.clone()},
    }, batch_size=[envs, steps], names=[None, "time"])


def test_following_root_is_found_by_comparing_observations():
    data = trajectories()
    same = next_is_following_root(data, ["obs", ("nav", "pts")])
    expected = torch.ones(3, 7, dtype=torch.bool)
    expected[:, -1] = False  # no following step in the batch
    expected[0, 2] = expected[2, 5] = False  # resets
    assert torch.equal(same, expected)
    # a change in one key only (here the nested one) is enough to make the next obs new
    data.get(("next", "nav", "pts"))[1, 3] += 1.0
    assert not bool(next_is_following_root(data, ["obs", ("nav", "pts")])[1, 3])


def test_one_pass_values_and_advantages_equal_stock_gae():
    critic = CountingCritic()
    stock_data, ours = trajectories(), trajectories()
    stock = GAE(gamma=0.99, lmbda=0.95, value_network=critic, average_gae=False, deactivate_vmap=True)
    stock(stock_data)
    critic.rows = 0
    adv = BatchAdvantage(GAE(gamma=0.99, lmbda=0.95, value_network=None, average_gae=False), critic)
    adv(ours)
    for key in ("state_value", ("next", "state_value"), "advantage", "value_target"):
        torch.testing.assert_close(ours.get(key), stock_data.get(key), rtol=0, atol=1e-6)
    # 21 roots + 3 last steps + 2 resets, instead of 2 x 21
    assert critic.rows == adv.last_passes == 21 + 3 + 2


def test_single_step_rows():
    critic = CountingCritic()
    data = trajectories(envs=2, steps=1, resets=())
    rows = write_gae_values(critic, data)
    assert rows == 4  # every next obs is new
    with torch.no_grad():
        expected = critic.net(torch.cat([data.get(("next", "obs")), data.get(("next", "nav", "pts")).flatten(-2)], -1))
    torch.testing.assert_close(data.get(("next", "state_value")), expected)


def test_collected_root_values_leave_only_the_new_next_observations_to_the_critic():
    critic = CountingCritic()
    stock_data, ours = trajectories(), trajectories()
    GAE(gamma=0.99, lmbda=0.95, value_network=critic, average_gae=False, deactivate_vmap=True)(stock_data)
    with torch.no_grad():  # what the actor's collection pass leaves in the batch
        ours.set("actor_state_value", critic.net(torch.cat([ours.get("obs"), ours.get(("nav", "pts")).flatten(-2)], -1)))
    critic.rows = 0
    adv = BatchAdvantage(GAE(gamma=0.99, lmbda=0.95, value_network=None, average_gae=False), critic,
                         collected_value_key="actor_state_value")
    adv(ours)
    for key in ("state_value", ("next", "state_value"), "advantage", "value_target"):
        torch.testing.assert_close(ours.get(key), stock_data.get(key), rtol=0, atol=1e-6)
    assert critic.rows == adv.last_passes == 3 + 2  # the last step of every row and the two resets


def test_recompute_never_reads_the_collected_values():
    # after the first epoch the weights have moved: the collected values are stale, and recompute
    # must evaluate every root again (here they are wrong on purpose)
    critic = CountingCritic()
    stock_data, ours = trajectories(), trajectories()
    GAE(gamma=0.99, lmbda=0.95, value_network=critic, average_gae=False, deactivate_vmap=True)(stock_data)
    ours.set("actor_state_value", torch.full((3, 7, 1), 100.0))
    adv = BatchAdvantage(GAE(gamma=0.99, lmbda=0.95, value_network=None, average_gae=False), critic,
                         collected_value_key="actor_state_value")
    adv.recompute(ours)
    torch.testing.assert_close(ours.get("advantage"), stock_data.get("advantage"), rtol=0, atol=1e-6)
    assert adv.last_passes == 21 + 3 + 2
    # and the first call uses them (which is why it must only be given current ones)
    adv(ours)
    assert not torch.allclose(ours.get("advantage"), stock_data.get("advantage"))


def test_root_values_of_another_shape_are_refused():
    critic = CountingCritic()
    data = trajectories()
    try:
        write_gae_values(critic, data, root_values=torch.zeros(3, 6, 1))
    except ValueError as err:
        assert "(3, 6, 1)" in str(err) and "(3, 7)" in str(err)
    else:
        raise AssertionError("root values of the wrong shape were accepted")
