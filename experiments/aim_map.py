"""The aimed teacher's aim as a function of the puck: how often it flips, what each search
scores, and how well the learned aim (features=learned_aim) holds it (docs/learning-study.md,
round 6).

    python experiments/aim_map.py [--run RUN_DIR] [--png aim_map.png] --out results/aim_map.json

- `flips`: the fraction of the 256 layouts beyond both sets whose aim turns by more than 20
  degrees when the puck moves by 0.15 in x or in y, for the grid and the per-mode searches;
- the teacher alone (goal bonus 100) with each search on the validation, evaluation and beyond
  layouts: mean return and goal rate;
- the learned aim of a `learned_aim.fit_aim` fit (the trainer's, from key 0), or with `--run`
  the aim network of that run's seeds: its error against the per-mode search on the validation
  and beyond pucks, the fraction of pucks it puts in another mode, and the teacher's own
  controller flying it;
- with `--run`, the run's policy on the beyond layouts split by the teacher's aim being steady
  or not there (its return over the teacher's);
- `--png`: the two searches' aim maps over the spawn box, side by side.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import gdqn_jax
from gdqn_jax.agents import learned_aim
from gdqn_jax.env.state import state_from_obs
from gdqn_jax.teachers import aimed

sys.path.insert(0, str(Path(__file__).resolve().parent))
from standalone_study import TEACHER_BONUS, layout_sets, play_sets  # noqa: E402

NUDGES = np.asarray([(0.15, 0.0), (-0.15, 0.0), (0.0, 0.15), (0.0, -0.15)], np.float32)


def search(params, kind):
    return jax.jit(jax.vmap(lambda p: aimed.aim(p, params, TEACHER_BONUS, kind)))


def unsteady(aim_fn, xy) -> np.ndarray:
    """Per layout: does the aim turn by more than 20 degrees under a 0.15 nudge of the puck?"""
    th = np.degrees(np.asarray(aim_fn(jnp.asarray(xy))))
    moved = np.stack([np.degrees(np.asarray(aim_fn(jnp.asarray(xy + d)))) for d in NUDGES])
    return np.abs(moved - th).max(0) > 20.0


def learned(aim_params, params):
    def one(p):
        obs = jnp.zeros(8).at[4].set(p[0]).at[6].set(p[1])
        x = learned_aim.puck_input(obs, params)
        return learned_aim.aim_of(*learned_aim.AimNet().apply({"params": aim_params}, x))
    return jax.jit(jax.vmap(one))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", help="a learned_aim run folder: its aim networks and policies")
    ap.add_argument("--png")
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    env, params = gdqn_jax.make()
    sets = {k: v for k, v in layout_sets(params).items() if k != "fixed"}
    out: dict = {"flips": {}, "teacher": {}}
    for kind in aimed.AIM_SEARCHES:
        out["flips"][kind] = float(unsteady(search(params, kind), sets["beyond"]).mean())
        pol = lambda obs, k=kind: aimed.aimed_teacher_action(state_from_obs(obs), params,
                                                             TEACHER_BONUS, search=k)
        played = play_sets(env, params, pol, sets)
        out["teacher"][kind] = {n: {"return": float(v["ret"].mean()),
                                    "goal_rate": float(v["goal"].mean())}
                                for n, v in played.items()}
    nets = {}
    if args.run:
        for seed in json.loads((Path(args.run) / "config.json").read_text())["seeds"]:
            pol = gdqn_jax.load_policy(args.run, seed=seed)
            nets[f"seed {seed}"] = (pol.params["params"]["aim"], pol)
    else:
        w0 = learned_aim.AimNet().init(jax.random.key(0), jnp.zeros(2))["params"]
        t0 = time.perf_counter()
        fit = jax.jit(lambda w: learned_aim.fit_aim(jax.random.key(1), w, params,
                                                    TEACHER_BONUS, "modes"))
        w = jax.block_until_ready(fit(w0))
        out["fit_seconds_with_compile"] = time.perf_counter() - t0
        nets["fit"] = (w, None)
    modes = search(params, "modes")
    steady = ~unsteady(modes, sets["beyond"]) if args.run else None
    grid_steady = ~unsteady(search(params, "grid"), sets["beyond"]) if args.run else None
    teacher_modes = play_sets(env, params, lambda obs: aimed.aimed_teacher_action(
        state_from_obs(obs), params, TEACHER_BONUS, search="modes"), sets)
    out["learned"] = {}
    for name, (w, pol) in nets.items():
        aim_fn = learned(w, params)
        row = {}
        for s in ("validation", "beyond"):
            xy = jnp.asarray(sets[s])
            th, ref = np.asarray(aim_fn(xy)), np.asarray(modes(xy))
            mode = lambda t, xy=xy: np.asarray(jax.vmap(
                lambda p, a: aimed.strike_mode(p, a, params))(xy, jnp.asarray(t)))
            err = np.degrees(np.abs(th - ref))
            row[s] = {"median_error_deg": float(np.median(err)),
                      "p90_error_deg": float(np.percentile(err, 90)),
                      "other_mode": float(np.mean(mode(th) != mode(ref)))}
        flown = play_sets(env, params, lambda obs, f=aim_fn: aimed.aimed_teacher_action(
            state_from_obs(obs), params, TEACHER_BONUS, theta=f(obs[None, jnp.array([4, 6])])[0]),
            sets)
        row["teacher_flying_it"] = {n: float(v["ret"].mean()) for n, v in flown.items()}
        if pol is not None:
            ratio = play_sets(env, params, pol.grid_act, {"beyond": sets["beyond"]})[
                "beyond"]["ret"] / teacher_modes["beyond"]["ret"]
            row["policy_over_teacher_beyond"] = {
                "all": float(ratio.mean()), "aim_steady": float(ratio[steady].mean()),
                "aim_unsteady": float(ratio[~steady].mean()),
                "grid_aim_unsteady": float(ratio[~grid_steady].mean())}
        out["learned"][name] = row
    if args.png:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        xs = np.linspace(params.spawn_x_lo, params.spawn_x_hi, 53)
        ys = np.linspace(params.spawn_y_lo, params.spawn_y_hi, 51)
        grid = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1).reshape(-1, 2).astype(np.float32)
        fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
        for ax, kind in zip(axes, aimed.AIM_SEARCHES, strict=True):
            th = np.degrees(np.asarray(search(params, kind)(jnp.asarray(grid)))).reshape(53, 51)
            im = ax.imshow(th.T, origin="lower", cmap="coolwarm", vmin=-45, vmax=45,
                           extent=[xs[0], xs[-1], ys[0], ys[-1]])
            ax.set_title(f"aim_search={kind}")
            ax.set_xlabel("puck x")
        axes[0].set_ylabel("puck y")
        fig.colorbar(im, ax=axes, label="aim (contact normal), degrees")
        fig.savefig(args.png, dpi=90)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1))
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
