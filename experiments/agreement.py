"""How closely a trained striker follows the aimed teacher that labelled its states.

For each run folder (its last checkpoint, `gdqn_jax.load_policy`) this plays two greedy rollouts
on each of the first 64 random evaluation layouts (those of the shipped random-layout oracle):
the learner's own, and the teacher's. Along each it counts the steps on which the learner's
greedy action is the teacher's action in that state (the teacher with the run's own
`aim_goal_bonus`). Agreement on the teacher's path says how well the labels were fitted;
agreement on the learner's own path, how far it drifts from them where it acts. The puck's
speed after each strike and the episode's steps say where the return goes.

    python experiments/agreement.py RUN_DIR [RUN_DIR ...] [--seed 0] [--markdown]
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np

import gdqn_jax
from gdqn_jax import runs
from gdqn_jax.env.aimed import aimed_teacher_action, state_from_obs
from gdqn_jax.evaluate import make_eval_set, observation, state_at
from gdqn_jax.oracle.results import shipped_oracle
from gdqn_jax.reproduce import records


def rollouts(policy, teacher, env, params, layouts, teacher_acts: bool):
    """Greedy episodes from each layout, acted by the teacher or the learner, recording both
    actions at every live step."""
    max_steps = int(params.max_steps_in_episode)

    def one(xy):
        s = state_at(params, xy)

        def body(c, _):
            s, obs, done, ret = c
            a_l, a_t = policy(obs), teacher(obs)
            obs2, s2, r, term, trunc, info = env.step(None, s, a_t if teacher_acts else a_l,
                                                      params)
            live = ~done
            speed = jnp.linalg.norm(info["puck_vel_after"]) * (info["strike"] & live)
            return (s2, obs2, done | term | trunc, ret + jnp.where(live, r, 0.0)), (
                a_l, a_t, live, info["goal"] & live, speed)

        init = (s, observation(s), jnp.bool_(False), jnp.float32(0))
        (_, _, _, ret), (a_l, a_t, live, goal, speed) = jax.lax.scan(body, init, None,
                                                                    length=max_steps)
        return ret, a_l == a_t, live, jnp.any(goal), jnp.max(speed)

    return [np.asarray(x) for x in jax.jit(jax.vmap(one))(layouts)]


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--markdown", action="store_true")
    args = ap.parse_args(argv)
    oracle = shipped_oracle("paper", "eval")["layouts"]
    best = np.array([float(e["best_return"]) for e in oracle])
    rows = []
    for run in args.runs:
        pol = gdqn_jax.load_policy(run, seed=args.seed)
        bonus = float(runs.read_json(pol.folder / "config.json")["config"].get("aim_goal_bonus", 0))
        env, params = pol.env, pol.env_params
        layouts = make_eval_set(env, params, pol.preset, 256, 2024).random_layouts[: len(best)]
        teacher = lambda o, b=bonus, p=params: aimed_teacher_action(state_from_obs(o), p, b)
        row = {"run": run, "goal_bonus": bonus}
        for who, teacher_acts in (("learner", False), ("teacher", True)):
            ret, same, live, goal, speed = rollouts(pol.act, teacher, env, params, layouts,
                                                    teacher_acts)
            row[f"{who}_optimality"] = float(ret.mean() / best.mean())
            row[f"{who}_goal_rate"] = float(goal.mean())
            row[f"{who}_steps"] = float(live.sum(1).mean())
            row[f"{who}_strike_speed"] = float(speed[speed > 0].mean())
            row[f"agree_on_{who}_path"] = float((same & live).sum() / live.sum())
        rows.append(row)
    cols = list(rows[0])
    print(records(cols, rows, args.markdown))


if __name__ == "__main__":
    main()
