"""How much the aimed teacher leaves on the table, and how much of it a smooth function of the
puck can learn (docs/learning-study.md, round 7).

    python experiments/aim_offsets.py layouts [--span 3.0 --num 61]
    python experiments/aim_offsets.py pucks [--pucks 16384]

`layouts`: on the 64 validation layouts, the per-mode teacher's aim turned by each of `num`
offsets over +-`span` degrees is flown by its controller through the env (no learning): the
teacher's own return, the best offset's per layout, and the best by its worst return within
+-w grid steps, each over the validation oracle's return, with its goal rate.

`pucks`: two sets of pucks drawn from the spawn box (keys 7 and 8), each flown at the
refinement's grid of offsets (learned_aim.REFINE_OFFSETS) around the searched aim. An aim is
fitted on the first set in two ways, and scored on the second by the flown return at its
nearest grid offset, over the teacher's: (a) regression of the aim network onto each puck's
best offset by its worst return within +-w steps; (b) the offset network maximising the
interpolated flown returns (`learned_aim.fit_offset`'s objective), on the first N pucks; (c) the
same with the run-up's arrival phases as inputs too (where within a step each axis's full-effort
run-up from its start would reach the contact point), which might order the sides by time; (d)
the mean offset of 4 offset networks, each fitted on its own 4,096 pucks of the first set.
`--parts` picks which of a-d to fit.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax

import gdqn_jax
from gdqn_jax.agents import learned_aim as la
from gdqn_jax.oracle.results import entries, shipped_oracle
from gdqn_jax.teachers import aimed

BONUS = 100.0  # the striker's teacher (aim_goal_bonus=100), per-mode search


def flown(pucks, theta, offsets, params, goals=False):
    """[N, K] returns of the controller flying theta + each offset, and with `goals` [N, K]
    whether each ended in a goal (flown again with a goal bonus of 1: the difference)."""
    run = jax.jit(la.flown_returns)
    ret = np.asarray(run(pucks, theta, offsets, params))
    if not goals:
        return ret, None
    return ret, np.asarray(run(pucks, theta, offsets, params, 1.0)) - ret > 0.5


def best_by_window(ret, window):
    worst = np.asarray(la.window_min(jnp.asarray(ret), window))
    centre = ret.shape[1] // 2
    pick = worst.argmax(1)
    return np.where(worst[np.arange(len(ret)), pick] > worst[:, centre], pick, centre)


def layouts(args, params):
    data = entries(shipped_oracle("paper", "validation"))
    xy = jnp.asarray([e["puck_xy"] for e in data.values()], jnp.float32)
    oracle = np.mean([e["best_return"] for e in data.values()])
    offsets = jnp.asarray(np.deg2rad(np.linspace(-args.span, args.span, args.num)), jnp.float32)
    theta = jax.jit(jax.vmap(lambda p: aimed.aim(p, params, BONUS, "modes")))(xy)
    ret, goal = flown(xy, theta, offsets, params, goals=True)
    rows = np.arange(len(ret))
    step = 2 * args.span / (args.num - 1)
    print(f"teacher: {ret[:, args.num // 2].mean() / oracle:.4f}, goals "
          f"{goal[:, args.num // 2].mean():.3f}")
    print(f"best offset per layout: {ret.max(1).mean() / oracle:.4f}, goals "
          f"{goal[rows, ret.argmax(1)].mean():.3f}")
    for w in (1, 2, 3, 4):
        pick = best_by_window(ret, w)
        print(f"best by its worst within +-{w * step:.1f} deg: "
              f"{ret[rows, pick].mean() / oracle:.4f}, goals {goal[rows, pick].mean():.3f}, "
              f"mean |offset| {np.rad2deg(np.abs(np.asarray(offsets)[pick])).mean():.2f} deg")


def _fit(loss, init, steps, n):
    opt = optax.adam(optax.cosine_decay_schedule(la.FIT_LR, steps))

    @jax.jit
    def go(w):
        def step(carry, k):
            w, s = carry
            g = jax.grad(loss)(w, jax.random.randint(k, (la.FIT_BATCH,), 0, n))
            u, s = opt.update(g, s, w)
            return (optax.apply_updates(w, u), s), None

        keys = jax.random.split(jax.random.key(1), steps)
        return jax.lax.scan(step, (w, opt.init(w)), keys)[0][0]

    return go(init)


def arrival_phases(pucks, theta, params):
    """[N, 6]: sin and cos of the fractional step at which each axis's run-up from rest at its
    start reaches the contact point, and the run-up room per axis (over 10)."""

    def one(p, t):
        n, c, sign, start, room, inside = aimed.plan_axes(p, t, params)
        lo, hi = aimed._axis_box(params, 0.0)
        back = jnp.where(sign > 0, lo, -hi)
        tau = jax.vmap(aimed.run_up, in_axes=(0, None, 0, 0, None))(
            sign * start, 0.0, sign * c, back - 1.0, params)[0]
        phase = 2 * jnp.pi * (tau / params.dt - jnp.floor(tau / params.dt))
        return jnp.concatenate([jnp.sin(phase), jnp.cos(phase), room / 10.0])

    return jax.jit(jax.vmap(one))(jnp.asarray(pucks), jnp.asarray(theta))


def other_side(p, side, chunk=1024):
    """The fraction of pucks p [N, 2] whose nearest other puck has the opposite sign of `side`
    (pucks with side 0, or whose neighbour's is 0, left out)."""
    near = np.empty(len(p), int)
    for i in range(0, len(p), chunk):
        d = ((p[i:i + chunk, None, :] - p[None, :, :]) ** 2).sum(-1)
        d[np.arange(d.shape[0]), np.arange(i, i + d.shape[0])] = np.inf
        near[i:i + chunk] = d.argmin(1)
    both = (side != 0) & (side[near] != 0)
    return float(np.mean(side[both] != side[near][both]))


class _OffsetOf(la.OffsetNet):
    """OffsetNet on any inputs."""


def pucks(args, params):
    lo, hi = la._spawn_box(params)
    offsets = jnp.asarray(la.REFINE_OFFSETS)
    grid = np.asarray(la.REFINE_OFFSETS)
    sets = []
    for key in (7, 8):
        p = jax.random.uniform(jax.random.key(key), (args.pucks, 2), minval=lo, maxval=hi)
        t0 = time.perf_counter()
        theta = jax.jit(jax.vmap(lambda q: aimed.aim(q, params, BONUS, "modes")))(p)
        ret, _ = flown(p, theta, offsets, params)
        print(f"set {key}: {args.pucks} pucks x {len(grid)} offsets flown in "
              f"{time.perf_counter() - t0:.0f} s")
        sets.append((p, np.asarray(theta), ret))
    (pa, ta, ra), (pb, tb, rb) = sets
    centre = len(grid) // 2

    def on(r, offset):  # the flown return at the nearest grid offset, over the teacher's
        idx = np.clip(np.round(offset / la.REFINE_STEP).astype(int) + centre, 0, len(grid) - 1)
        return r[np.arange(len(r)), idx].mean() / r[:, centre].mean()

    def held_out(offset_b):
        return on(rb, offset_b)

    for w in (0, 1, 2):
        pick = best_by_window(ra, w)
        ratio = ra[np.arange(len(ra)), pick].mean() / ra[:, centre].mean()
        print(f"exact per puck, window {w}: {ratio:.4f}")
    xa, xb = la.scaled_pucks(pa, params), la.scaled_pucks(pb, params)
    for w in ((1, 2, 3) if "a" in args.parts else ()):  # (a) regression onto the refined aims
        target = jnp.asarray(ta + grid[best_by_window(ra, w)])
        mode = jax.vmap(lambda q, t: aimed.strike_mode(q, t, params))(pa, target)
        net = la.AimNet()

        def loss(v, i, net=net, target=target, mode=mode):
            logits, angles = net.apply({"params": v}, xa[i])
            ce = optax.softmax_cross_entropy_with_integer_labels(logits, mode[i])
            return jnp.mean(ce + la.ANGLE_WEIGHT * (la._angle_of(angles, mode[i]) - target[i]) ** 2)

        v = _fit(loss, net.init(jax.random.key(0), jnp.zeros(2))["params"], la.FIT_STEPS,
                 len(pa))
        aim_a, aim_b = (np.asarray(la.aim_of(*net.apply({"params": v}, x))) for x in (xa, xb))
        print(f"(a) regression onto the best by window {w}: held out {held_out(aim_b - tb):.4f}"
              f", on its own pucks {on(ra, aim_a - ta):.4f}")
        if w == 1:
            side = np.sign(grid[best_by_window(ra, w)])
            print(f"    pucks whose nearest neighbour's best offset (window {w}) lies on the "
                  f"other side: {other_side(np.asarray(pa), side):.3f}")
    for n in (args.pucks, 8192, 4096):  # (b) the offset network on the flown returns
        if n > args.pucks or "b" not in args.parts:
            continue
        for w in (0, 1, 2):
            score = la.window_min(jnp.asarray(ra[:n]), w)
            net = la.OffsetNet()

            def loss(v, i, net=net, score=score):
                return -jnp.mean(la.interpolated_return(score[i], net.apply({"params": v}, xa[i]),
                                                        offsets))

            v = _fit(loss, net.init(jax.random.key(0), jnp.zeros(2))["params"],
                     la.REFINE_STEPS, n)
            off_b = np.asarray(net.apply({"params": v}, xb))
            print(f"(b) offset network, {n} pucks, window {w}: held out {held_out(off_b):.4f}")
    if "c" in args.parts:
        arrival(params, pa, ta, ra, pb, tb, xa, xb, offsets, held_out)
    if "d" in args.parts:  # (d) bagging: the mean of 4 offset networks on disjoint pucks
        score = la.window_min(jnp.asarray(ra), 1)
        means = []
        for i in range(4):
            part = slice(4096 * i, 4096 * (i + 1))
            net = la.OffsetNet()

            def loss_d(v, j, net=net, s=score[part], x=xa[part]):
                return -jnp.mean(la.interpolated_return(s[j], net.apply({"params": v}, x[j]),
                                                        offsets))

            v = _fit(loss_d, net.init(jax.random.key(i), jnp.zeros(2))["params"],
                     la.REFINE_STEPS, 4096)
            means.append(np.asarray(net.apply({"params": v}, xb)))
        print(f"(d) single networks: {', '.join(f'{held_out(m):.4f}' for m in means)}; "
              f"their mean offset: held out {held_out(np.mean(means, 0)):.4f}")


def arrival(params, pa, ta, ra, pb, tb, xa, xb, offsets, held_out):
    """(c): the offset network with the arrival phases as inputs too, window 1."""
    fa = jnp.concatenate([xa, arrival_phases(pa, ta, params)], -1)
    fb = jnp.concatenate([xb, arrival_phases(pb, tb, params)], -1)
    score = la.window_min(jnp.asarray(ra), 1)
    net = _OffsetOf()

    def loss_c(v, i):
        return -jnp.mean(la.interpolated_return(score[i], net.apply({"params": v}, fa[i]),
                                                offsets))

    v = _fit(loss_c, net.init(jax.random.key(0), fa[:1])["params"], la.REFINE_STEPS, len(pa))
    off_b = np.asarray(net.apply({"params": v}, fb))
    print(f"(c) offset network with the arrival phases, window 1: held out {held_out(off_b):.4f}")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="what", required=True)
    lay = sub.add_parser("layouts")
    lay.add_argument("--span", type=float, default=3.0)
    lay.add_argument("--num", type=int, default=61)
    puc = sub.add_parser("pucks")
    puc.add_argument("--pucks", type=int, default=16384)
    puc.add_argument("--parts", default="abcd", help="which fits to run (letters of a-d)")
    args = p.parse_args(argv)
    _, params = gdqn_jax.make()
    (layouts if args.what == "layouts" else pucks)(args, params)


if __name__ == "__main__":
    main()
