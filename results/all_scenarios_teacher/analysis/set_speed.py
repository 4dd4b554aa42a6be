"""Is the demonstrator's action a function of what the student observes? Rule-driver episodes on a
scenario; small MLPs fit the labels from the observation with and without the ego's set speed
(MDPVehicle.speed_index, hidden from the observation). Analysis only, not part of the library.

    PYTHONPATH=. python results/all_scenarios_teacher/analysis/set_speed.py SCENARIO EPISODES   # set_speed.log: 150 each
"""
import sys, time
import numpy as np, torch
from envs import make_env
from envs.demonstrator import make_demonstrator
from envs.demonstrator_policy import DemonstratorPolicy

torch.set_num_threads(1)
scenario, episodes = sys.argv[1], int(sys.argv[2])

class Recording:
    def __init__(self, inner): self.inner, self.log = inner, []
    def reset(self): self.inner.reset()
    def act(self, env):
        a = self.inner.act(env); self.log.append((a, env.vehicle.speed_index, len(env.vehicle.target_speeds))); return a

X, Y, S, E = [], [], [], []
t0 = time.time()
rec = Recording(make_demonstrator(scenario, kind="rule", seed=0))
env = make_env(scenario, seed=0, expert_labels=True, demonstrator=rec)
for ep in range(episodes):
    rec.log.clear()
    env.set_seed(5000 + ep)
    td = env.rollout(60, DemonstratorPolicy(), break_when_any_done=True)
    T = td.batch_size[0]
    # the first act() may come from the wrapper's reset before set_seed's reset; keep the last T+1
    log = rec.log[-(T + 1):]
    acts = td["expert_action"].reshape(-1).tolist()
    assert [l[0] for l in log[:T]] == acts, (scenario, ep)
    for t in range(T):
        feats = [td["ego"][t].reshape(-1), td["agents"][t][:, -1].reshape(-1), td["nav", "command"][t].reshape(-1)]
        X.append(torch.cat(feats).numpy()); Y.append(acts[t]); S.append(log[t][1] / max(log[t][2] - 1, 1)); E.append(ep)
X, Y, S, E = np.array(X, np.float32), np.array(Y), np.array(S, np.float32), np.array(E)
print(f"{scenario}: {len(Y)} decisions from {episodes} episodes in {time.time() - t0:.0f} s; labels {np.bincount(Y, minlength=5).tolist()}")
val = E >= int(episodes * 0.8)
mu, sd = X[~val].mean(0), X[~val].std(0) + 1e-6
for name, feats in (("observation", X), ("observation + set speed", np.concatenate([X, S[:, None]], 1))):
    torch.manual_seed(0)
    f = torch.tensor(np.concatenate([(X - mu) / sd, feats[:, X.shape[1]:]], 1))
    y = torch.tensor(Y)
    net = torch.nn.Sequential(torch.nn.Linear(f.shape[1], 256), torch.nn.ReLU(), torch.nn.Linear(256, 256), torch.nn.ReLU(), torch.nn.Linear(256, 5))
    opt = torch.optim.Adam(net.parameters(), 1e-3)
    tr = torch.tensor(~val)
    for epoch in range(300):
        for idx in torch.randperm(int(tr.sum())).split(128):
            xb, yb = f[tr][idx], y[tr][idx]
            loss = torch.nn.functional.cross_entropy(net(xb), yb); opt.zero_grad(); loss.backward(); opt.step()
    with torch.no_grad():
        pred = net(f).argmax(-1)
    acc_tr = float((pred[tr] == y[tr]).float().mean()); acc_va = float((pred[~tr] == y[~tr]).float().mean())
    print(f"  {name:26s} train acc {acc_tr:.3f}  val acc {acc_va:.3f}")
