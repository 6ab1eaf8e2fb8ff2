"""The skill teacher's precision (`aimed.SKILL_PRECISION`) against the straight-shot oracle: the
direct skill's ruler (docs/skills.md).

    python experiments/skill_precision.py \
        --straight gdqn_jax/oracle/data/paper_goals_straight_validation.json [--precision 0,20,60]
        [--per-pair]

For each precision, the skill teacher (goal bonus 100) flies the direct pairs of the oracle file,
scored by the straight reward (no accuracy term after a side wall), as
`experiments/skills_report.py --straight` scores it: the mean return over the oracle's, the
rate of goals scored straight, and the median |y* - y_g| over the pairs the oracle scores
straight.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from gdqn_jax import goal_eval
from gdqn_jax.env.goals import with_goal
from gdqn_jax.env.params import make_params
from gdqn_jax.env.state import state_from_obs
from gdqn_jax.teachers import aimed

BONUS = 100.0


def teacher(params, precision: float):
    def act(obs):
        gp = with_goal(params, obs[8:])
        state = state_from_obs(obs[:8])
        theta = aimed.skill_aim(state.puck_pos, gp, BONUS, precision)
        return aimed.aimed_teacher_action(state, gp, BONUS, theta=theta)

    return act


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--straight", required=True, help="a straight-shot oracle file")
    ap.add_argument("--precision", default="0,20,60")
    ap.add_argument("--per-pair", action="store_true",
                    help="also each precision's per-pair return over the oracle's: its "
                         "quantiles and its correlation with the puck's |y| and x")
    args = ap.parse_args(argv)
    params = make_params("paper")
    data = json.loads(Path(args.straight).read_text())["layouts"]
    xy = jnp.asarray([e["puck_xy"] for e in data], jnp.float32)
    scored = jnp.asarray([e["target"] for e in data], jnp.float32)
    goal = scored.at[:, 1].set(0.0)  # what the teacher is asked: the direct skill
    best = float(np.mean([e["best_return"] for e in data]))
    straight = np.asarray([e["skill_goal"] for e in data])
    print(f"{len(data)} direct pairs; the oracle's mean return {best:.1f}, "
          f"scored straight on {straight.mean():.2f}")
    print("| precision | return / oracle | goals scored straight | median miss |")
    print("|---|---|---|---|")
    for precision in (float(p) for p in args.precision.split(",")):
        out = jax.jit(lambda a, b, c, p=precision: goal_eval.pair_outcomes(
            params, teacher(params, p), a, b, c))(xy, goal, scored)
        ret = np.asarray(out["ret"])
        m = goal_eval.group_metrics(out, jnp.asarray(straight), params.y_max)
        print(f"| {precision:g} | {ret.mean() / best:.3f} | {float(m['success']):.2f} | "
              f"{float(m['dy']):.2f} |")
        if args.per_pair:
            ratio = ret / np.asarray([e["best_return"] for e in data])
            q = np.quantile(ratio, [0.0, 0.1, 0.5, 0.9, 1.0])
            corr = [np.corrcoef(ratio, v)[0, 1] for v in (np.abs(np.asarray(xy[:, 1])),
                                                         np.asarray(xy[:, 0]))]
            print(f"|   | per pair: min {q[0]:.3f}, p10 {q[1]:.3f}, median {q[2]:.3f}, p90 "
                  f"{q[3]:.3f}, max {q[4]:.3f}; correlation with |y| {corr[0]:.2f}, with x "
                  f"{corr[1]:.2f} | | |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
