"""The aimed teacher's margin (`aimed.AIM_MARGIN`): how wide a window of contact normals its
search keeps paying (docs/learning-study.md, round 8).

    python experiments/aim_margin.py pucks 7 [--margins 0.012,0.006,0.003]
    python experiments/aim_margin.py layouts validation [--margins ...]   # then evaluation

The search keeps the angle whose *worst* score within +-AIM_MARGIN rad (0.012, 0.69 degrees)
is the best: a margin against the impact model's error. Each margin is a teacher of its own
(`aimed.aim(..., margin=M)`, TrainConfig.aim_margin): the striker's teacher, per-mode search,
goal bonus 100, its controller flying the aim (`learned_aim.flown_episode`).

`pucks KEY`: 4,096 pucks drawn from the spawn box (key KEY; never the layout sets), each
margin's mean flown return over the teacher's at its own margin, and its goal rate: a margin
learned from the teacher's own strikes, on training pucks alone. `layouts SPLIT`: the 64
layouts of the split (validation, evaluation), the three fixed layouts and 256 beyond both
(seed 2026; docs/learning-study.md), over the oracle's return where one is shipped.
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np

import gdqn_jax
from gdqn_jax.agents import learned_aim as la
from gdqn_jax.oracle.results import entries, eval_layouts, shipped_oracle, validation_layouts
from gdqn_jax.teachers import aimed

BONUS = 100.0  # the striker's teacher: aim_goal_bonus=100, per-mode search
MARGINS = "0.012,0.009,0.006,0.005,0.004,0.003,0.0025,0.002,0.0015"
FIXED = ("left", "middle", "right")


def fly(pucks, margin: float, params):
    """(returns, goals) [N] of the teacher searching with `margin` and flying its aim."""
    def one(puck):
        return la.flown_episode(puck, aimed.aim(puck, params, BONUS, "modes", margin), params)

    ret, goal = jax.jit(lambda ps: jax.lax.map(one, ps, batch_size=16))(pucks)
    return np.asarray(ret), np.asarray(goal)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", choices=("pucks", "layouts"))
    ap.add_argument("arg", help="pucks: the spawn-box key; layouts: validation or evaluation")
    ap.add_argument("--margins", default=MARGINS)
    ap.add_argument("--num", type=int, default=4096, help="pucks: how many")
    args = ap.parse_args(argv)
    _, params = gdqn_jax.make()
    margins = [float(m) for m in args.margins.split(",")]
    if args.what == "pucks":
        pucks = la.spawn_pucks(jax.random.key(int(args.arg)), args.num, params)
        base, _ = fly(pucks, aimed.AIM_MARGIN, params)
        print(f"{args.num} spawn-box pucks (key {args.arg}); the teacher's mean return "
              f"{base.mean():.2f} at margin {aimed.AIM_MARGIN}")
        print("| margin (rad) | over the teacher | goals |")
        print("|---|---|---|")
        for m in margins:
            ret, goal = fly(pucks, m, params)
            print(f"| {m:g} | {ret.mean() / base.mean():.4f} | {goal.mean():.3f} |", flush=True)
        return 0
    kind = {"validation": "validation", "evaluation": "eval"}[args.arg]
    oracle = entries(shipped_oracle("paper", kind))
    xy = jnp.asarray([e["puck_xy"] for e in oracle.values()], jnp.float32)
    best = np.asarray([e["best_return"] for e in oracle.values()])
    layouts = validation_layouts(params, 64) if kind == "validation" else eval_layouts(
        params, 64, 256, 2024)
    assert np.allclose(np.asarray(list(layouts.values()), np.float32), np.asarray(xy))
    fixed = entries(shipped_oracle("paper", "fixed"))
    fxy = jnp.asarray([fixed[n]["puck_xy"] for n in FIXED], jnp.float32)
    fbest = np.asarray([fixed[n]["best_return"] for n in FIXED])
    beyond = jnp.asarray(list(eval_layouts(params, 256, 256, 2026).values()), jnp.float32)
    base_beyond, _ = fly(beyond, aimed.AIM_MARGIN, params)
    print(f"| margin (rad) | {args.arg} / oracle | goals | fixed L / M / R / oracle | "
          "beyond / teacher | beyond goals |")
    print("|---|---|---|---|---|---|")
    for m in margins:
        ret, goal = fly(xy, m, params)
        fret, fgoal = fly(fxy, m, params)
        bret, bgoal = fly(beyond, m, params)
        fixed_txt = " / ".join(f"{r:.3f}" for r in fret / fbest)
        print(f"| {m:g} | {ret.mean() / best.mean():.4f} | {goal.mean():.2f} | {fixed_txt} "
              f"({int(fgoal.sum())}/3) | {bret.mean() / base_beyond.mean():.4f} | "
              f"{bgoal.mean():.2f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
