"""The aimed teacher against the naive one (Section 4.5) and the oracle.

Plays each teacher (`gdqn_jax.env.rollout.rollout`, the trainer's evaluation's rollout) from
the three fixed layouts and from the trainer's random evaluation layouts, and prints return,
steps and goal per fixed layout, and mean return, goal rate and strike rate on the random ones,
next to the shipped oracle's fixed-layout best returns.

    python experiments/aimed_teacher.py [--preset paper] [--num-layouts 256] [--seed 2024]
                                        [--goal-bonus 100] [--out runs/aimed_teacher.json]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import gdqn_jax
from gdqn_jax.env.rollout import OnState, rollout
from gdqn_jax.evaluate import FIXED_NAMES, make_eval_set
from gdqn_jax.oracle import entries, shipped_oracle
from gdqn_jax.teachers import aimed_teacher_action, teacher_action


def teachers(env, params, goal_bonus: float):
    out = {
        "naive": OnState(lambda s: teacher_action(s, params)),
        "aimed": OnState(lambda s: aimed_teacher_action(s, params)),
    }
    if goal_bonus:
        out["aimed+goal"] = OnState(lambda s: aimed_teacher_action(s, params, goal_bonus))
    return out


def evaluate(env, params, policy, layouts):
    return jax.device_get(jax.jit(jax.vmap(lambda xy: rollout(env, params, xy, policy)))(layouts))


def oracle_fixed(preset: str) -> dict[str, dict]:
    data = shipped_oracle(preset, "fixed")
    return {} if data is None else entries(data)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="paper")
    parser.add_argument("--num-layouts", type=int, default=256)
    parser.add_argument("--seed", type=int, default=2024)
    parser.add_argument("--goal-bonus", type=float, default=100.0,
                        help="also play the aimed teacher preferring goals by this much (0: not)")
    parser.add_argument("--out", default=None, help="write the numbers as JSON here")
    args = parser.parse_args(argv)

    env, params = gdqn_jax.make("AirHockeyStrike-v0", preset=args.preset)
    eval_set = make_eval_set(env, params, args.preset, args.num_layouts, args.seed)
    oracle = oracle_fixed(args.preset)
    result: dict = {"preset": args.preset, "num_layouts": args.num_layouts, "seed": args.seed,
                    "teachers": {}}
    for name, policy in teachers(env, params, args.goal_bonus).items():
        t0 = time.perf_counter()
        fix = evaluate(env, params, policy, eval_set.fixed_layouts)
        rnd = evaluate(env, params, policy, eval_set.random_layouts)
        row = {"seconds": round(time.perf_counter() - t0, 1)}
        for i, lay in enumerate(FIXED_NAMES):
            row[lay] = {"return": float(fix.ret[i]), "steps": int(fix.steps[i]),
                        "goal": bool(fix.goal[i])}
        row["random"] = {"mean_return": float(np.mean(rnd.ret)),
                         "goal_rate": float(np.mean(rnd.goal)),
                         "strike_rate": float(np.mean(rnd.strike)),
                         "mean_steps": float(np.mean(rnd.steps)),
                         "min_return": float(np.min(rnd.ret))}
        result["teachers"][name] = row
    if oracle:
        result["oracle"] = {lay: {"return": oracle[lay]["best_return"],
                                  "steps": oracle[lay]["steps"], "goal": oracle[lay]["goal"]}
                            for lay in FIXED_NAMES}

    head = f"{'':11s}" + "".join(f"{lay:>22s}" for lay in FIXED_NAMES) + f"{'random':>30s}"
    print(head)
    rows = dict(result["teachers"])
    if oracle:
        rows["oracle"] = result["oracle"]
    for name, row in rows.items():
        cells = "".join(
            f"{row[lay]['return']:9.1f} {row[lay]['steps']:4d} "
            f"{'goal' if row[lay]['goal'] else 'miss':>6s}  " for lay in FIXED_NAMES)
        rnd = row.get("random")
        tail = (f"   return {rnd['mean_return']:6.1f}  goals {rnd['goal_rate']:.3f}"
                if rnd else "")
        print(f"{name:11s}{cells}{tail}")
    if oracle:
        for name in [n for n in result["teachers"] if n.startswith("aimed")]:
            ratio = {lay: result["teachers"][name][lay]["return"] / oracle[lay]["best_return"]
                     for lay in FIXED_NAMES}
            result[f"{name}_over_oracle"] = ratio
            print(f"{name} / oracle: " + "  ".join(f"{k} {v:.3f}" for k, v in ratio.items()))
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    return result


if __name__ == "__main__":
    jnp.zeros(())  # initialise the backend before timing
    main()
