"""Which fit of the chooser's value head (gdqn_jax.skill_values) ranks the goals best, on the
validation layouts (docs/skills.md, "The fitted chooser").

    python experiments/skill_values_study.py runs/skills-seeds/seed-0 [--pucks 2048 8192]
        [--ensemble K] [--margins 0 2 5]

The greedy episode towards each of the 15 candidate goals is flown from each of the 64
validation layouts (what the rollout chooser computes at decision time); each fit's choice is
scored by the flown return of the goal it picks, beside the best goal's (the rollout chooser)
and the direct goal at the centre's. The fits: mean squared error on N spawn-box pucks (2,048
and 8,192; the default is skill_values.VALUE_PUCKS), and a softmax over the goals ascending the
expected flown return (the choice itself, not the values). `--ensemble K` adds the mean of K
mean-squared-error fits on the same pucks (their own init and minibatch keys); `--margins`
scores each mean-squared-error fit's choice with the direct goal at the centre preferred by that
much predicted return (a prior for the goal the direct-only striker plays). `--symmetric` adds
two mirror-symmetric fits (the table is symmetric in y, so a goal's value at the puck (x, y) is
the mirrored goal's, (-y_g, -bank), at (x, -y) for a symmetric striker): the mean-squared-error
fit on the pucks and their mirror images, the mirrored pucks given the mirrored goals' returns
("augmented"), and a network whose prediction is the mean of its outputs at the puck and, with
the goals swapped, at the mirrored puck ("equivariant", as the aim's `aim_symmetric`); it also
flies the mirrored validation layouts to measure how far the striker itself is from symmetric,
and prints how far its learned aim and its teacher's searched aim are.
The flights are kept under RUN/values-study/ and read back by a later call.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import gdqn_jax
from gdqn_jax import skill_values as sv
from gdqn_jax.agents import skills
from gdqn_jax.agents.learned_aim import adam_fit, scaled_pucks, spawn_pucks
from gdqn_jax.env.goals import with_goal
from gdqn_jax.oracle.results import entries, shipped_oracle
from gdqn_jax.policy import candidate_goals
from gdqn_jax.teachers import aimed


def _flown(path: Path, compute):
    """The flights at `path` (.npy), flown and written the first time."""
    if path.exists():
        return np.load(path)
    out = np.asarray(compute())
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npy")
    np.save(tmp, out)
    tmp.replace(path)
    return out


def _print_aim_asymmetry(pol, val, goals, flip):
    """How far the run's learned aim, and the skill teacher's searched aim, are from mirror
    symmetry on the validation layouts: |aim(puck, goal) + aim(mirrored puck, mirrored goal)|
    over every (layout, candidate goal) pair (a mirror negates the aim's angle)."""
    params = pol.env_params.env
    aim_w = pol.params["params"]["aim"]
    symmetric = bool(pol.config.network.aim_symmetric)

    def learned(puck, goal):
        return skills.fitted_goal_aim(aim_w, puck, goal, params, symmetric)

    def searched(puck, goal):
        return aimed.skill_aim(puck, with_goal(params, goal),
                               float(pol.config.guidance.aim_goal_bonus))

    for name, f in (("learned aim", learned), ("skill teacher's aim", searched)):
        grid = jax.jit(jax.vmap(jax.vmap(f, (None, 0)), (0, None)))
        gap = np.rad2deg(np.abs(np.asarray(grid(val, goals))
                                + np.asarray(grid(val * flip, -goals))))
        print(f"  the {name}'s asymmetry: median {np.median(gap):.3f} deg, p90 "
              f"{np.percentile(gap, 90):.3f}, max {gap.max():.3f}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run")
    ap.add_argument("--pucks", type=int, nargs="+", default=[2048, 8192])
    ap.add_argument("--ensemble", type=int, default=0)
    ap.add_argument("--margins", type=float, nargs="*", default=[])
    ap.add_argument("--no-softmax", action="store_true")
    ap.add_argument("--symmetric", action="store_true")
    args = ap.parse_args(argv)
    pol = gdqn_jax.load_policy(args.run)
    params = pol.env_params.env
    goals = candidate_goals(params)
    fly = jax.jit(lambda p: sv.flown_skill_returns(pol, p, goals))
    val = jnp.asarray([e["puck_xy"] for e in entries(shipped_oracle("paper", "validation"))
                       .values()], jnp.float32)
    cache = Path(args.run) / "values-study"
    flown_val = _flown(cache / "flown-validation.npy", lambda: fly(val))  # [64, G]
    rows = np.arange(len(val))
    direct = int(np.flatnonzero((np.asarray(goals) == [0.0, 0.0]).all(1))[0])
    print(f"{args.run} (seed {pol.seed}), validation layouts: rollout chooser "
          f"{flown_val.max(1).mean():.1f}, direct at the centre {flown_val[:, direct].mean():.1f}")
    n_max = max(args.pucks)
    pucks = spawn_pucks(jax.random.key(0), n_max, params)
    flown = jnp.asarray(_flown(cache / f"flown-pucks-{n_max}.npy", lambda: fly(pucks)))
    flown = flown / sv.VALUE_SCALE  # the first N of these for each N (spawn_pucks' one draw)
    x, xv = scaled_pucks(pucks, params), scaled_pucks(val, params)
    net = sv.SkillValueNet(int(goals.shape[0]))

    def score(pred, label):
        pick = np.asarray(jnp.argmax(pred, -1))
        print(f"  {label}: {flown_val[rows, pick].mean():.1f} "
              f"(the rollout chooser's goal on {np.mean(pick == flown_val.argmax(1)):.2f})")

    def fit(loss, n, k):
        w = net.init(jax.random.key(1 + 10 * k), x[:1])["params"]
        return jax.jit(lambda key, w: adam_fit(key, w, loss, sv.VALUE_STEPS, n))(
            jax.random.key(2 + 10 * k), w)

    if args.symmetric:
        flip = jnp.float32([1.0, -1.0])
        g = np.asarray(goals)  # the mirrored goal of each goal: (-y_g, -bank)
        perm = np.asarray([int(np.flatnonzero(np.isclose(g, [-a, -b]).all(1))[0])
                           for a, b in g])
        xm, xvm = scaled_pucks(pucks * flip, params), scaled_pucks(val * flip, params)

        def sym(w, z, zm):  # the equivariant prediction: the goals swapped at the mirrored puck
            return 0.5 * (net.apply({"params": w}, z) + net.apply({"params": w}, zm)[..., perm])

        _print_aim_asymmetry(pol, val, goals, flip)
        mirrored = _flown(cache / "flown-validation-mirrored.npy", lambda: fly(val * flip))
        gap = np.abs(mirrored[:, perm] - flown_val)
        print(f"  the striker's asymmetry on the validation layouts: mean |V(mirror) - V| "
              f"{gap.mean():.1f}, over {np.mean(gap > 1.0):.2f} of the (layout, goal) pairs by "
              f"more than 1; the rollout chooser on the mirrored layouts "
              f"{mirrored.max(1).mean():.1f}")

    for n in args.pucks:
        mse = lambda w, i: jnp.mean((net.apply({"params": w}, x[i]) - flown[i]) ** 2)
        if args.symmetric:
            aug = lambda w, i: 0.5 * (
                jnp.mean((net.apply({"params": w}, x[i]) - flown[i]) ** 2)
                + jnp.mean((net.apply({"params": w}, xm[i]) - flown[i][:, perm]) ** 2))
            score(net.apply({"params": fit(aug, n, 0)}, xv), f"mse, {n} pucks, augmented")
            eqv = lambda w, i: jnp.mean((sym(w, x[i], xm[i]) - flown[i]) ** 2)
            score(sym(fit(eqv, n, 0), xv, xvm), f"mse, {n} pucks, equivariant")
        preds = [net.apply({"params": fit(mse, n, 0)}, xv)]
        score(preds[0], f"mse, {n} pucks")
        if not args.no_softmax:
            soft = lambda w, i: -jnp.mean(jnp.sum(
                jax.nn.softmax(net.apply({"params": w}, x[i])) * flown[i], -1))
            score(net.apply({"params": fit(soft, n, 0)}, xv), f"softmax, {n} pucks")
        for k in range(1, args.ensemble):
            preds.append(net.apply({"params": fit(mse, n, k)}, xv))
        if args.ensemble > 1:
            score(jnp.mean(jnp.stack(preds), 0), f"mean of {args.ensemble} mse fits, {n} pucks")
        for m in args.margins:
            bonus = jnp.zeros(goals.shape[0]).at[direct].set(m / sv.VALUE_SCALE)
            score(preds[0] + bonus, f"mse, {n} pucks, direct preferred by {m:g}")
            if args.ensemble > 1:
                score(jnp.mean(jnp.stack(preds), 0) + bonus,
                      f"mean of {args.ensemble}, {n} pucks, direct preferred by {m:g}")


if __name__ == "__main__":
    main()
