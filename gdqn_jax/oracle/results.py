"""Host side of the oracle: plan a named set of layouts, replay and check each plan, write and read
the oracle file, and the `gdqn-jax oracle` command.

The oracle file (JSON):

    {"preset": "paper", "kind": "grid" | "continuous",
     "layouts": [{"name": "left", "puck_xy": [x, y], "best_return": float, "actions": [...],
                  "goal": bool, "strike": bool, "steps": int, "teacher_return": float,
                  "upper_bound": float, "history": [float, ...]}, ...],
     "settings": {...}, "timing": {...}}

`actions` holds the plan trimmed to its episode (grid indices, or [a_x, a_y] accelerations for
the continuous kind); `best_return` is the return of replaying exactly those actions through
`env.step` from `env.reset_at(params, puck_xy)`, summed in float32 in step order.

`read_oracle` is the one reader of such a file (`shipped_oracle` reads the package's own);
`best_returns`, `entries` and `summary` take from its content what a caller needs.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from gdqn_jax.env import goals as goals_lib
from gdqn_jax.env.params import fixed_layouts, make_params
from gdqn_jax.env.rollout import NO_OP, Episode, record_plan, rollout_plan
from gdqn_jax.env.strike import StrikeEnv, sample_layout
from gdqn_jax.files import atomic_write_text
from gdqn_jax.oracle.bound import strike_upper_bound
from gdqn_jax.oracle.planner import OracleConfig, make_planner
from gdqn_jax.teachers import SkillTeacherEnv

FORMAT_VERSION = 1
PRESETS = ("paper", "si")


# An oracle plan replayed on the host: `replay`'s answer (the recorded episode of the env).
Replay = Episode


def replay(params, puck_xy, actions) -> Episode:
    """Play `actions` ([n] grid indices or [n, 2] accelerations) from reset_at until the episode
    ends (or the actions run out): the check behind every reported `best_return`, which is its
    `ret` (the rewards summed in float32 in step order)."""
    try:
        return record_plan(params, puck_xy, actions)
    except ValueError as err:
        raise ValueError(f"replay: {err}") from None


def replay_returns(data: dict, params=None) -> np.ndarray:
    """Every plan of an oracle file's content replayed from its layout, all in one compiled,
    vmapped call (each entry of a goal file under its "target" and the file's
    settings["goal_reward"], `goals.with_goal`): the returns
    [L] (float32 sums in step order), to compare with the file's best_return. params: the
    env's (default: the file's preset's)."""
    params = make_params(data["preset"]) if params is None else params
    layouts = data["layouts"]
    continuous = data.get("kind") == "continuous"
    horizon = int(params.max_steps_in_episode)
    plans = (np.zeros((len(layouts), horizon, 2), np.float32) if continuous
             else np.full((len(layouts), horizon), NO_OP, np.int32))
    for i, e in enumerate(layouts):
        actions = np.asarray(e["actions"], plans.dtype)[:horizon]
        plans[i, :len(actions)] = actions
    xy = jnp.asarray([e["puck_xy"] for e in layouts], jnp.float32)
    env = StrikeEnv(data["preset"])
    if not any("target" in e for e in layouts):
        run = jax.jit(jax.vmap(lambda p, plan: rollout_plan(env, params, p, plan,
                                                            continuous).ret))
        return np.asarray(run(xy, jnp.asarray(plans)))
    targets = jnp.asarray([e["target"] for e in layouts], jnp.float32)
    reward = goals_lib.reward_code(data.get("settings", {}).get("goal_reward", "skill"))
    run = jax.jit(jax.vmap(lambda p, g, plan: rollout_plan(
        env, goals_lib.with_goal(params, g, reward), p, plan, continuous).ret))
    return np.asarray(run(xy, targets, jnp.asarray(plans)))


def random_layouts(params, num: int, seed: int = 0) -> dict[str, tuple[float, float]]:
    """`num` layouts drawn from the spawn box: random_000, random_001, ... (key: fold_in(seed, 1),
    so they do not share randomness with the planner's key(seed))."""
    if not isinstance(num, int) or num < 1:
        raise ValueError(f"num = {num!r}: the number of random layouts must be an integer >= 1")
    keys = jax.random.split(jax.random.fold_in(jax.random.key(seed), 1), num)
    xy = np.asarray(jax.vmap(lambda k: sample_layout(k, params))(keys), np.float64)
    width = max(3, len(str(num - 1)))
    return {f"random_{i:0{width}d}": (float(x), float(y)) for i, (x, y) in enumerate(xy)}


def _as_layouts(layouts) -> dict[str, tuple[float, float]]:
    if isinstance(layouts, Mapping):
        items = list(layouts.items())
    else:
        arr = np.asarray(layouts, np.float64)
        if arr.ndim != 2 or arr.shape[1] != 2:
            raise ValueError(f"layouts: expected a mapping name -> (x, y) or an [L, 2] array, "
                             f"got shape {arr.shape}")
        items = [(f"layout_{i:03d}", tuple(row)) for i, row in enumerate(arr)]
    if not items:
        raise ValueError("layouts: no layouts given")
    out = {}
    for name, xy in items:
        xy = np.asarray(xy, np.float64)
        if xy.shape != (2,) or not np.all(np.isfinite(xy)):
            raise ValueError(f"layout {name!r}: puck_xy must be two finite numbers, got {xy!r}")
        out[str(name)] = (float(xy[0]), float(xy[1]))
    return out


def _check_on_table(layouts, params):
    lo, hi = (np.asarray(b, np.float64) for b in params.puck_box)
    for name, xy in layouts.items():
        if not (np.all(np.asarray(xy) >= lo) and np.all(np.asarray(xy) <= hi)):
            raise ValueError(f"layout {name!r}: puck_xy {list(xy)} is off the table "
                             f"(x in [{lo[0]:g}, {hi[0]:g}], y in [{lo[1]:g}, {hi[1]:g}])")


def eval_layouts(params, num: int, num_eval_layouts: int = 256,
                 eval_seed: int = 2024) -> dict[str, tuple[float, float]]:
    """The first `num` of the trainer's random evaluation layouts (`evaluate.make_eval_set` with
    `num_eval_layouts` and `eval_seed`, the TrainConfig defaults): eval_000, eval_001, ...
    An oracle file of these gives the `optimality_random` column."""
    if not isinstance(num, int) or not 1 <= num <= num_eval_layouts:
        raise ValueError(f"num = {num!r}: must be an integer in [1, {num_eval_layouts}]")
    keys = jax.random.split(jax.random.key(eval_seed), num_eval_layouts)
    xy = np.asarray(jax.vmap(lambda k: sample_layout(k, params))(keys), np.float64)[:num]
    return {f"eval_{i:03d}": (float(x), float(y)) for i, (x, y) in enumerate(xy)}


# The validation set: layouts drawn as the evaluation's are, from another seed, so that a study can
# choose its settings on them and report on the evaluation layouts it never looked at.
VALIDATION_SEED = 2025


def validation_layouts(params, num: int) -> dict[str, tuple[float, float]]:
    """The first `num` validation layouts (256 drawn from VALIDATION_SEED as the evaluation set
    draws its own): val_000, val_001, ... The shipped paper_validation.json plans the first 64."""
    layouts = eval_layouts(params, num, 256, VALIDATION_SEED)
    return {name.replace("eval_", "val_"): xy for name, xy in layouts.items()}


GOAL_SEED = 2026  # the targets of the (layout, goal) sets


def goal_pairs(params, split: str, num: int):
    """The (layout, goal) sets of the goal-conditioned task: each of the first `num` layouts of
    `split` ("eval" or "validation") under each skill, with a target y_g drawn uniformly over
    the scoring band (from GOAL_SEED, per split and skill). Returns (layouts, goals), two
    mappings keyed "eval_000/bank_plus", ...: 3 num pairs."""
    if split not in ("eval", "validation"):
        raise ValueError(f"goal pairs: split {split!r} must be 'eval' or 'validation'")
    base = eval_layouts(params, num) if split == "eval" else validation_layouts(params, num)
    band = goals_lib.scoring_band(params)
    layouts, goals = {}, {}
    for k, skill in enumerate(goals_lib.SKILLS):
        key = jax.random.fold_in(jax.random.key(GOAL_SEED), 2 * k + (split == "validation"))
        ys = np.asarray(jax.random.uniform(key, (num,), minval=-band, maxval=band), np.float64)
        for (name, xy), y in zip(base.items(), ys, strict=True):
            pair = f"{name}/{skill}"
            layouts[pair] = xy
            goals[pair] = (float(y), goals_lib.SKILL_BANK[k])
    return layouts, goals


def goal_layouts(split: str, reward="skill") -> str:
    """The layouts name of a goal oracle file of a split under a reward setting (its file is
    PRESET_NAME.json): "goals_SPLIT" (the skill's reward) or "goals_any_SPLIT" (the paper's)."""
    any_path = goals_lib.reward_code(reward) == goals_lib.ANY_PATH
    return f"goals_any_{split}" if any_path else f"goals_{split}"


def _goal_outcome(check: Episode, goal) -> dict:
    """A replayed goal plan's crossing, first side wall and whether it scored with the goal's
    skill: the outcome fields of a goal file's entry."""
    last = check.infos[-1]
    wall = float(last["first_wall"]) if check.strike else 0.0
    return {"cross_y": float(last["cross_y"]) if check.strike else None, "first_wall": wall,
            "skill_goal": bool(check.goal and wall == goal[1])}


def plan_layouts(layouts, *, preset: str = "paper", params=None,
                 config: OracleConfig | None = None, seed: int = 0, layouts_per_call: int = 8,
                 bound: bool = True, progress=None, goals=None, goal_reward="skill") -> dict:
    """Plan every layout and return the oracle file's content (see the module docstring).

    layouts: a mapping name -> (x, y) or an [L, 2] array (named layout_000, ...). params: the
    env's (default: the preset's). The layouts are planned `layouts_per_call` at a time in one
    compiled call each (the last batch is padded), with the one key jax.random.key(seed), so a
    layout's plan does not depend on which others are planned with it.

    goals: None, or a mapping name -> goal [y_g, bank] (env/goals.py) for every layout: each is
    planned under `with_goal(params, goal, goal_reward)` (the reward setting, recorded in the
    file's settings; one layout per call, the same executable for all)
    from the skill teacher's plan (`teachers.SkillTeacherEnv`), and its entry gains "target" (the
    goal [y_g, bank]), "skill", "cross_y", "first_wall" and "skill_goal" (a goal scored with
    the goal's skill; "goal" stays whether the plan scores at all)."""
    config = OracleConfig() if config is None else config
    if not isinstance(layouts_per_call, int) or layouts_per_call < 1:
        raise ValueError(f"layouts_per_call = {layouts_per_call!r}: must be an integer >= 1")
    params = make_params(preset) if params is None else params
    layouts = _as_layouts(layouts)
    _check_on_table(layouts, params)
    names = list(layouts)
    if goals is not None:
        missing = [n for n in names if n not in goals]
        if missing:
            raise ValueError(f"goals: no goal for layout(s) {missing[:3]}")
        goal_of = {n: goals_lib.check_goal(goals[n], params) for n in names}
        layouts_per_call = 1
    reward = goals_lib.reward_code(goal_reward)
    env = StrikeEnv(preset) if goals is None else SkillTeacherEnv(preset)
    planner = make_planner(env, params, config)
    xy = np.asarray([layouts[n] for n in names], np.float32)
    batch = min(layouts_per_call, len(names))
    key = jax.random.key(seed)

    params = jax.tree.map(jnp.asarray, params)

    def params_of(name):
        return params if goals is None else goals_lib.with_goal(params, goal_of[name], reward)

    t0 = time.perf_counter()
    compiled = planner.compiled(key, params, batch)
    compile_s = time.perf_counter() - t0

    plans = []
    t0 = time.perf_counter()
    for start in range(0, len(names), batch):
        chunk = xy[start:start + batch]
        pad = batch - len(chunk)
        padded = np.concatenate([chunk, np.repeat(chunk[-1:], pad, axis=0)]) if pad else chunk
        out = jax.device_get(compiled(key, params_of(names[start]), jnp.asarray(padded)))
        plans.extend(jax.tree.map(lambda a, i=i: a[i], out) for i in range(len(chunk)))
        if progress is not None:
            progress(min(start + batch, len(names)), len(names))
    plan_s = time.perf_counter() - t0

    bounds = None
    bound_s = 0.0
    if bound:
        t0 = time.perf_counter()
        max_steps = planner.max_steps
        stacked = jax.tree.map(lambda *a: jnp.stack(a), *[params_of(n) for n in names])
        bounds = jax.device_get(jax.jit(jax.vmap(
            lambda q, p: strike_upper_bound(q, p, max_steps)))(stacked, jnp.asarray(xy)))
        bound_s = time.perf_counter() - t0

    entries = []
    for i, (name, plan) in enumerate(zip(names, plans, strict=True)):
        steps = int(plan.steps)
        actions = np.asarray(plan.actions)[:steps]
        check = replay(params_of(name), xy[i], actions)
        planned = float(plan.best_return)
        if check.steps != steps or not math.isclose(check.ret, planned, rel_tol=1e-5,
                                                    abs_tol=1e-4):
            raise RuntimeError(
                f"layout {name!r}: the plan replays to {check.ret} in {check.steps} steps but "
                f"the planner scored {planned} in {steps}: the rollout and env.step disagree"
            )
        entry = {
            "name": name,
            "puck_xy": [float(v) for v in layouts[name]],
            "best_return": check.ret,
            "actions": actions.tolist(),
            "goal": check.goal,
            "strike": check.strike,
            "steps": steps,
            "teacher_return": float(plan.teacher_return),
            "history": [round(float(h), 4) for h in np.asarray(plan.history)],
        }
        if bounds is not None:
            entry["upper_bound"] = float(bounds.value[i])
        if goals is not None:
            goal = goal_of[name]
            entry.update(target=[float(v) for v in goal],
                         skill=goals_lib.SKILLS[goals_lib.SKILL_BANK.index(float(goal[1]))],
                         **_goal_outcome(check, goal))
        entries.append(entry)

    steps_per_layout = config.env_steps_per_layout(planner.max_steps)
    return {
        "format": FORMAT_VERSION,
        "preset": preset,
        "kind": "continuous" if config.continuous else "grid",
        "layouts": entries,
        "settings": {
            **dataclasses.asdict(config),
            "seed": seed,
            "layouts_per_call": batch,
            "max_steps_in_episode": planner.max_steps,
            "backend": jax.default_backend(),
            "device": str(jax.devices()[0].device_kind),
            "jax": jax.__version__,
            **({} if goals is None else {"goal_reward": goals_lib.GOAL_REWARDS[reward]}),
        },
        "timing": {
            "compile_s": round(compile_s, 3),
            "plan_s": round(plan_s, 3),
            "per_layout_s": round(plan_s / len(names), 4),
            "env_steps_per_layout": steps_per_layout,
            "env_steps_per_s": round(steps_per_layout * len(names) / max(plan_s, 1e-9)),
            "bound_s": round(bound_s, 3),
            "num_layouts": len(names),
        },
    }


def reseed(data: dict, better: Mapping[str, Sequence[tuple[str, Sequence]]], *, params=None,
           layouts_per_call: int = 8, progress=None) -> dict:
    """The oracle file's content with the layouts of `better` re-searched: each is planned again
    with the file's own search settings and key, its known better strikes (`better`: name ->
    [(source, actions), ...], e.g. a policy's recorded actions, an open-loop plan since the env
    is deterministic) added as fixed candidates of every round (`Planner.plan_seeded`), so the
    new plan is never worse than any of them nor than the old one, which is a candidate too.

    A re-searched entry keeps its layout and upper bound and gains "reseeded": the previous
    best_return and each source's return. The other entries are unchanged. Grid files only."""
    if data.get("kind", "grid") != "grid":
        raise ValueError("reseed: grid oracle files only")
    settings = data["settings"]
    config = OracleConfig(**{k: v for k, v in settings.items()
                             if k in OracleConfig.__dataclass_fields__})
    params = make_params(data["preset"]) if params is None else params
    old = entries(data)
    missing = [n for n in better if n not in old]
    if missing:
        raise ValueError(f"reseed: no layout(s) {missing[:3]} in the file")
    names = [n for n in old if n in better]
    if not names:
        return data
    horizon = int(params.max_steps_in_episode)

    def padded(actions):
        plan = np.full(horizon, NO_OP, np.int32)
        actions = np.asarray(actions, np.int32)[:horizon]
        plan[:len(actions)] = actions
        return plan

    # the old plan is a seed too: the entry never gets worse
    sources = {n: [("oracle", old[n]["actions"]), *better[n]] for n in names}
    width = max(len(v) for v in sources.values())
    seeds = np.stack([np.stack([padded(a) for _, a in v] + [padded(v[0][1])] * (width - len(v)))
                      for n, v in sources.items()])
    xy = np.asarray([old[n]["puck_xy"] for n in names], np.float32)
    planner = make_planner(StrikeEnv(data["preset"]), params, config)
    key = jax.random.key(int(settings.get("seed", 0)))
    batch = min(layouts_per_call, len(names))
    plans = []
    for start in range(0, len(names), batch):
        chunk, chunk_seeds = xy[start:start + batch], seeds[start:start + batch]
        pad = batch - len(chunk)
        if pad:
            chunk = np.concatenate([chunk, np.repeat(chunk[-1:], pad, axis=0)])
            chunk_seeds = np.concatenate([chunk_seeds, np.repeat(chunk_seeds[-1:], pad, axis=0)])
        out = jax.device_get(planner.plan_seeded(key, params, chunk, chunk_seeds))
        plans.extend(jax.tree.map(lambda a, i=i: a[i], out) for i in range(batch - pad))
        if progress is not None:
            progress(min(start + batch, len(names)), len(names))
    replaced = {}
    for i, (name, plan) in enumerate(zip(names, plans, strict=True)):
        steps = int(plan.steps)
        actions = np.asarray(plan.actions)[:steps]
        check = replay(params, xy[i], actions)
        if check.steps != steps or not math.isclose(check.ret, float(plan.best_return),
                                                    rel_tol=1e-5, abs_tol=1e-4):
            raise RuntimeError(f"layout {name!r}: the plan replays to {check.ret} in "
                               f"{check.steps} steps but the planner scored "
                               f"{float(plan.best_return)} in {steps}")
        given = [{"source": src, "return": replay(params, xy[i], a).ret}
                 for src, a in better[name]]
        replaced[name] = {
            **old[name], "best_return": check.ret, "actions": actions.tolist(),
            "goal": check.goal, "strike": check.strike, "steps": steps,
            "teacher_return": float(plan.teacher_return),
            "history": [round(float(h), 4) for h in np.asarray(plan.history)],
            "reseeded": {"previous_best_return": float(old[name]["best_return"]),
                         "seeds": given},
        }
    return {**data, "layouts": [replaced.get(e["name"], e) for e in data["layouts"]]}


KEEP_TOLERANCE = 1e-3  # in return: what --keep-better counts as a tie


def keep_better_goal_plans(data: dict, other: dict, params=None) -> dict:
    """A goal oracle file's content where, pair by pair, `other`'s plan (another goal file of
    the same pairs, e.g. one planned under the other reward setting) is kept wherever it replays
    higher under `data`'s reward setting (by more than KEEP_TOLERANCE: two plans can replay to
    the same return but for float rounding); each kept entry gains "kept_from" (other's layouts
    name) and its outcome as replayed. ValueError where the files hold other pairs."""
    params = make_params(data["preset"]) if params is None else params
    mine, theirs = data["layouts"], other["layouts"]
    if [e["name"] for e in mine] != [e["name"] for e in theirs] or any(
            "target" not in e or e["target"] != o.get("target") or e["puck_xy"] != o["puck_xy"]
            for e, o in zip(mine, theirs, strict=True)):
        raise ValueError("keep-better: the two goal files hold different (layout, goal) pairs")
    code = goals_lib.reward_code(data["settings"].get("goal_reward", "skill"))
    as_mine = replay_returns({**other, "settings": {**other.get("settings", {}),
                                                   "goal_reward": goals_lib.GOAL_REWARDS[code]}},
                             params)
    out = []
    for e, o, ret in zip(mine, theirs, as_mine, strict=True):
        if float(ret) <= float(e["best_return"]) + KEEP_TOLERANCE:
            out.append(e)
            continue
        goal = np.float32(e["target"])
        check = replay(goals_lib.with_goal(params, goal, code), e["puck_xy"], o["actions"])
        out.append({**e, "best_return": check.ret, "actions": list(o["actions"]),
                    "goal": check.goal, "strike": check.strike, "steps": check.steps,
                    **_goal_outcome(check, goal),
                    "kept_from": other.get("settings", {}).get("layouts", "another file")})
    return {**data, "layouts": out}


def write_json(data: dict, path) -> Path:
    """Write `data` as JSON atomically: a temp file in the same folder, then os.replace."""
    path = Path(path)
    atomic_write_text(path, json.dumps(data, indent=1) + "\n")
    return path


def read_oracle(path) -> dict:
    """The oracle file's content, checked for the fields the trainer relies on."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise ValueError(f"oracle file {str(path)!r} does not exist") from None
    except json.JSONDecodeError as err:
        raise ValueError(f"oracle file {str(path)!r} is not valid JSON: {err}") from None
    if not isinstance(data, dict) or not isinstance(data.get("layouts"), list):
        raise ValueError(f"oracle file {str(path)!r}: expected an object with a list 'layouts'")
    for i, entry in enumerate(data["layouts"]):
        if not isinstance(entry, dict) or not {"name", "best_return"} <= set(entry):
            raise ValueError(f"oracle file {str(path)!r}: layouts[{i}] lacks name/best_return")
    return data


def shipped_oracle(preset: str, kind: str) -> dict | None:
    """The oracle file shipped in gdqn_jax/oracle/data/ as PRESET_KIND.json (kind "fixed": the
    three test layouts; "eval": the first random evaluation layouts; "validation": the first
    validation layouts), read and checked by
    `read_oracle`; None if the package ships none."""
    path = resources.files("gdqn_jax.oracle") / "data" / f"{preset}_{kind}.json"
    if not path.is_file():
        return None
    with resources.as_file(path) as p:
        return read_oracle(p)


def best_returns(data: dict) -> dict[str, float]:
    """name -> best_return of an oracle file's content."""
    return {str(e["name"]): float(e["best_return"]) for e in data["layouts"]}


def entries(data: dict) -> dict[str, dict]:
    """name -> the whole entry (puck_xy, actions, best_return, steps, goal, ...) of an oracle
    file's content."""
    return {str(e["name"]): e for e in data["layouts"]}


def layout_arrays(data: dict) -> tuple[np.ndarray, np.ndarray]:
    """(puck_xy [K, 2] float32, as the env takes them; best_return [K]) of an oracle file's
    content, in the file's order: e.g. the evaluation layouts a shipped "eval" file planned."""
    layouts = data["layouts"]
    return (np.asarray([e["puck_xy"] for e in layouts], np.float32),
            np.asarray([float(e["best_return"]) for e in layouts]))


def summary(data: dict) -> dict[str, float]:
    """The oracle over a set of layouts: {"count", "best_return" (the mean over the file's
    layouts), "goal_rate"}: the ruler of a random-layout optimality."""
    layouts = data["layouts"]
    return {"count": len(layouts),
            "best_return": float(np.mean([e["best_return"] for e in layouts])),
            "goal_rate": float(np.mean([bool(e["goal"]) for e in layouts]))}


def shipped_best_returns(preset: str, kind: str) -> dict[str, float]:
    """name -> best_return of a shipped oracle file (`shipped_oracle`); {} if none is shipped."""
    data = shipped_oracle(preset, kind)
    return {} if data is None else best_returns(data)


def shipped_oracle_plans(preset: str) -> dict[str, dict]:
    """name -> the shipped fixed-layout oracle entry (puck_xy, actions, best_return, ...)."""
    data = shipped_oracle(preset, "fixed")
    if data is None:
        raise ValueError(f"teacher='oracle': no shipped oracle plans for preset {preset!r}")
    return entries(data)


def load_oracle(path) -> dict[str, float]:
    """name -> best_return from an oracle file (`gdqn-jax oracle --out FILE.json`)."""
    return best_returns(read_oracle(path))


def oracle_for_layouts(layouts, *, preset: str = "paper", params=None,
                       config: OracleConfig | None = None, seed: int = 0) -> dict[str, float]:
    """Plan `layouts` (mapping name -> (x, y), or [L, 2]) and return name -> best_return."""
    return best_returns(plan_layouts(layouts, preset=preset, params=params, config=config,
                                     seed=seed, bound=False))


def optimality(returns: Mapping[str, float], oracle: Mapping[str, float]) -> dict[str, float]:
    """A policy's return over the oracle's, per layout in both, and their mean under "mean".

    The ratio is 1 at the oracle's score and can exceed 1 only if the oracle missed a better
    strike. It is NaN where the oracle's return is not positive (no meaningful scale)."""
    shared = [name for name in returns if name in oracle]
    if not shared:
        raise ValueError(f"optimality: no layout in common between {sorted(returns)} and "
                         f"{sorted(oracle)}")
    out = {}
    for name in shared:
        best = float(oracle[name])
        out[name] = float(returns[name]) / best if best > 0 else math.nan
    values = [v for v in out.values() if not math.isnan(v)]
    out["mean"] = float(np.mean(values)) if values else math.nan
    return out


def build_parser() -> argparse.ArgumentParser:
    d = OracleConfig()
    p = argparse.ArgumentParser(
        prog="gdqn-jax oracle",
        description="Plan the best open-loop strike per layout with the true simulator and "
                    "write the best returns (the oracle file the trainer's `optimality` uses).",
    )
    p.add_argument("--layouts", choices=("fixed", "random", "eval", "validation"),
                   required=True,
                   help="the three fixed test layouts (left, middle, right), random ones, the "
                        "first --num-random of the trainer's random evaluation layouts, or of "
                        "the validation layouts (drawn alike from another seed)")
    p.add_argument("--out", required=True, help="the JSON file to write")
    p.add_argument("--preset", choices=PRESETS, default="paper")
    p.add_argument("--num-random", type=int, default=None,
                   help="number of random layouts (with --layouts random; default 32)")
    p.add_argument("--seed", type=int, default=0, help="planner key (and random layouts)")
    p.add_argument("--continuous", action="store_true",
                   help="plan accelerations in the box instead of grid actions")
    p.add_argument("--samples", type=int, default=d.samples, help="candidates per iteration")
    p.add_argument("--iterations", type=int, default=d.iterations,
                   help="step-level CEM iterations (warm-started from the best so far)")
    p.add_argument("--profile-iterations", type=int, default=d.profile_iterations,
                   help="CEM iterations over per-axis bang-coast-bang profiles")
    p.add_argument("--polish", type=int, default=d.polish, help="local-search iterations")
    p.add_argument("--restarts", type=int, default=d.restarts,
                   help="independent searches per layout (the best is kept)")
    p.add_argument("--elites", type=int, default=d.elites)
    p.add_argument("--horizon", type=int, default=None,
                   help="planned steps (default: the whole episode); later steps do nothing")
    p.add_argument("--layouts-per-call", type=int, default=8,
                   help="layouts planned together in one compiled call")
    p.add_argument("--no-bound", action="store_true", help="skip the per-layout upper bound")
    p.add_argument("--goals", action="store_true",
                   help="the goal-conditioned task: plan each eval / validation layout under "
                        "each skill with a drawn target (goal_pairs), from the skill teacher")
    p.add_argument("--goal-reward", default="skill",
                   help="with --goals, what a goal's accuracy term pays for: 'skill' (only the "
                        "goal's path) or 'any' (the paper's; a direct goal's whatever the path)")
    p.add_argument("--keep-better", default=None, metavar="FILE",
                   help="with --goals, keep FILE's plan (a goal file of the same pairs, e.g. the "
                        "other reward's) wherever it replays higher under this file's reward")
    p.add_argument("--quiet", action="store_true")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """`gdqn-jax oracle`: exit 0 on success, 2 on bad input (nothing written)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exit_:  # argparse has printed its message (or --help)
        return int(exit_.code or 0)

    def fail(message: str) -> int:
        print(f"{parser.prog}: error: {message}", file=sys.stderr)
        return 2

    out = Path(args.out)
    if out.exists() and out.is_dir():
        return fail(f"--out {args.out!r} is a directory; give a file name")
    if args.layouts == "fixed" and args.num_random is not None:
        return fail("--num-random only applies to --layouts random")
    if args.seed < 0:
        return fail(f"--seed {args.seed}: must be >= 0")
    if args.goals and args.layouts not in ("eval", "validation"):
        return fail(f"--goals plans the eval or validation layouts, not --layouts {args.layouts}")
    if args.layouts_per_call < 1:
        return fail(f"--layouts-per-call {args.layouts_per_call}: must be >= 1")
    other = None
    if args.keep_better is not None:
        if not args.goals:
            return fail("--keep-better is for --goals files")
        try:
            other = read_oracle(args.keep_better)
        except (OSError, ValueError) as err:
            return fail(f"--keep-better {args.keep_better}: {err}")
    if args.goal_reward not in goals_lib.GOAL_REWARDS:
        return fail(f"--goal-reward {args.goal_reward!r}: choose one of "
                    f"{list(goals_lib.GOAL_REWARDS)}")
    try:
        config = OracleConfig(samples=args.samples, iterations=args.iterations,
                              profile_iterations=args.profile_iterations, polish=args.polish,
                              restarts=args.restarts, elites=args.elites, horizon=args.horizon,
                              continuous=args.continuous)
        params = make_params(args.preset)
        if args.layouts == "fixed":
            layouts = fixed_layouts(args.preset)
        elif args.layouts == "eval":
            num = 64 if args.num_random is None else args.num_random
            layouts = eval_layouts(params, num)
        elif args.layouts == "validation":
            num = 64 if args.num_random is None else args.num_random
            layouts = validation_layouts(params, num)
        else:
            num = 32 if args.num_random is None else args.num_random
            layouts = random_layouts(params, num, args.seed)
        goals = None
        if args.goals:
            layouts, goals = goal_pairs(params, args.layouts, len(layouts))
            if other is not None and [e["name"] for e in other["layouts"]] != list(layouts):
                raise ValueError(f"--keep-better {args.keep_better}: not the goal file of these "
                                 f"{len(layouts)} pairs")
    except ValueError as err:
        return fail(str(err))

    def progress(done, total):
        if not args.quiet:
            print(f"planned {done}/{total} layouts", file=sys.stderr, flush=True)

    data = plan_layouts(layouts, preset=args.preset, params=params, config=config,
                        seed=args.seed, layouts_per_call=args.layouts_per_call,
                        bound=not args.no_bound, progress=progress, goals=goals,
                        goal_reward=args.goal_reward)
    data["settings"]["layouts"] = (goal_layouts(args.layouts, args.goal_reward) if args.goals
                                   else args.layouts)
    if other is not None:
        try:
            data = keep_better_goal_plans(data, other, params)
        except ValueError as err:
            return fail(str(err))
    write_json(data, out)
    if not args.quiet:
        t = data["timing"]
        for e in data["layouts"]:
            bound = f"  bound {e['upper_bound']:8.2f}" if "upper_bound" in e else ""
            print(f"{e['name']:>12}  best {e['best_return']:8.2f}  teacher "
                  f"{e['teacher_return']:8.2f}{bound}  steps {e['steps']:3d}  "
                  f"goal {str(e['goal']):5}")
        print(f"{t['per_layout_s']:.2f} s and {t['env_steps_per_layout'] / 1e6:.1f}M env steps "
              f"per layout (compile {t['compile_s']:.1f} s) -> {out}")
    return 0

