"""What the experiment drivers share: the study's layout sets and their rulers, the one scorer
(a policy played greedily on layout sets), the one run-folder loader, and the teachers as
policies of an observation. Tables are written by the package's writer
(`gdqn_jax.reproduce.markdown` / `records`), never here.

The drivers (study.py, skills.py, perf.py, reproduce.py) import this module from beside them:
`python experiments/<driver>.py` puts experiments/ on sys.path.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import gdqn_jax
from gdqn_jax import runs
from gdqn_jax.agents import learned_aim as la
from gdqn_jax.env.params import FIXED_NAMES, fixed_layouts
from gdqn_jax.env.rollout import rollout
from gdqn_jax.env.state import state_from_obs
from gdqn_jax.oracle.results import (
    eval_layouts,
    layout_arrays,
    shipped_oracle,
    summary,
    validation_layouts,
)
from gdqn_jax.reproduce import markdown, records  # noqa: F401  (the drivers' table writer)
from gdqn_jax.teachers import aimed

TEACHER_BONUS = 100.0  # the striker's aimed teacher (aim_goal_bonus=100)
BEYOND_SEED = 2026  # neither the evaluation's (2024) nor the validation's (2025)
FIXED = tuple(FIXED_NAMES)  # left, middle, right
_KIND = {"validation": "validation", "evaluation": "eval", "eval": "eval", "fixed": "fixed"}


# ----------------------------------------------------------------------------------------------
# the layout sets and their rulers


def oracle_layouts(split: str) -> tuple[jnp.ndarray, np.ndarray]:
    """(puck_xy [K, 2] float32, best_return [K]) of the shipped paper oracle of `split`
    (validation, evaluation or eval, fixed): the layouts it planned, in its file's order."""
    xy, best = layout_arrays(shipped_oracle("paper", _KIND[split]))
    return jnp.asarray(xy), best


def layout_sets(params) -> dict[str, np.ndarray]:
    """The learning study's sets: the first 64 validation layouts (settings are chosen on them),
    the first 64 evaluation layouts (results are reported on them), 256 layouts beyond both
    (seed 2026) and the three fixed layouts."""
    def arr(layouts):
        return np.asarray(list(layouts.values()), np.float32)

    fixed = fixed_layouts("paper")
    return {"validation": arr(validation_layouts(params, 64)),
            "evaluation": arr(eval_layouts(params, 64, 256, 2024)),
            "beyond": arr(eval_layouts(params, 256, 256, BEYOND_SEED)),
            "fixed": np.asarray([fixed[n] for n in FIXED], np.float32)}


def set_oracles() -> dict:
    """The rulers of `layout_sets`: the shipped oracle's mean best return on the validation and
    evaluation sets, and its best return per fixed layout."""
    fixed = {e["name"]: e["best_return"] for e in shipped_oracle("paper", "fixed")["layouts"]}
    return {"validation": summary(shipped_oracle("paper", "validation"))["best_return"],
            "evaluation": summary(shipped_oracle("paper", "eval"))["best_return"],
            "fixed": np.asarray([fixed[n] for n in FIXED])}


# ----------------------------------------------------------------------------------------------
# the scorer


def rollouts(env, params, policy, xy, record: bool = False):
    """Greedy episodes of `policy` (obs -> grid action, or an `OnState`) from each layout of
    `xy` [N, 2], one program: the rollout result (ret, goal, strike, steps, trajectory)."""
    return jax.jit(jax.vmap(lambda p: rollout(env, params, p, policy, record=record)))(
        jnp.asarray(xy))


def play_sets(env, params, policy, sets) -> dict[str, dict[str, np.ndarray]]:
    """Every set's returns and goals under `policy`, one program per set."""
    out = {}
    for name, xy in sets.items():
        res = rollouts(env, params, policy, xy)
        out[name] = {"ret": np.asarray(res.ret), "goal": np.asarray(res.goal)}
    return out


def path_agreement(env, params, actor, other, xy):
    """Greedy episodes of `actor` from each layout of `xy`, recorded: (the rollout, [N, T]
    whether `other`'s action in each visited state is the actor's, [N, T] the live steps)."""
    from gdqn_jax.env.state import observation

    out = rollouts(env, params, actor, xy, record=True)
    traj = out.trajectory
    obs = jax.jit(jax.vmap(jax.vmap(observation)))(
        jax.tree.map(lambda x: x[:, :-1], traj.states))
    same = np.asarray(traj.action) == np.asarray(jax.jit(jax.vmap(jax.vmap(other)))(obs))
    return out, same, np.asarray(traj.live)


# ----------------------------------------------------------------------------------------------
# the run-folder loader


def run_config(run) -> dict:
    """A run folder's config.json: {"config": {...}, "seeds": [...], ...}."""
    return runs.read_json(Path(run) / "config.json")


def run_policies(run, seed: int | None = None) -> list[tuple[int, object]]:
    """[(seed, greedy policy of its last checkpoint)] of a run folder: every seed, or `seed`."""
    seeds = run_config(run)["seeds"] if seed is None else [seed]
    return [(s, gdqn_jax.load_policy(run, seed=s)) for s in seeds]


def seed_metrics(run) -> dict[int, list[dict[str, str]]]:
    """seed -> that seed's metrics.csv rows, in order."""
    out: dict[int, list[dict[str, str]]] = {}
    for r in runs.read_csv(Path(run) / "metrics.csv"):
        out.setdefault(int(r["seed"]), []).append(r)
    return dict(sorted(out.items()))


def chunk_seconds(run) -> dict[int, float]:
    """env steps -> the training seconds of the chunk that ended there (timings.csv)."""
    return {int(t["env_steps"]): float(t["chunk_seconds"])
            for t in runs.read_csv(Path(run) / "timings.csv") if t["chunk_seconds"]}


def write_json(path, obj) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(obj, indent=1) + "\n")


# ----------------------------------------------------------------------------------------------
# the teachers


def aimed_teacher(params, goal_bonus: float = TEACHER_BONUS, search: str = "grid",
                  margin: float | None = None, aim_of=None):
    """policy(obs [8]): the aimed teacher; `aim_of(puck [2]) -> theta` flies a given aim (a
    learned one) instead of searching."""
    def act(obs):
        theta = None if aim_of is None else aim_of(obs[jnp.array([4, 6])])
        return aimed.aimed_teacher_action(state_from_obs(obs), params, goal_bonus, theta=theta,
                                          search=search, margin=margin)

    return act


def teacher_aims(pucks, params, margin: float | None = None, goal_bonus: float = TEACHER_BONUS,
                 search: str = "modes"):
    """[N]: the aimed teacher's searched aim for each puck at rest (per-mode search)."""
    return jax.jit(jax.vmap(lambda p: aimed.aim(p, params, goal_bonus, search, margin)))(
        jnp.asarray(pucks))


def fly(pucks, thetas, params) -> tuple[np.ndarray, np.ndarray]:
    """(returns, goals) [N]: the teacher's controller flying each puck's aim through the env."""
    ret, goal = jax.jit(lambda ps, th: jax.lax.map(lambda a: la.flown_episode(*a, params),
                                                   (ps, th), batch_size=16))(
        jnp.asarray(pucks), jnp.asarray(thetas))
    return np.asarray(ret), np.asarray(goal)


def run_driver(doc: str, subcommands: dict, argv=None) -> int:
    """A driver's command line: one subcommand of `subcommands` (name -> (add its arguments,
    run it, help)), its description the driver's docstring `doc`."""
    p = argparse.ArgumentParser(description=doc.splitlines()[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="\n".join(doc.splitlines()[1:]))
    sub = p.add_subparsers(dest="command", required=True, metavar="SUBCOMMAND")
    for name, (add, run, help) in subcommands.items():
        sp = sub.add_parser(name, help=help, description=run.__doc__)
        add(sp)
        sp.set_defaults(cmd=run)
    args = p.parse_args(argv)
    return args.cmd(args) or 0
