"""Robustness curves: a striker's return over the oracle's as one perturbation of the world grows.

Each curve fixes every perturbation but one at the nominal model and sets that one to a size:
the motor gain, the command delay, the sd of the noise on the observed puck position, and the
puck's initial speed (any heading). Each point scores `num` evaluation episodes (the trainer's
evaluation layouts, drawn from `EVAL_SEED` as the task files are) and divides the mean return by
the mean of the oracle's best returns on the same episodes; the oracle knows the world (an
open-loop plan of the true dynamics), so noise does not move its search: the noise points
share the nominal oracle's. Each episode's oracle is the better of that search and the
teachers' own episodes (`teachers_best`), so no teacher is above it.

    python -m gdqn_jax.robustness --num 16 --out results/robustness.json \\
        --policy aimed --policy intercept --policy runs/train --figure docs/robustness.png

The oracle's plans are cached in the output file (keyed by perturbation and size), so that a
new policy is scored without searching again (`--oracle FILE` reads them from an earlier run).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from gdqn_jax.env.params import make_params
from gdqn_jax.env.rollout import rollout
from gdqn_jax.env.state import sample_state, state_at, state_from_obs
from gdqn_jax.env.strike import StrikeEnv
from gdqn_jax.env.tasks import task_params
from gdqn_jax.files import atomic_write_text
from gdqn_jax.oracle.episodes import (
    TASK_SEARCH,
    TEACHER_GOAL_BONUS,
    episode_arrays,
    scored_teachers,
    shipped_episodes,
    split_keys,
)
from gdqn_jax.oracle.planner import make_planner
from gdqn_jax.oracle.results import layout_arrays, shipped_oracle
from gdqn_jax.policy import load_policy
from gdqn_jax.teachers.aimed import aimed_teacher_action

TEACHERS = ("aimed", "intercept", "privileged")  # the teachers a --policy names

# Each perturbation: the EnvParams range it pins, and the sizes of its curve (the nominal first).
PERTURBATIONS: dict[str, tuple[str, tuple[float, ...]]] = {
    "gain": ("gain", (1.0, 0.8, 0.9, 1.1, 1.2)),
    "delay": ("delay", (0, 1, 2)),
    "pos_noise": ("pos_noise", (0.0, 0.05, 0.1, 0.2, 0.3)),
    "puck_speed": ("puck_speed", (0.0, 0.5, 1.0, 2.0, 3.0)),
}
ORACLE_SEED = 13


def perturbed_params(name: str, size, preset: str = "paper"):
    field, _ = PERTURBATIONS[name]
    return make_params(preset, **{f"{field}_lo": size, f"{field}_hi": size})


def episodes(name: str, size, num: int, preset: str = "paper"):
    """The `num` evaluation episodes of one point: (params, starts [num])."""
    params = perturbed_params(name, size, preset)
    keys = split_keys("eval", num)  # the task files' keys
    return params, jax.vmap(sample_state, in_axes=(0, None))(keys, params)


def teacher_policies(params) -> dict[str, tuple[Callable, bool]]:
    """{teacher: (policy, on_state)}: the aimed teacher and `episodes.scored_teachers`. Each
    plans with `params`'s model fields, which the perturbed worlds leave at the nominal values;
    the privileged one reads the true state, world included."""
    return {"aimed": (lambda obs: aimed_teacher_action(state_from_obs(obs), params,
                                                       TEACHER_GOAL_BONUS), False),
            **scored_teachers(params)}


_PLAYERS: dict = {}


def _player(spec: str, preset: str, horizon: int):
    """One jitted program per policy, its params traced: every point of every curve reuses it
    (a teacher's policy is built inside the trace from the traced model)."""
    key = (spec, preset, horizon)
    if key not in _PLAYERS:
        make, history, on_state = _policy_maker(spec)
        # a run's policy may read the history of its observations (StrikeEnv(history=True))
        env = StrikeEnv(preset, history=history)

        def run(params, xy, vel, world):
            policy = make(params)
            return jax.vmap(lambda x, v, w: rollout(env, params, x, policy, horizon, puck_vel=v,
                                                    world=w, on_state=on_state))(xy, vel, world)

        _PLAYERS[key] = jax.jit(run)
    return _PLAYERS[key]


def play(spec: str, params, puck_xy, puck_vel, world, preset: str = "paper"):
    """(returns, goals) of the policy `spec` from each episode start in its own world."""
    run = _player(spec, preset, int(params.max_steps_in_episode))
    out = run(jax.tree.map(jnp.asarray, params), puck_xy, puck_vel, world)
    return np.asarray(out.ret), np.asarray(out.goal)


def score(spec: str, params, starts, preset: str = "paper") -> np.ndarray:
    """The returns of the policy `spec` from each start in its own world."""
    return play(spec, params, starts.puck_pos, starts.puck_vel, starts.world, preset)[0]


def task_table(policies: Sequence[str], split: str = "eval", preset: str = "paper",
               tasks: Sequence[str] = ("strike", "moving", "randomized")) -> list[dict]:
    """Each policy (and the oracle) on each task's shipped episodes of `split`: its mean return,
    that over the oracle's, and its goal rate. The stationary task's episodes are the shipped
    stationary oracle file's layouts (the puck at rest, the nominal world)."""
    rows = []
    for task in tasks:
        params = task_params(task, preset)
        if task == "strike":
            data = shipped_oracle(preset, split)
            xy, best = layout_arrays(data)
            n = len(best)
            starts = jax.vmap(state_at, in_axes=(None, 0))(params, jnp.asarray(xy))
            vel, world = starts.puck_vel, starts.world
            goals = np.array([e["goal"] for e in data["layouts"]])
        else:
            data = shipped_episodes(preset, task, split)
            xy, vel, world = episode_arrays(data)
            best = np.array([e["best_return"] for e in data["episodes"]])
            goals = np.array([e["goal"] for e in data["episodes"]])
            n = len(best)
        rows.append({"task": task, "policy": "oracle", "episodes": n,
                     "return": float(best.mean()), "ratio": 1.0, "goal_rate": float(goals.mean())})
        for spec in policies:
            ret, goal = play(spec, params, jnp.asarray(xy), vel, world, preset)
            rows.append({"task": task, "policy": label(spec), "episodes": n,
                         "return": float(ret.mean()),
                         "ratio": float(ret.mean() / best.mean()),
                         "goal_rate": float(goal.mean())})
    return rows


def table_markdown(rows: list[dict]) -> str:
    """The task table as markdown: one row per (task, policy)."""
    lines = ["| task | striker | episodes | return | / oracle | goals |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['task']} | {r['policy']} | {r['episodes']} | {r['return']:.1f} | "
                     f"{r['ratio']:.3f} | {r['goal_rate']:.2f} |")
    return "\n".join(lines)


def oracle_returns(name: str, size, num: int, preset: str = "paper") -> list[float]:
    """The oracle's best return on each episode of a point (the nominal world's for noise)."""
    if name == "pos_noise":
        name, size = "gain", 1.0
    params, starts = episodes(name, size, num, preset)
    planner = make_planner(StrikeEnv(preset), params, TASK_SEARCH)
    keys = jax.random.split(jax.random.key(ORACLE_SEED), num)
    out = planner.plan_episodes(keys, params, starts.puck_pos, starts.puck_vel, starts.world)
    return [float(x) for x in np.asarray(out.best_return)]


def teachers_best(params, starts, preset: str = "paper") -> np.ndarray:
    """Per episode, the better return of the intercepting teacher (from what it sees) and the
    privileged one (told the world): both closed-loop episodes are open-loop plans of the
    deterministic env, so the oracle of a point takes them as candidates."""
    return np.maximum(score("privileged", params, starts, preset),
                      score("intercept", params, starts, preset))


def label(spec: str) -> str:
    """A policy's name in tables and figures: LABEL of LABEL=RUN, else the spec itself."""
    return spec.split("=", 1)[0] if "=" in spec else spec


def _bare(spec: str) -> str:
    """RUN of LABEL=RUN, else the spec itself."""
    return spec.split("=", 1)[1] if "=" in spec else spec


def _policy_maker(spec: str) -> tuple[Callable, bool, bool]:
    """(make, history, on_state): `make(params)` is the policy of a teacher of
    `teacher_policies` or the greedy policy of a run folder (RUN or LABEL=RUN; it ignores the
    params), `history` whether it reads the observation's history (a run trained with
    task.history), `on_state` whether it reads the true state (the privileged teacher). A run
    folder is loaded once."""
    spec = _bare(spec)
    if spec in TEACHERS:
        on_state = spec == "privileged"
        return (lambda params: teacher_policies(params)[spec][0]), False, on_state
    policy = load_policy(spec)
    act = policy.act
    return (lambda params: act), bool(getattr(policy.env, "history", False)), False


def curves(policies: Sequence[str], num: int, preset: str = "paper", oracle: dict | None = None,
           progress: bool = True) -> dict:
    """Every point of every curve: the oracle's returns (searched or read from `oracle`) and each
    policy's mean return and its ratio to the oracle's mean."""
    oracle = {} if oracle is None else dict(oracle)
    points = []
    t0 = time.time()
    for name, (_, sizes) in PERTURBATIONS.items():
        for size in sizes:
            key = f"{name}={size}"
            if key not in oracle or len(oracle[key]) < num:
                oracle[key] = oracle_returns(name, size, num, preset)
            params, starts = episodes(name, size, num, preset)
            # the oracle is never below the teachers' plans (each a plan of the episode)
            best = float(np.mean(np.maximum(np.asarray(oracle[key][:num]),
                                            teachers_best(params, starts, preset))))
            row = {"perturbation": name, "size": size, "oracle": best, "policies": {}}
            for spec in policies:
                ret = score(spec, params, starts, preset)
                row["policies"][label(spec)] = {"return": float(ret.mean()),
                                         "ratio": float(ret.mean() / best)}
            points.append(row)
            if progress:
                ratios = ", ".join(f"{s} {r['ratio']:.3f}" for s, r in row["policies"].items())
                print(f"{key}: oracle {best:.1f}; {ratios} ({time.time() - t0:.0f} s)",
                      file=sys.stderr, flush=True)
    return {"preset": preset, "num": num, "search": dataclasses.asdict(TASK_SEARCH),
            "points": points, "oracle": oracle}


def plot(data: dict, path) -> Path:
    """One panel per perturbation: each policy's return over the oracle's against its size."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(PERTURBATIONS)
    fig, axes = plt.subplots(1, len(names), figsize=(3.2 * len(names), 3.0), sharey=True)
    labels = {"pos_noise": "position noise sd", "puck_speed": "puck speed",
              "gain": "motor gain", "delay": "command delay (steps)"}
    for ax, name in zip(axes, names, strict=True):
        rows = sorted((p for p in data["points"] if p["perturbation"] == name),
                      key=lambda p: p["size"])
        for spec in rows[0]["policies"]:
            ax.plot([p["size"] for p in rows], [p["policies"][spec]["ratio"] for p in rows],
                    marker="o", label=spec)
        ax.set_xlabel(labels[name])
        ax.axhline(1.0, color="0.7", lw=0.8)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("return / oracle's")
    axes[0].legend(fontsize=8)
    fig.suptitle(f"{data['num']} evaluation episodes per point ({data['preset']} preset)",
                 fontsize=9)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m gdqn_jax.robustness",
                                description=__doc__.splitlines()[0])
    p.add_argument("--num", type=int, default=16, help="evaluation episodes per point")
    p.add_argument("--policy", action="append", default=[],
                   help="aimed, intercept (the nominal-model teachers), privileged (the "
                        "intercepting teacher told the world), or a run folder (RUN or "
                        "LABEL=RUN)")
    p.add_argument("--oracle", default=None, help="a robustness JSON whose oracle plans to reuse")
    p.add_argument("--out", required=True, help="the JSON of every point (or of the table)")
    p.add_argument("--figure", default=None, help="the PNG of the curves")
    p.add_argument("--table", choices=["eval", "validation"], default=None,
                   help="instead of the curves: each policy on every task's shipped episodes")
    args = p.parse_args(argv)
    if args.num < 1:
        p.error(f"--num {args.num}: must be at least 1")
    if not args.policy:
        p.error("--policy: give at least one (aimed, intercept, privileged or a run folder)")
    if args.table:
        rows = task_table(args.policy, args.table)
        atomic_write_text(args.out, json.dumps(rows, indent=1) + "\n")
        print(table_markdown(rows))
        return 0
    oracle = json.loads(Path(args.oracle).read_text())["oracle"] if args.oracle else None
    data = curves(args.policy, args.num, oracle=oracle)
    atomic_write_text(args.out, json.dumps(data, indent=1) + "\n")
    if args.figure:
        print(f"figure: {plot(data, args.figure)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
