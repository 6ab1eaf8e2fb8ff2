"""The oracle of the task family: the best open-loop plan for each episode of a moving-puck or
randomized task, searched with the episode's true world, and its shipped files.

An episode is a layout, the puck's initial velocity and a drawn world (gain, restitution,
delay, noise: `env.state.World`). They are drawn as the trainer's evaluation layouts are, from
`EVAL_SEED` and `VALIDATION_SEED` (the same keys, so a task's episodes start from the stationary
sets' layouts): `task_episodes(task, preset, split, num)`. The oracle knows the world, so an
open-loop plan is as good as any policy there (the observation noise does not touch the env's
state); it is the ruler of every figure of the task family (docs/tasks.md).

    python -m gdqn_jax.oracle.episodes --task moving --split validation --num 64 \\
        --out gdqn_jax/oracle/data/tasks/paper_moving_validation.json

A file's episodes carry their draw, so `check_draws` can recompute them and `replay` can score
each plan again: the tests do both.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from gdqn_jax.env.params import MAX_DELAY
from gdqn_jax.env.rollout import NO_OP, live_actions, rollout, rollout_plan
from gdqn_jax.env.state import World, sample_state, state_from_obs
from gdqn_jax.env.strike import StrikeEnv
from gdqn_jax.env.tasks import TASKS, task_params
from gdqn_jax.files import atomic_write_text
from gdqn_jax.oracle.planner import OracleConfig, make_planner
from gdqn_jax.teachers.intercept import intercept_teacher_action
from gdqn_jax.teachers.privileged import privileged_action

FORMAT = 1
EVAL_SEED = 2024  # the trainer's evaluation layouts (evaluate.make_eval_set's default)
VALIDATION_SEED = 2025  # the validation layouts (oracle.results.VALIDATION_SEED)
SPLIT_SEEDS = {"eval": EVAL_SEED, "validation": VALIDATION_SEED}
DRAWS = 256  # each split's keys: split(key(seed), DRAWS), the first `num` of them
PLANNER_SEED = 11
# The search of the shipped task files: a third of the default's restarts and two thirds of
# its rounds (2/9 of its env steps per episode), so that four files of 64 plan in under an
# hour on one core. The per-episode gap to the default search is measured in docs/tasks.md.
TASK_SEARCH = OracleConfig(restarts=3, profile_iterations=20, polish=40)
WORLD_FIELDS = ("gain", "restitution", "delay", "pos_noise", "vel_noise", "seed")
TEACHER_GOAL_BONUS = 100.0  # the teachers as the tables score them (and robustness.py)


def split_keys(split: str, num: int):
    """The first `num` episode keys of a split: split(key(seed), DRAWS)[:num], as the trainer's
    evaluation and validation layouts are drawn (so a task's episodes start from them)."""
    if split not in SPLIT_SEEDS:
        raise ValueError(f"split {split!r}: choose one of {sorted(SPLIT_SEEDS)}")
    return jax.random.split(jax.random.key(SPLIT_SEEDS[split]), DRAWS)[:num]


def take_rows(tree, index):
    """The rows `index` (an int or a slice) of every leaf of a batched pytree."""
    return jax.tree.map(lambda x: x[index], tree)


def data_path(preset: str, task: str, split: str) -> Path:
    return Path(__file__).resolve().parent / "data" / "tasks" / f"{preset}_{task}_{split}.json"


def task_episodes(task: str, preset: str, split: str, num: int):
    """The first `num` episodes of a split: (names, starts), starts an EnvState batch [num] (the
    layout, the puck's velocity and the world of each, at time 0)."""
    if not isinstance(num, int) or not 1 <= num <= DRAWS:
        raise ValueError(f"num = {num!r}: must be an integer in [1, {DRAWS}]")
    params = task_params(task, preset)
    keys = split_keys(split, num)
    starts = jax.vmap(sample_state, in_axes=(0, None))(keys, params)
    prefix = "eval" if split == "eval" else "val"
    return [f"{prefix}_{i:03d}" for i in range(num)], starts


def world_of(entry: dict) -> World:
    """The World of one file entry (its queue empty, as at reset)."""
    w = entry["world"]
    return World(
        gain=jnp.float32(w["gain"]), restitution=jnp.float32(w["restitution"]),
        delay=jnp.int32(w["delay"]), pos_noise=jnp.float32(w["pos_noise"]),
        vel_noise=jnp.float32(w["vel_noise"]), seed=jnp.uint32(w["seed"]),
        queue=jnp.zeros((MAX_DELAY, 2), jnp.float32), prev_vel=jnp.zeros(2, jnp.float32),
    )


def episode_draw(name, start) -> dict:
    """One episode's draw as a file holds it: its name, layout, velocity and world."""
    w = start.world
    return {
        "name": name,
        "puck_xy": [float(x) for x in np.asarray(start.puck_pos)],
        "puck_vel": [float(x) for x in np.asarray(start.puck_vel)],
        "world": {"gain": float(w.gain), "restitution": float(w.restitution),
                  "delay": int(w.delay), "pos_noise": float(w.pos_noise),
                  "vel_noise": float(w.vel_noise), "seed": int(w.seed)},
    }


def episode_entry(name, start, plan_i) -> dict:
    """One episode of a file: its draw and the oracle's plan (`plan_i`: one OraclePlan row)."""
    return {
        **episode_draw(name, start),
        "best_return": float(plan_i["best_return"]),
        "actions": [int(a) for a in np.asarray(plan_i["actions"])[: int(plan_i["steps"])]],
        "steps": int(plan_i["steps"]),
        "goal": bool(plan_i["goal"]),
        "strike": bool(plan_i["strike"]),
        "teacher_return": float(plan_i["teacher_return"]),
    }


def plan_task_episodes(task: str, preset: str, split: str, num: int,
                       config: OracleConfig = TASK_SEARCH, per_call: int = 8,
                       progress: bool = True) -> dict:
    """The oracle file of a split's first `num` episodes (a dict, as written to JSON)."""
    params = task_params(task, preset)
    env = StrikeEnv(preset, task)
    names, starts = task_episodes(task, preset, split, num)
    planner = make_planner(env, params, config)
    keys = jax.random.split(jax.random.key(PLANNER_SEED), num)
    entries, t0 = [], time.time()
    for lo in range(0, num, per_call):
        hi = min(lo + per_call, num)
        part = take_rows(starts, slice(lo, hi))
        out = planner.plan_episodes(keys[lo:hi], params, part.puck_pos, part.puck_vel,
                                    part.world)
        out = jax.device_get(out)
        for i in range(hi - lo):
            plan_i = {k: getattr(out, k)[i] for k in ("best_return", "actions", "steps", "goal",
                                                      "strike", "teacher_return")}
            entries.append(episode_entry(names[lo + i], take_rows(part, i), plan_i))
        if progress:
            print(f"{task} {split}: {hi}/{num} episodes planned, {time.time() - t0:.0f} s",
                  file=sys.stderr, flush=True)
    returns = np.array([e["best_return"] for e in entries])
    return {
        "format": FORMAT, "preset": preset, "task": task, "split": split,
        "settings": {**{f: getattr(config, f) for f in ("samples", "elites", "smoothing",
                                                        "profile_iterations", "iterations",
                                                        "polish", "restarts", "teacher_mix")},
                     "planner_seed": PLANNER_SEED, "split_seed": SPLIT_SEEDS[split],
                     "jax": jax.__version__},
        "summary": {"mean_return": float(returns.mean()),
                    "goal_rate": float(np.mean([e["goal"] for e in entries])),
                    "teacher_mean_return": float(np.mean([e["teacher_return"]
                                                          for e in entries]))},
        "timing": {"plan_s": round(time.time() - t0, 1)},
        "episodes": entries,
    }


def read_episodes(path) -> dict:
    """A task oracle file, checked for its format and fields (ValueError naming what is wrong)."""
    data = json.loads(Path(path).read_text())
    if data.get("format") != FORMAT or "episodes" not in data:
        raise ValueError(f"{path}: not a task oracle file (format {FORMAT} with episodes)")
    for e in data["episodes"]:
        missing = {"name", "puck_xy", "puck_vel", "world", "best_return", "actions"} - set(e)
        if missing:
            raise ValueError(f"{path}: episode {e.get('name')!r} lacks {sorted(missing)}")
    return data


def shipped_episodes(preset: str, task: str, split: str) -> dict | None:
    path = data_path(preset, task, split)
    return read_episodes(path) if path.is_file() else None


def episode_arrays(data: dict):
    """(puck_xy [L, 2], puck_vel [L, 2], world: World [L]) of a file's episodes."""
    eps = data["episodes"]
    worlds = [world_of(e) for e in eps]
    world = jax.tree.map(lambda *xs: jnp.stack(xs), *worlds)
    return (jnp.asarray([e["puck_xy"] for e in eps], jnp.float32),
            jnp.asarray([e["puck_vel"] for e in eps], jnp.float32), world)


def _replay_outcomes(data: dict) -> list[tuple]:
    """(return, goal, strike, steps) of each episode's plan replayed in its world."""
    params = task_params(data["task"], data["preset"])
    env = StrikeEnv(data["preset"], data["task"])
    horizon = int(params.max_steps_in_episode)
    xy, vel, world = episode_arrays(data)
    plans = np.full((len(data["episodes"]), horizon), NO_OP, np.int32)
    for i, e in enumerate(data["episodes"]):
        plans[i, : len(e["actions"])] = e["actions"][:horizon]
    run = jax.jit(jax.vmap(lambda x, v, w, p: rollout_plan(env, params, x, p, puck_vel=v,
                                                           world=w)))
    out = jax.device_get(run(xy, vel, world, jnp.asarray(plans)))
    return list(zip(np.asarray(out.ret), np.asarray(out.goal), np.asarray(out.strike),
                    np.asarray(out.steps), strict=True))


def replay(data: dict) -> np.ndarray:
    """Each episode's plan replayed in its world: the returns (float32), to compare with the
    file's best_return."""
    return np.array([o[0] for o in _replay_outcomes(data)], np.float32)


def check_draws(data: dict) -> list[str]:
    """The names of a file's episodes whose layout, velocity or world is not the split's draw."""
    names, starts = task_episodes(data["task"], data["preset"], data["split"],
                                  len(data["episodes"]))
    bad = []
    for i, e in enumerate(data["episodes"]):
        want = episode_draw(names[i], take_rows(starts, i))
        if any(want[k] != e[k] for k in want):
            bad.append(e["name"])
    return bad


def keep_better(new: dict, old: dict) -> dict:
    """`new` with each episode's entry taken from `old` where old's plan returns more (the same
    split's draws, checked by name and draw): a re-plan never makes a shipped file worse. The
    summary is recomputed, and `settings["kept"]` counts the episodes kept from old."""
    if [e["name"] for e in new["episodes"]] != [e["name"] for e in old["episodes"]]:
        raise ValueError("keep_better: the two files hold different episodes")
    keys = ("name", "puck_xy", "puck_vel", "world")
    entries, kept = [], 0
    for a, b in zip(new["episodes"], old["episodes"], strict=True):
        if {k: a[k] for k in keys} != {k: b[k] for k in keys}:
            raise ValueError(f"keep_better: episode {a['name']}: the files' draws differ")
        better = b["best_return"] > a["best_return"]
        kept += int(better)
        entries.append(b if better else a)
    returns = np.array([e["best_return"] for e in entries])
    summary = {"mean_return": float(returns.mean()),
               "goal_rate": float(np.mean([e["goal"] for e in entries])),
               "teacher_mean_return": new["summary"]["teacher_mean_return"]}
    return {**new, "settings": {**new["settings"], "kept": kept}, "summary": summary,
            "episodes": entries}


def scored_teachers(params) -> dict[str, tuple[Callable, bool]]:
    """{teacher: (policy, on_state)}: the teachers set against the oracle, at
    TEACHER_GOAL_BONUS. The intercepting teacher plans from the observation; the privileged one
    reads the true state (on_state: played with `rollout(on_state=True)`)."""
    return {
        "intercept": (lambda o: intercept_teacher_action(state_from_obs(o), params,
                                                         TEACHER_GOAL_BONUS), False),
        "privileged": (lambda s: privileged_action(s, params, TEACHER_GOAL_BONUS), True),
    }


def teacher_plans(data: dict) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """{teacher: (actions [L, H], returns [L])}: the intercepting teacher (from what it sees)
    and the privileged one (told the world) played on each of a file's episodes, their
    closed-loop actions as open-loop plans (the env is deterministic, noise included)."""
    params = task_params(data["task"], data["preset"])
    env = StrikeEnv(data["preset"], data["task"])
    xy, vel, world = episode_arrays(data)
    out = {}
    for name, (policy, on_state) in scored_teachers(params).items():
        run = jax.jit(jax.vmap(lambda x, v, w, pol=policy, st=on_state: rollout(
            env, params, x, pol, record=True, puck_vel=v, world=w, on_state=st)))
        r = run(xy, vel, world)
        out[name] = (np.asarray(jax.vmap(lambda o: live_actions(o, NO_OP))(r)),
                     np.asarray(r.ret))
    return out


def keep_teachers(data: dict) -> dict:
    """`data` with each episode's plan replaced by a teacher's (`teacher_plans`) where the
    teacher's episode returns more: the oracle is then never below a teacher that is scored
    against it. `settings["teacher_kept"]` counts the episodes replaced."""
    entries = [dict(e) for e in data["episodes"]]
    kept = 0
    for actions, returns in teacher_plans(data).values():
        for i, e in enumerate(entries):
            if returns[i] > e["best_return"]:
                e.update(best_return=float(returns[i]), actions=[int(a) for a in actions[i]])
                kept += 1
    # the goal and strike flags of a replaced plan, from its replay
    outcome = _replay_outcomes({**data, "episodes": entries})
    for e, (_, goal, strike, steps) in zip(entries, outcome, strict=True):
        e.update(goal=bool(goal), strike=bool(strike), steps=int(steps),
                 actions=e["actions"][:int(steps)])
    returns = np.array([e["best_return"] for e in entries])
    summary = {**data["summary"], "mean_return": float(returns.mean()),
               "goal_rate": float(np.mean([e["goal"] for e in entries]))}
    return {**data, "settings": {**data["settings"], "teacher_kept": kept}, "summary": summary,
            "episodes": entries}


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m gdqn_jax.oracle.episodes",
                                description="plan a task's validation or evaluation episodes")
    p.add_argument("--task", required=True, choices=sorted(set(TASKS) - {"strike"}))
    p.add_argument("--preset", default="paper", choices=["paper", "si"])
    p.add_argument("--split", required=True, choices=sorted(SPLIT_SEEDS))
    p.add_argument("--num", type=int, default=64)
    p.add_argument("--out", default=None, help="default: the shipped file's path")
    p.add_argument("--teachers-only", action="store_true",
                   help="no search: read the shipped file and keep the teachers' plans where "
                        "they return more (what every search does last)")
    p.add_argument("--keep-better", default=None, metavar="FILE",
                   help="an oracle file of the same episodes: keep its plan wherever it "
                        "returns more than the new search's (a re-plan never gets worse)")
    args = p.parse_args(argv)
    if not 1 <= args.num <= DRAWS:
        p.error(f"--num {args.num}: must lie in [1, {DRAWS}]")
    out = Path(args.out) if args.out else data_path(args.preset, args.task, args.split)
    if args.teachers_only:
        data = keep_teachers(read_episodes(data_path(args.preset, args.task, args.split)))
        atomic_write_text(out, json.dumps(data, indent=1) + "\n")
        print(f"{out}: {data['settings']['teacher_kept']} plans taken from the teachers, "
              f"oracle mean return {data['summary']['mean_return']:.1f}")
        return 0
    previous = None
    if args.keep_better:
        try:
            previous = read_episodes(args.keep_better)
        except (OSError, ValueError) as err:
            p.error(f"--keep-better {args.keep_better}: {err}")
        if len(previous["episodes"]) != args.num:
            p.error(f"--keep-better {args.keep_better}: it holds "
                    f"{len(previous['episodes'])} episodes, not --num {args.num}")
    data = plan_task_episodes(args.task, args.preset, args.split, args.num)
    if previous is not None:
        try:
            data = keep_better(data, previous)
        except ValueError as err:
            p.error(f"--keep-better {args.keep_better}: {err}")
    data = keep_teachers(data)
    atomic_write_text(out, json.dumps(data, indent=1) + "\n")
    s = data["summary"]
    print(f"{out}: {args.num} episodes, oracle mean return {s['mean_return']:.1f} "
          f"(goals {s['goal_rate']:.2f}), teacher {s['teacher_mean_return']:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
