"""How precisely the learned aim must hold the narrow teacher's (docs/learning-study.md,
round 9): the aim network's fit (its widths, training pucks and Adam steps) against the
controller that flies it, with no search at run time.

    python experiments/aim_precision.py --variants 64x64x64:16384:4000,128x128x128:65536:16000 \
        --keys 0,1 [--margin 0.003] [--split validation]

Each variant is `WIDTHS:PUCKS:STEPS[:sym]` (`learned_aim.fit_aim`'s network widths, num_pucks
and steps, and `sym` for the mirror-symmetric network; the trainer's default is
64x64x64:16384:4000), fitted from each of `--keys` to the
striker's teacher (per-mode search, goal bonus 100, margin `--margin`). Per variant and key: the
aim's error against the teacher's on the split's 64 layouts (median and 90th percentile, in
degrees, and the fraction put in another strike mode), and the teacher's controller flying the
fitted aim (`learned_aim.flown_episode`) on them and on the three fixed layouts: the mean
return over the split's oracle, the goal rate, and each fixed layout's return over the default
teacher's (margin 0.012) there. Settings are chosen on `--split validation`; `evaluation` is
for reporting after the choice.
"""

from __future__ import annotations

import argparse
import time
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

import gdqn_jax
from gdqn_jax.agents import learned_aim as la
from gdqn_jax.oracle.results import entries, shipped_oracle
from gdqn_jax.teachers import aimed

BONUS = 100.0  # the striker's teacher: aim_goal_bonus=100, per-mode search
FIXED = ("left", "middle", "right")


def fly(pucks, thetas, params):
    """(returns, goals) [N] of the teacher's controller flying each puck's aim."""
    ret, goal = jax.jit(lambda ps, th: jax.lax.map(lambda a: la.flown_episode(*a, params),
                                                   (ps, th), batch_size=16))(pucks, thetas)
    return np.asarray(ret), np.asarray(goal)


def teacher_aims(pucks, params, margin):
    return jax.jit(jax.vmap(lambda p: aimed.aim(p, params, BONUS, "modes", margin)))(pucks)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variants", required=True)
    ap.add_argument("--keys", default="0,1")
    ap.add_argument("--margin", type=float, default=0.003)
    ap.add_argument("--split", choices=("validation", "evaluation"), default="validation")
    args = ap.parse_args(argv)
    _, params = gdqn_jax.make()
    oracle = entries(shipped_oracle("paper", {"validation": "validation",
                                              "evaluation": "eval"}[args.split]))
    xy = jnp.asarray([e["puck_xy"] for e in oracle.values()], jnp.float32)
    best = np.asarray([e["best_return"] for e in oracle.values()])
    fixed = entries(shipped_oracle("paper", "fixed"))
    fxy = jnp.asarray([fixed[n]["puck_xy"] for n in FIXED], jnp.float32)
    base_fixed, _ = fly(fxy, teacher_aims(fxy, params, aimed.AIM_MARGIN), params)
    th_teacher = teacher_aims(xy, params, args.margin)
    ret, goal = fly(xy, th_teacher, params)
    mode_teacher = jax.vmap(lambda p, t: aimed.strike_mode(p, t, params))(xy, th_teacher)
    tf, _ = fly(fxy, teacher_aims(fxy, params, args.margin), params)
    print(f"teacher alone, margin {args.margin:g}: {args.split} {ret.mean() / best.mean():.4f}, "
          f"goals {goal.mean():.3f}, fixed / default teacher "
          + " / ".join(f"{v:.3f}" for v in tf / base_fixed))
    print(f"| variant | key | {args.split} / oracle | goals | fixed / default teacher | "
          "aim error median, p90 (deg) | other mode | fit s |")
    print("|---|---|---|---|---|---|---|---|")
    for spec in args.variants.split(","):
        widths, num, steps, *sym = spec.split(":")
        sym = sym == ["sym"]
        hidden = tuple(int(w) for w in widths.split("x"))
        rows = []
        for k in (int(k) for k in args.keys.split(",")):
            init_key, fit_key = jax.random.split(jax.random.key(k))
            w = la.AimNet(hidden, sym).init(init_key, jnp.zeros(2))["params"]
            t0 = time.perf_counter()
            fit = partial(la.fit_aim, params=params, goal_bonus=BONUS, search="modes",
                          margin=args.margin, num_pucks=int(num), steps=int(steps),
                          symmetric=sym)
            w = jax.jit(lambda w, key, fit=fit: fit(key, w))(w, fit_key)
            w = jax.block_until_ready(w)
            secs = time.perf_counter() - t0
            th = la.fitted_aim(w, xy, params, symmetric=sym)
            err = np.degrees(np.abs(np.asarray(th - th_teacher)))
            mode = jax.vmap(lambda p, t: aimed.strike_mode(p, t, params))(xy, th)
            ret, goal = fly(xy, th, params)
            fr, _ = fly(fxy, la.fitted_aim(w, fxy, params, symmetric=sym), params)
            rows.append((ret.mean() / best.mean(), goal.mean(), fr / base_fixed))
            same = np.asarray(mode) == np.asarray(mode_teacher)
            print(f"| {spec} | {k} | {rows[-1][0]:.4f} | {rows[-1][1]:.3f} | "
                  + " / ".join(f"{v:.3f}" for v in rows[-1][2])
                  + f" | {np.median(err[same]):.3f}, {np.percentile(err[same], 90):.3f} | "
                  f"{1 - same.mean():.3f} | {secs:.0f} |", flush=True)
        opt = np.asarray([r[0] for r in rows])
        print(f"| {spec} | mean | {opt.mean():.4f} | {np.mean([r[1] for r in rows]):.3f} | "
              f"{sum(bool(np.all(r[2] >= 1.0)) for r in rows)}/{len(rows)} keys all >= 1 | | | |",
              flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
