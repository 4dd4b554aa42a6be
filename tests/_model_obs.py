"""Random observations with the docs/CONTRACTS.md shapes, for the model tests."""

import torch
from tensordict import TensorDict


def random_obs(batch=(4,), seed=0, cfg=None) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    batch = tuple(batch)
    T, K, M, P, R = 4, 8, 6, 12, 5

    def r(*shape, scale=1.0):
        return torch.randn(*batch, *shape, generator=g) * scale

    bev = (torch.rand(*batch, T, 4, 32, 32, generator=g) > 0.8).float()
    agents = r(K, T, 7, scale=10.0)
    agents[..., 0] = (torch.rand(*batch, K, T, generator=g) > 0.3).float()
    lanes = r(M, P, 5, scale=10.0)
    lanes[..., 0] = 1.0
    ego = r(T, 6)
    ego[..., 0] = 20 + 5 * ego[..., 0]
    command = torch.nn.functional.one_hot(torch.randint(0, 4, batch, generator=g), 4).float()
    ref = r(R, 3, scale=20.0)
    ref[..., 0] = 1.0
    mask = torch.rand(*batch, 5, generator=g) > 0.3
    mask[..., 1] = True  # IDLE always available
    return TensorDict({"bev": bev, "agents": agents, "map": lanes, "ego": ego,
                       "nav": TensorDict({"command": command, "ref_points": ref}, batch_size=batch),
                       "action_mask": mask}, batch_size=batch)


def one_thread():
    """Generator for an autouse fixture: the model tests run single-threaded (on a loaded 2-core
    machine two intra-op threads make small-tensor forwards ~30x slower), then restore."""
    prev = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(prev)
