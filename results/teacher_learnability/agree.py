"""A student's greedy action beside the rule driver's label along the rule driver's own trajectories
(the student rides along and does not drive): agreement and the confusion matrix.

    PYTHONPATH=<worktree of f2dbbbf> python results/teacher_learnability/agree.py runs/learn/rule-s1/checkpoints/last.pt

(The worktree gives highway-dense's definition before commit 0ee8435, the one these students learnt.)
"""
import sys

import torch

from envs import make_env
from policies import load_policy

ACTIONS = "LANE_LEFT IDLE LANE_RIGHT FASTER SLOWER".split()


def main(checkpoint: str, scenario: str = "highway-dense") -> None:
    torch.set_num_threads(1)
    total = agree = 0
    confusion = torch.zeros(5, 5, dtype=torch.long)  # [label, student action]
    for seed in range(1000, 1006):
        env = make_env(scenario, seed=seed, expert_labels=True, demonstrator="rule")
        actor = load_policy(checkpoint, env)[0]
        td = env.reset()
        for _ in range(40):
            with torch.no_grad():
                student = int(actor[0](td.clone())["logits"].argmax(-1))
            label = int(td["expert_action"])
            confusion[label, student] += 1
            total += 1
            agree += student == label
            td["action"] = torch.tensor(label)  # the rule driver drives
            td = env.step(td)
            if td["next", "done"].item():
                break
            td = env.step_mdp(td)
    print(f"agreement {agree / total:.3f} over {total} decisions")
    print("rows: label, columns: student (" + ", ".join(ACTIONS) + ")")
    print(confusion)


if __name__ == "__main__":
    main(*sys.argv[1:3])
