"""The direct skill's teacher restricted to the straight path (`aimed.skill_aim`, the skills
recipe's) against one free to bank (the best of the three strike modes, each refined, under the
same precision term), on the direct pairs of the shipped per-goal oracle (docs/skills.md).

    python experiments/direct_paths.py validation   # or eval

The paper's reward pays a direct target's accuracy term whatever the puck's path, and the
per-goal oracle plans by it; a goal scored *with the direct skill* is one that touches no side
wall before the line (`goals.skill_success`). Each row: the mean return over the oracle's, the
rate of goals scored with the skill, and the median |y* - y_g| over the pairs the oracle scores
a goal on.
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
DATA = Path(__file__).resolve().parents[1] / "gdqn_jax" / "oracle" / "data"


def any_path_aim(puck, params, goal_bonus, precision):
    """The best of the three strike modes' refined aims (as `aimed.aim(search="modes")`), each
    angle scored with the precision term (as `aimed.skill_aim`)."""
    coarse = jnp.asarray(aimed.AIM_COARSE)
    worst = aimed._robust_scores(coarse, aimed.AIM_COARSE_STEP, puck, params, goal_bonus,
                                 precision)
    mode = aimed.strike_mode(puck, coarse, params)

    def refine(k):
        fine = coarse[jnp.argmax(jnp.where(mode == k, worst, -jnp.inf))] + jnp.asarray(
            aimed.AIM_FINE)
        score = aimed._robust_scores(fine, aimed.AIM_FINE_STEP, puck, params, goal_bonus,
                                     precision)
        return fine[jnp.argmax(score)], jnp.max(score)

    angles, scores = jax.vmap(refine)(jnp.arange(3))
    return angles[jnp.argmax(scores)]


def teacher(params, precision: float, any_path: bool):
    def act(obs):
        gp = with_goal(params, obs[8:])
        state = state_from_obs(obs[:8])
        search = any_path_aim if any_path else aimed.skill_aim
        theta = search(state.puck_pos, gp, BONUS, precision)
        return aimed.aimed_teacher_action(state, gp, BONUS, theta=theta)

    return act


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("split", choices=("validation", "eval"))
    ap.add_argument("--precision", default="60,20")
    args = ap.parse_args(argv)
    params = make_params("paper")
    data = [e for e in json.loads((DATA / f"paper_goals_{args.split}.json").read_text())
            ["layouts"] if e["skill"] == "direct"]
    xy = jnp.asarray([e["puck_xy"] for e in data], jnp.float32)
    goal = jnp.asarray([e["target"] for e in data], jnp.float32)
    best = float(np.mean([e["best_return"] for e in data]))
    scored = np.asarray([e["goal"] for e in data])
    print(f"{len(data)} direct pairs ({args.split}); the oracle's mean return {best:.1f}")
    print("| teacher | precision | return / oracle | goals with the skill | median miss |")
    print("|---|---|---|---|---|")
    for any_path in (False, True):
        for precision in (float(p) for p in args.precision.split(",")):
            out = jax.jit(lambda a, b, p=precision, f=any_path: goal_eval.pair_outcomes(
                params, teacher(params, p, f), a, b))(xy, goal)
            dy = np.where(scored, np.asarray(out["dy"]), np.nan)
            name = "free to bank" if any_path else "straight (skill_aim)"
            print(f"| {name} | {precision:g} | {float(np.mean(out['ret'])) / best:.3f} | "
                  f"{float(np.mean(out['success'])):.2f} | {np.nanmedian(dy):.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
