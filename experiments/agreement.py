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
from gdqn_jax.env.rollout import OnState, rollout
from gdqn_jax.env.state import observation
from gdqn_jax.oracle import layout_arrays, shipped_oracle
from gdqn_jax.reproduce import records
from gdqn_jax.teachers import aimed_teacher_action


def rollouts(policy, teacher, env, params, layouts, teacher_acts: bool):
    """Greedy episodes from each layout, acted by the teacher or the learner: the return, where
    the two agree on each step's state, the live steps, the goal and the strike's speed."""

    def one(xy):
        out = rollout(env, params, xy, teacher if teacher_acts else policy, record=True)
        traj = out.trajectory
        obs = jax.vmap(observation)(jax.tree.map(lambda x: x[:-1], traj.states))
        other = jax.vmap(policy if teacher_acts else teacher)(obs)
        speed = jnp.linalg.norm(traj.info["puck_vel_after"], axis=-1) * (
            traj.info["strike"] & traj.live)
        return out.ret, traj.action == other, traj.live, out.goal, jnp.max(speed)

    return [np.asarray(x) for x in jax.jit(jax.vmap(one))(layouts)]


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--markdown", action="store_true")
    args = ap.parse_args(argv)
    layouts, best = layout_arrays(shipped_oracle("paper", "eval"))
    rows = []
    for run in args.runs:
        pol = gdqn_jax.load_policy(run, seed=args.seed)
        bonus = float(runs.read_json(pol.folder / "config.json")["config"].get("aim_goal_bonus", 0))
        env, params = pol.env, pol.env_params
        teacher = OnState(lambda s, b=bonus, p=params: aimed_teacher_action(s, p, b))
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
