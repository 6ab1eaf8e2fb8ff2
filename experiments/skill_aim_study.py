"""How much of the skills striker's gap to its teacher is its learned aim's (docs/skills.md).

    python experiments/skill_aim_study.py [--split validation] [--keys 0 1] \
        [--variants plain symmetric]

The skill teacher's controller (goal bonus 100, the recipe's) flies the (layout, goal) pairs of
the split twice over: with the aim it searches (`aimed.skill_aim`), and with a learned aim, the
goal-conditioned aim network fitted to that search as a skills run fits it when it starts
(`skills.fit_goal_aim`, one fit per key and variant; "symmetric" is `aim_symmetric=1`). Per
skill it prints the return over the shipped per-goal oracle, the goals scored with the goal's
skill, the median |y* - y_g| over the pairs the oracle scores; then the learned aim's error
against the search (degrees) and its mirror asymmetry |aim(puck, goal) + aim(mirrored puck,
mirrored goal)|.
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np

from gdqn_jax import goal_eval
from gdqn_jax.agents import skills
from gdqn_jax.env.goals import with_goal
from gdqn_jax.env.params import OBS_SIZE, make_params
from gdqn_jax.env.state import state_from_obs
from gdqn_jax.teachers import aimed, skill_teacher_action

BONUS = 100.0  # the skills recipe's aim_goal_bonus
MIRROR_GOAL = skills.OBS_MIRROR[OBS_SIZE:]  # y_g and the bank code turn over


def teacher(params, aim_w=None, symmetric=False):
    """policy(obs [10]): the skill teacher, flying the searched aim or the learned one."""
    def act(obs):
        goal = obs[OBS_SIZE:]
        state = state_from_obs(obs[:OBS_SIZE])
        theta = None if aim_w is None else skills.fitted_goal_aim(
            aim_w, state.puck_pos, goal, params, symmetric)
        return skill_teacher_action(state, with_goal(params, goal), BONUS, theta)

    return act


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--split", default="validation", choices=goal_eval.GOAL_SPLITS)
    ap.add_argument("--keys", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--variants", nargs="+", default=["plain", "symmetric"],
                    choices=["plain", "symmetric"])
    args = ap.parse_args(argv)
    params = make_params("paper")
    gs = goal_eval.make_goal_eval_set(params, "paper", True)
    groups = [g for g in gs.groups if g[0] == args.split]
    lo, hi = groups[0][2], groups[-1][3]
    xy, goal, scored = gs.xy[lo:hi], gs.goal[lo:hi], gs.scored[lo:hi]
    oracle = goal_eval.goal_oracle_means(params, "paper", True)
    searched = jax.jit(jax.vmap(lambda p, g: aimed.skill_aim(p, with_goal(params, g), BONUS)))
    theta = searched(xy, goal)

    def row(name, policy):
        out = jax.jit(lambda a, b: goal_eval.pair_outcomes(params, policy, a, b))(xy, goal)
        cells = []
        for split, skill, a, b in groups:
            part = jax.tree.map(lambda x, a=a, b=b: x[a - lo:b - lo], out)
            m = goal_eval.group_metrics(part, scored[a - lo:b - lo], params.y_max)
            cells.append(f"{float(m['return']) / oracle[(split, skill)]:.3f} / "
                         f"{float(m['success']):.2f} / {float(m['dy']):.2f}")
        print(f"| {name} | " + " | ".join(cells) + " |", flush=True)

    skills_ = [g[1] for g in groups]
    print(f"{hi - lo} {args.split} pairs; each cell: return / oracle, goals with the skill, "
          "median miss")
    print("| aim | " + " | ".join(skills_) + " |")
    print("|---" * (len(skills_) + 1) + "|")
    row("searched (the skill teacher)", teacher(params))
    errors = []
    for variant in args.variants:
        symmetric = variant == "symmetric"
        for k in args.keys:
            init = skills.goal_aim_net(symmetric).init(jax.random.key(100 + k),
                                                       jnp.zeros((1, 2 + skills.GOAL_INPUT_SIZE)))
            w = jax.jit(lambda key, w0, s=symmetric: skills.fit_goal_aim(
                key, w0, params, BONUS, s))(jax.random.key(k), init["params"])
            row(f"learned, {variant}, key {k}", teacher(params, w, symmetric))
            aim = skills.fitted_goal_aim(w, xy, goal, params, symmetric)
            mirrored = skills.fitted_goal_aim(w, xy * jnp.float32([1.0, -1.0]),
                                              goal * MIRROR_GOAL, params, symmetric)
            err = np.degrees(np.abs(np.asarray(aim - theta)))
            asym = np.degrees(np.abs(np.asarray(aim + mirrored)))
            errors.append((variant, k, err, asym))
    print("\n| aim | error vs the search: median / p90 / max (deg) | asymmetry: median / max |")
    print("|---|---|---|")
    for variant, k, err, asym in errors:
        print(f"| {variant}, key {k} | {np.median(err):.3f} / {np.percentile(err, 90):.3f} / "
              f"{err.max():.2f} | {np.median(asym):.4f} / {asym.max():.4f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
