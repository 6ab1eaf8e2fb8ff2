"""How close is the oracle to the true optimum? Three measurements on the fixed layouts.

1. A coarse problem solved exactly: the grid action is held for 10 steps and the plan has 4 such
   blocks (then the zero action), so there are 25^4 = 390,625 plans, all of which are rolled out.
   The planner, restricted to the same problem, is compared with that exhaustive optimum.
2. The full problem (150 free grid actions): the default planner over several seeds against a
   search about 10x larger (more restarts, samples and rounds), and against a plain per-step
   CEM warm-started from the teacher with the default's budget.
3. The upper bound of `gdqn_jax.oracle.bound` (a relaxation, so the true optimum lies between
   the best plan found and it).

    python experiments/oracle_gap.py --out runs/oracle_gap.json [--seeds 3] [--quick]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

import gdqn_jax
from gdqn_jax.env.rollout import NO_OP, rollout_plan
from gdqn_jax.oracle import OracleConfig, make_planner, strike_upper_bound, write_json

COARSE_BLOCK, COARSE_BLOCKS = 10, 4


def exhaustive_coarse(env, params, puck_xy, block: int, blocks: int):
    """The best of all 25^blocks plans that hold each action `block` steps (then coast)."""
    horizon = int(params.max_steps_in_episode)
    rest = np.stack(np.meshgrid(*[np.arange(25)] * (blocks - 1), indexing="ij"), -1)
    rest = jnp.asarray(rest.reshape(-1, blocks - 1), jnp.int32)

    @jax.jit
    def chunk(first):
        d = jnp.concatenate([jnp.full((rest.shape[0], 1), first, jnp.int32), rest], axis=1)
        plans = jnp.repeat(d, block, axis=1)
        plans = jnp.concatenate(
            [plans, jnp.full((plans.shape[0], horizon - block * blocks), NO_OP, jnp.int32)], 1)
        out = jax.vmap(lambda p: rollout_plan(env, params, puck_xy, p))(plans)
        i = jnp.argmax(out.ret)
        return out.ret[i], d[i], out.steps[i], out.goal[i]

    best = None
    for first in range(25):
        ret, d, steps, goal = jax.device_get(chunk(jnp.int32(first)))
        if best is None or float(ret) > best["best_return"]:
            best = {"best_return": float(ret), "blocks": d.tolist(), "steps": int(steps),
                    "goal": bool(goal)}
    best["plans"] = 25**blocks
    return best


def run_planner(env, params, xy, config: OracleConfig, seed: int):
    planner = make_planner(env, params, config)
    p = jax.tree.map(jnp.asarray, params)
    t0 = time.perf_counter()
    compiled = planner.compiled(jax.random.key(seed), p, xy.shape[0])
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    out = jax.device_get(compiled(jax.random.key(seed), p, xy))
    wall = time.perf_counter() - t0
    return {
        "best_return": np.asarray(out.best_return, np.float64).tolist(),
        "steps": np.asarray(out.steps).tolist(),
        "goal": np.asarray(out.goal).tolist(),
        "wall_s": wall,
        "compile_s": compile_s,
        "env_steps_per_layout": config.env_steps_per_layout(planner.max_steps),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="paper", choices=("paper", "si"))
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--out", default=None, help="write the measurements as JSON here")
    ap.add_argument("--quick", action="store_true", help="small budgets (a smoke run)")
    ap.add_argument("--skip-exhaustive", action="store_true")
    ap.add_argument("--only-coarse", action="store_true", help="stop after the coarse problem")
    args = ap.parse_args(argv)
    if args.seeds < 1:
        ap.error("--seeds must be >= 1")

    env, params = gdqn_jax.make("AirHockeyStrike-v0", preset=args.preset)
    layouts = gdqn_jax.fixed_layouts(args.preset)
    names = list(layouts)
    xy = jnp.asarray([layouts[n] for n in names], jnp.float32)
    horizon = int(params.max_steps_in_episode)

    default = OracleConfig()
    if args.quick:
        default = dataclasses.replace(default, samples=128, restarts=3, profile_iterations=8,
                                      polish=8)
    # About 10x the default's env steps: twice the restarts and samples, 2.5x the rounds.
    large = dataclasses.replace(
        default, restarts=2 * default.restarts, samples=2 * default.samples,
        profile_iterations=int(2.5 * default.profile_iterations),
        polish=int(2.5 * default.polish), iterations=int(2.5 * default.iterations))
    # A plain per-step CEM, warm-started from the teacher, with about the default's budget in
    # env steps: what the profile stage and the polish add.
    rounds = default.restarts * (default.profile_iterations + default.iterations + default.polish)
    cem_only = dataclasses.replace(default, restarts=1, profile_iterations=0, polish=0,
                                   iterations=rounds // 2, samples=2 * default.samples,
                                   smoothing=0.3)
    coarse = dataclasses.replace(default, block=COARSE_BLOCK, horizon=COARSE_BLOCK * COARSE_BLOCKS)
    # The default's budget is about as many plans as the coarse problem has; this one draws a
    # tenth of them (9 restarts x 35 rounds x 130 candidates = 41k of 391k).
    coarse_small = dataclasses.replace(coarse, samples=128, profile_iterations=15, polish=20)
    report = {"preset": args.preset, "layouts": names, "configs": {
        "default": dataclasses.asdict(default), "large": dataclasses.asdict(large),
        "cem_only": dataclasses.asdict(cem_only), "coarse": dataclasses.asdict(coarse),
        "coarse_small": dataclasses.asdict(coarse_small)}}

    def say(msg):
        print(msg, flush=True)

    bounds = jax.device_get(jax.jit(jax.vmap(
        lambda p: strike_upper_bound(params, p, horizon)))(xy))
    report["upper_bound"] = np.asarray(bounds.value, np.float64).tolist()
    # The strike's reward alone (no time penalty): the bound's time term assumes the earliest
    # possible strike, which the fast strikes cannot make, so this part is the tighter check.
    no_time = params.replace(time_penalty=jnp.zeros_like(params.time_penalty))
    terminal = jax.device_get(jax.jit(jax.vmap(
        lambda p: strike_upper_bound(no_time, p, horizon)))(xy))
    report["terminal_upper_bound"] = np.asarray(terminal.value, np.float64).tolist()
    r_time = float(params.time_penalty)
    say("upper bound: " + ", ".join(f"{n} {b:.2f}" for n, b in zip(names, bounds.value,
                                                                        strict=True)))

    if not args.skip_exhaustive:
        t0 = time.perf_counter()
        exact = [exhaustive_coarse(env, params, xy[i], COARSE_BLOCK, COARSE_BLOCKS)
                 for i in range(len(names))]
        report["coarse_exhaustive"] = exact
        report["coarse_exhaustive_s"] = time.perf_counter() - t0
        for label, config in (("coarse_planner", coarse), ("coarse_small", coarse_small)):
            runs = [run_planner(env, params, xy, config, s) for s in range(args.seeds)]
            report[label] = runs
            plans = runs[0]["env_steps_per_layout"] // horizon
            for i, n in enumerate(names):
                found = [r["best_return"][i] for r in runs]
                gap = exact[i]["best_return"] - min(found)
                say(f"{label} {n:>6}: exhaustive {exact[i]['best_return']:.3f} "
                    f"({exact[i]['plans']} plans), planner ({plans} plans scored) min/max over "
                    f"{args.seeds} seeds {min(found):.3f}/{max(found):.3f}, worst gap {gap:.3f}")
        if args.only_coarse:
            if args.out:
                write_json(report, args.out)
            return 0

    for label, config, seeds in (("default", default, args.seeds), ("large", large, 1),
                                 ("cem_only", cem_only, args.seeds)):
        runs = [run_planner(env, params, xy, config, s) for s in range(seeds)]
        report[label] = runs
        for i, n in enumerate(names):
            found = [r["best_return"][i] for r in runs]
            say(f"{label:>8} {n:>6}: mean {np.mean(found):.2f} min {min(found):.2f} "
                f"max {max(found):.2f}  ({runs[0]['wall_s'] / len(names):.1f} s and "
                f"{runs[0]['env_steps_per_layout'] / 1e6:.1f}M env steps per layout)")

    summary = {}
    for i, n in enumerate(names):
        d = [r["best_return"][i] for r in report["default"]]
        all_runs = [*report["default"], *report["large"], *report["cem_only"]]
        j = int(np.argmax([r["best_return"][i] for r in all_runs]))
        best_known = all_runs[j]["best_return"][i]
        best_terminal = best_known + r_time * all_runs[j]["steps"][i]
        summary[n] = {
            "default_mean": float(np.mean(d)), "default_min": float(min(d)),
            "large": report["large"][0]["best_return"][i], "best_known": best_known,
            "upper_bound": report["upper_bound"][i],
            "gap_default_to_best_known_pct": 100 * (best_known - float(np.mean(d))) / best_known,
            "gap_best_known_to_bound_pct": 100 * (report["upper_bound"][i] - best_known)
            / report["upper_bound"][i],
            "cem_only_mean": float(np.mean([r["best_return"][i] for r in report["cem_only"]])),
            "best_known_steps": all_runs[j]["steps"][i],
            "best_known_terminal_reward": best_terminal,
            "terminal_upper_bound": report["terminal_upper_bound"][i],
            "gap_terminal_to_bound_pct": 100 * (report["terminal_upper_bound"][i] - best_terminal)
            / report["terminal_upper_bound"][i],
        }
        s = summary[n]
        say(f"{n:>6}: default {s['default_mean']:.2f} (min {s['default_min']:.2f}), large "
            f"{s['large']:.2f}, per-step CEM {s['cem_only_mean']:.2f}, bound "
            f"{s['upper_bound']:.2f} | default is {s['gap_default_to_best_known_pct']:.2f}% "
            f"below the best known; the best known is within "
            f"{s['gap_best_known_to_bound_pct']:.2f}% of the bound, its strike's reward "
            f"{s['best_known_terminal_reward']:.2f} (in {s['best_known_steps']} steps) within "
            f"{s['gap_terminal_to_bound_pct']:.2f}% of the strike-reward bound "
            f"{s['terminal_upper_bound']:.2f}")
    report["summary"] = summary
    report["device"] = str(jax.devices()[0].device_kind)
    if args.out:
        write_json(report, args.out)
        say(f"-> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
