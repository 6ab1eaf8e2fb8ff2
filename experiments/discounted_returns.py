"""The credit-assignment table: the discounted return, from the first step, of the strikes on the
three fixed layouts, for the paper's teacher, the oracle's plan, the aimed teacher and optionally
the greedy policy of a trained run (its last checkpoint).

    python experiments/discounted_returns.py [--run DIR ...] [--seed S] [--markdown]

G_gamma = sum_t gamma^t r_t over the episode, at gamma = 1 (the score), 0.99 (this project's
default) and 0.999 (the authors'). A learner that maximises G_gamma prefers the oracle's slower
strike only where its G_gamma is larger.
"""

from __future__ import annotations

import argparse

import numpy as np

import gdqn_jax
from gdqn_jax.oracle import replay, shipped_oracle_plans
from gdqn_jax.policy import load_policy, play
from gdqn_jax.teachers import aimed_teacher_action, teacher_action
from gdqn_jax.wrappers.render import play_episode

GAMMAS = (1.0, 0.99, 0.999)


def discounted(rewards: np.ndarray, gamma: float) -> float:
    rewards = np.asarray(rewards, np.float64)
    return float(np.sum(rewards * gamma ** np.arange(len(rewards))))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--run", action="append", default=[], help="a run folder (repeatable)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--markdown", action="store_true")
    args = ap.parse_args()
    env, params = gdqn_jax.make()
    teacher = lambda s: teacher_action(s, params)  # noqa: E731
    aimed = lambda s: aimed_teacher_action(s, params)  # noqa: E731
    learned = {f"learned ({run}, seed {args.seed})": load_policy(run, seed=args.seed)
               for run in args.run}
    rows = []
    for name, entry in shipped_oracle_plans("paper").items():
        xy = entry["puck_xy"]
        episodes = {
            "teacher (Section 4.5)": play_episode(env, params, xy, teacher),
            "oracle plan": replay(params, xy, entry["actions"]),
            "aimed teacher": play_episode(env, params, xy, aimed),
            **{who: play(policy, xy).episode for who, policy in learned.items()},
        }
        for who, ep in episodes.items():
            returns = [discounted(ep.rewards, g) for g in GAMMAS]
            rows.append([name, who, ep.steps, ep.goal, *returns])
    head = ["layout", "policy", "steps", "goal", *(f"G at {g:g}" for g in GAMMAS)]
    if args.markdown:
        print("| " + " | ".join(head) + " |\n|" + "---|" * len(head))
        for row in rows:
            print("| " + " | ".join(f"{v:.1f}" if isinstance(v, float) else str(v)
                                    for v in row) + " |")
    else:
        for row in rows:
            print(*(f"{v:.1f}" if isinstance(v, float) else str(v) for v in row), sep="\t")


if __name__ == "__main__":
    main()
