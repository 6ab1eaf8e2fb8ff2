"""Does the run-up's slack, chosen per puck, add to the refined aim? (docs/learning-study.md,
round 7, "the run-up's slack")

    python experiments/runup_slack.py layouts
    python experiments/runup_slack.py fly 7 & python experiments/runup_slack.py fly 8
    python experiments/runup_slack.py fit

The aimed teacher's controller arms a run-up that reaches its speed `aimed.RUNUP_SLACK` steps
at v_max before the contact (0.25). Each value below is a teacher of its own: the module
constant is set before the search and the controller are traced (their unjitted bodies, so
that each value traces anew).

`layouts`: on the 64 validation layouts, each slack's teacher flown at the refinement's 25
offsets (learned_aim.REFINE_OFFSETS) around its own searched aim: its return, the best slack
per layout at offset 0, and the best (slack, offset) by its worst return within +-0.1 degrees,
each over the validation oracle's return.

`fly SEED`: 4,096 pucks from the spawn box (key SEED), flown likewise for each slack (about
4 minutes on one core), saved under --dir. `fit`: on the pucks of key 7, an offset network
per slack (`learned_aim.fit_offset`'s objective), then a chooser of the slack (softmax over
the slacks, ascending the expected score at the fitted offsets) and a nearest-neighbour vote;
scored on the pucks of key 8 by the flown return at the nearest grid offset, over the
teacher's (slack 0.25, offset 0).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

import gdqn_jax
from gdqn_jax.agents import learned_aim as la
from gdqn_jax.oracle.results import entries, shipped_oracle
from gdqn_jax.teachers import aimed

SLACKS = (0.25, 0.0, 0.1, 0.5)  # the teacher's first
BONUS = 100.0  # the striker's teacher: aim_goal_bonus=100, per-mode search


def fly(pucks, slack, params):
    """(returns, goals) [N, K] of the slack's teacher flying its own aim turned by each of the
    refinement's offsets, and its aims [N]."""
    aimed.RUNUP_SLACK = slack  # read when the bodies below are traced
    offsets = jnp.asarray(la.REFINE_OFFSETS)
    theta = jax.jit(jax.vmap(lambda p: aimed.aim.__wrapped__(p, params, BONUS, "modes")))(pucks)

    def one(puck, th):
        def body(c):
            state, _, ret, _ = c
            ix, iy, _ = aimed.aimed_accel_levels.__wrapped__(state, params, 0.0, th)
            accel = aimed.grid_levels(params)[jnp.stack([ix, iy])]
            state, r, term, trunc, info = la.transition(state, accel, params)
            return state, term | trunc, ret + r, info["goal"]

        init = (la.state_at(params, puck), jnp.bool_(False), jnp.float32(0), jnp.bool_(False))
        _, _, ret, goal = jax.lax.while_loop(lambda c: ~c[1], body, init)
        return ret, goal

    run = jax.jit(lambda ps, ts: jax.lax.map(
        lambda a: jax.vmap(lambda o: one(a[0], a[1] + o))(offsets), (ps, ts), batch_size=16))
    ret, goal = run(pucks, theta)
    aimed.RUNUP_SLACK = SLACKS[0]
    return np.asarray(ret), np.asarray(goal), np.asarray(theta)


def _window(r, w=1):
    return np.asarray(la.window_min(jnp.asarray(r), w))


def layouts(args, params):
    data = entries(shipped_oracle("paper", "validation"))
    xy = jnp.asarray([e["puck_xy"] for e in data.values()], jnp.float32)
    oracle = np.mean([e["best_return"] for e in data.values()])
    ret = np.stack([fly(xy, s, params)[0] for s in SLACKS])  # [S, L, K]
    centre, rows = ret.shape[2] // 2, np.arange(ret.shape[1])
    for s, r in zip(SLACKS, ret, strict=True):
        pick = _window(r).argmax(1)
        print(f"slack {s}: teacher {r[:, centre].mean() / oracle:.4f}, best offset by its worst "
              f"within +-0.1 deg {r[rows, pick].mean() / oracle:.4f}")
    print(f"best slack per layout at offset 0: {ret[:, :, centre].max(0).mean() / oracle:.4f}")
    flat = ret.transpose(1, 0, 2).reshape(len(rows), -1)
    pick = _window(ret).transpose(1, 0, 2).reshape(len(rows), -1).argmax(1)
    print(f"best (slack, offset) by its worst within +-0.1 deg: "
          f"{flat[rows, pick].mean() / oracle:.4f}")


def fly_set(args, params):
    pucks = la.spawn_pucks(jax.random.key(args.seed), args.pucks, params)
    out = {"pucks": np.asarray(pucks)}
    for s in SLACKS:
        out[f"ret{s}"], out[f"goal{s}"], _ = fly(pucks, s, params)
        print(f"key {args.seed}, slack {s}: teacher {out[f'ret{s}'][:, 12].mean():.2f}", flush=True)
    np.savez(args.dir / f"slack-pucks-{args.seed}.npz", **out)


class Chooser(nn.Module):
    @nn.compact
    def __call__(self, x):
        for size in la.AIM_HIDDEN:
            x = nn.relu(nn.Dense(size)(x))
        return nn.Dense(len(SLACKS))(x)


def fit(args, params):
    a, b = (np.load(args.dir / f"slack-pucks-{k}.npz") for k in (7, 8))
    ra, rb = (np.stack([d[f"ret{s}"] for s in SLACKS]) for d in (a, b))  # [S, N, K]
    ga, gb = (np.stack([d[f"goal{s}"] for s in SLACKS]) for d in (a, b))
    xa, xb = (la.scaled_pucks(jnp.asarray(d["pucks"]), params) for d in (a, b))
    n, offsets = len(xa), jnp.asarray(la.REFINE_OFFSETS)
    rows, teacher = np.arange(n), rb[0, :, 12].mean()
    net = la.OffsetNet()
    grid = lambda o: np.asarray(jnp.clip(jnp.round((o - offsets[0]) / (offsets[1] - offsets[0])),
                                         0, len(offsets) - 1)).astype(int)
    values, kb = [], []
    for i, s in enumerate(SLACKS):
        score = jnp.asarray(_window(ra[i] + BONUS * ga[i], la.REFINE_WINDOW))

        def loss(w, j, score=score):
            return -jnp.mean(la.interpolated_return(score[j], net.apply({"params": w}, xa[j]),
                                                    offsets))

        w = jax.jit(lambda k, w, loss=loss: la.adam_fit(k, w, loss, la.REFINE_STEPS, n))(
            jax.random.key(100 + i), net.init(jax.random.key(i), xa[:1])["params"])
        values.append(la.interpolated_return(score, net.apply({"params": w}, xa), offsets))
        kb.append(grid(net.apply({"params": w}, xb)))
        print(f"slack {s}: teacher {rb[i, :, 12].mean() / teacher:.4f}, its offset network "
              f"held out {rb[i, rows, kb[i]].mean() / teacher:.4f}")
    values, kb = np.stack(values, 1), np.stack(kb)  # [N, S], [S, N]

    def scored(pick):
        return rb[pick, rows, kb[pick, rows]].mean() / teacher

    best = np.max(np.stack([rb[i, rows, kb[i]] for i in range(len(SLACKS))]), 0)
    print(f"the best slack per puck at its fitted offset (a ceiling): {best.mean() / teacher:.4f}")
    chooser = Chooser()
    v = jnp.asarray(values)

    def closs(w, j):
        return -jnp.mean(jnp.sum(jax.nn.softmax(chooser.apply({"params": w}, xa[j])) * v[j], -1))

    w = jax.jit(lambda k, w: la.adam_fit(k, w, closs, la.REFINE_STEPS, n))(
        jax.random.key(10), chooser.init(jax.random.key(9), xa[:1])["params"])
    pick = np.asarray(jnp.argmax(chooser.apply({"params": w}, xb), -1))
    print(f"chooser: {scored(pick):.4f}, picks {np.bincount(pick, minlength=len(SLACKS))}")
    xa_, xb_ = np.asarray(xa), np.asarray(xb)
    near = np.argsort(((xb_[:, None] - xa_[None]) ** 2).sum(-1), 1)
    for k in (1, 16, 64):
        pick = values[near[:, :k]].mean(1).argmax(1)
        print(f"nearest-neighbour vote, k = {k}: {scored(pick):.4f}, "
              f"picks {np.bincount(pick, minlength=len(SLACKS))}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("part", choices=["layouts", "fly", "fit"])
    ap.add_argument("seed", nargs="?", type=int, default=7)
    ap.add_argument("--pucks", type=int, default=4096)
    ap.add_argument("--dir", type=Path, default=Path("runs/runup-slack"))
    args = ap.parse_args(argv)
    args.dir.mkdir(parents=True, exist_ok=True)
    params = gdqn_jax.make()[1]
    {"layouts": layouts, "fly": fly_set, "fit": fit}[args.part](args, params)


if __name__ == "__main__":
    main()
