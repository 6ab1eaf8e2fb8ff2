"""Where a trained striker loses against the oracle, layout by layout.

Plays the greedy policy of each run folder (its last checkpoint, `gdqn_jax.load_policy`) and the
aimed teacher on the first 64 random evaluation layouts (those of the shipped random-layout
oracle) and sorts each layout's outcome: a goal, a strike that misses, a wall hit (the episode
ends with no strike) or a stall (the time limit). For each kind it prints how many layouts and
the mean return over the oracle's there, so one can tell a few catastrophic failures from
strikes that are a little weak everywhere.

    python experiments/failures.py RUN_DIR [RUN_DIR ...] [--seed 0] [--markdown]
"""

from __future__ import annotations

import argparse

import jax
import numpy as np

import gdqn_jax
from gdqn_jax.env.rollout import OnState, rollout
from gdqn_jax.oracle import layout_arrays, shipped_oracle
from gdqn_jax.reproduce import records
from gdqn_jax.teachers import aimed_teacher_action

KINDS = ("goal", "miss", "wall", "stall")


def outcomes(act, env, params, layouts) -> dict:
    max_steps = int(params.max_steps_in_episode)
    roll = jax.jit(jax.vmap(lambda xy: rollout(env, params, xy, act, max_steps)))(layouts)
    ret, goal, strike, steps = (np.asarray(roll.ret), np.asarray(roll.goal),
                                np.asarray(roll.strike), np.asarray(roll.steps))
    kind = np.where(goal, 0, np.where(strike, 1, np.where(steps >= max_steps, 3, 2)))
    return {"ret": ret, "kind": kind, "steps": steps}


def summary(name: str, out: dict, best: np.ndarray) -> dict:
    ratio = out["ret"] / best
    row = {"policy": name, "optimality": float(out["ret"].mean() / best.mean()),
           "median": float(np.median(ratio)), "steps": float(out["steps"].mean())}
    for i, k in enumerate(KINDS):
        sel = out["kind"] == i
        row[k] = int(sel.sum())
        row[f"{k}_ratio"] = float(ratio[sel].mean()) if sel.any() else float("nan")
    return row


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--markdown", action="store_true")
    args = ap.parse_args(argv)
    env, params = gdqn_jax.make(preset="paper")
    layouts, best = layout_arrays(shipped_oracle("paper", "eval"))
    teacher = OnState(lambda s: aimed_teacher_action(s, params))
    rows = [summary("aimed teacher", outcomes(teacher, env, params, layouts), best)]
    for run in args.runs:
        pol = gdqn_jax.load_policy(run, seed=args.seed)
        rows.append(summary(run, outcomes(pol.act, pol.env, pol.env_params, layouts), best))
    cols = ["policy", "optimality", "median", "steps"]
    cols += [c for k in KINDS for c in (k, f"{k}_ratio")]
    print(records(cols, rows, args.markdown))


if __name__ == "__main__":
    main()
