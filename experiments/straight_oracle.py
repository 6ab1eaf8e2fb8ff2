"""The straight-shot oracle of the goal-conditioned task's direct skill: the planner's default
search (the shipped goal oracle's) per (layout, target) of the direct pairs, under the reward
with EnvParams.bank = STRAIGHT, which pays the accuracy term only when the puck touches no side
wall before the line. The paper's direct reward pays it whatever the path, so the shipped
oracle banks most of its direct shots; this is the ruler of a skill that must not.

    python experiments/straight_oracle.py --split eval --out results/straight_eval.json [--quick]

Writes an oracle file of the same shape as the shipped ones ("target" [y_g, 2]).
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

from gdqn_jax.env.goals import with_goal
from gdqn_jax.env.params import make_params
from gdqn_jax.env.rewards import STRAIGHT
from gdqn_jax.oracle.planner import OracleConfig, make_planner
from gdqn_jax.oracle.results import goal_pairs, replay, write_json
from gdqn_jax.teachers import SkillTeacherEnv


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--split", choices=("eval", "validation"), default="eval")
    ap.add_argument("--num", type=int, default=64)
    ap.add_argument("--out", required=True)
    ap.add_argument("--start", type=int, default=0, help="plan the direct pairs [start, stop)")
    ap.add_argument("--stop", type=int, default=None)
    ap.add_argument("--quick", action="store_true",
                    help="a tenth of the search (3 restarts, 10 profile and 40 polish rounds of "
                         "256 plans): about 0.6 s a pair")
    args = ap.parse_args(argv)
    params = jax.tree.map(jnp.asarray, make_params("paper"))
    layouts, goals = goal_pairs(params, args.split, args.num)
    names = [n for n in layouts if n.endswith("/direct")][args.start:args.stop]
    config = OracleConfig(samples=256, profile_iterations=10, polish=40, restarts=3) \
        if args.quick else OracleConfig()
    planner = make_planner(SkillTeacherEnv("paper"), params, config)
    key = jax.random.key(0)
    compiled = planner.compiled(key, params, 1)
    entries, t0 = [], time.perf_counter()
    for i, name in enumerate(names):
        target = np.float32([goals[name][0], STRAIGHT])
        p = with_goal(params, target)
        xy = np.float32(layouts[name])
        plan = jax.device_get(compiled(key, p, jnp.asarray(xy[None])))
        steps = int(plan.steps[0])
        actions = np.asarray(plan.actions[0])[:steps]
        ep = replay(p, xy, actions)
        wall = float(ep.infos[-1]["first_wall"]) if ep.strike else 0.0
        entries.append({"name": name, "puck_xy": [float(v) for v in layouts[name]],
                        "best_return": ep.ret, "actions": actions.tolist(), "goal": ep.goal,
                        "strike": ep.strike, "steps": steps,
                        "teacher_return": float(plan.teacher_return[0]),
                        "target": [float(v) for v in target], "skill": "direct",
                        "cross_y": float(ep.infos[-1]["cross_y"]) if ep.strike else None,
                        "first_wall": wall, "skill_goal": bool(ep.goal and wall == 0.0)})
        print(f"{i + 1}/{len(names)} {name} best {ep.ret:.1f} teacher "
              f"{entries[-1]['teacher_return']:.1f}", flush=True)
    write_json({"format": 1, "preset": "paper", "kind": "grid", "layouts": entries,
                "settings": {**config.__dict__, "layouts": f"straight_{args.split}"},
                "timing": {"plan_s": round(time.perf_counter() - t0, 3)}}, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
