"""A trained striker from a run folder, as pure JAX functions.

    policy = gdqn_jax.load_policy("runs/train", seed=0)
    action = policy.act(obs)             # jittable; obs [..., 8]
    q = policy.q(obs)                    # [..., 25] Q-values (DDPG: Q(s, mu(s)) [...])
    ep = play(policy, (-5.0, -4.0))      # one greedy episode from a layout, on the host

`act` and `q` close over the loaded parameters; `act_fn(params, obs)` and `q_fn(params, obs)`
take them as an argument. For GDQN and DDQN runs `act` is the greedy grid action (int32); for a
DDPG run it is the actor's acceleration (float32 [..., 2]), and `grid_act` its nearest grid
action P_A for the Discrete(25) Gymnasium face.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization

from gdqn_jax import runs
from gdqn_jax.agents import guard, learned_aim
from gdqn_jax.agents.common import make_env
from gdqn_jax.agents.registry import algo_module, make_train
from gdqn_jax.env.goals import check_goal, with_goal
from gdqn_jax.env.rollout import record_episode
from gdqn_jax.export import default_path, policy_bytes, read_policy_file
from gdqn_jax.skill_values import (  # noqa: F401  (re-exported: their home was this module)
    CHOOSER_VALUES,
    candidate_goals,
    choose_skill,
    read_skill_values,
    skill_return,
)

_PARTS = "part-*-of-*"


@dataclasses.dataclass(frozen=True)
class Policy:
    """One batch element's greedy policy from a run folder's last checkpoint."""

    params: Any  # the network parameters (DDPG: {"actor": ..., "critic": ...})
    act: Callable[[jax.Array], jax.Array]  # obs [..., 8] -> greedy action
    q: Callable[[jax.Array], jax.Array]  # obs [..., 8] -> Q [..., 25] (DDPG: Q(s, mu(s)))
    grid_act: Callable[[jax.Array], jax.Array]  # obs [..., 8] -> grid action (int32)
    act_fn: Callable[[Any, jax.Array], jax.Array]  # (params, obs) -> greedy action
    q_fn: Callable[[Any, jax.Array], jax.Array]  # (params, obs) -> Q
    continuous: bool  # act gives accelerations (DDPG), not grid indices
    algo: str
    preset: str
    point: int
    seed: int
    env_steps: int  # the checkpoint's env step
    env_overrides: dict  # the run's env parameter overrides: gym.make(..., **env_overrides)
    env: Any  # the run's StrikeEnv and EnvParams (preset and overrides applied)
    env_params: Any
    folder: Path  # the folder holding the checkpoint (a part of a sweep folder, or the run),
    # or the policy file it was loaded from
    config: Any = None  # the run's TrainConfig
    # a goal run's value head (skill_values.SkillValues), where `gdqn-jax skill-values` fitted
    # one to this checkpoint: what choose_skill ranks the goals by
    skill_values: Any = None


def _run_folders(run_dir: Path) -> list[Path]:
    """The folders under run_dir that hold a config and a checkpoint (the run, or its parts)."""
    if not run_dir.is_dir():
        raise runs.RunFolderError(f"{run_dir}: no such folder")
    if (run_dir / "config.json").is_file():
        if not (run_dir / runs.CHECKPOINT).is_file():
            raise runs.RunFolderError(
                f"{run_dir}: a run folder without a {runs.CHECKPOINT} (the run stopped before its "
                f"first chunk ended): there is no trained policy to load")
        return [run_dir]
    parts = sorted(p.parent for p in run_dir.glob(f"{_PARTS}/{runs.CHECKPOINT}")
                   if (p.parent / "config.json").is_file())
    if not parts:
        raise runs.RunFolderError(
            f"{run_dir}: not a run folder (no config.json and {runs.CHECKPOINT}, no sweep parts); "
            f"a run folder is what `gdqn-jax train --out DIR` writes")
    return parts


def _choose(name: str, value: int | None, available: list[int], run_dir: Path) -> int:
    if value is None:
        if len(available) == 1:
            return available[0]
        raise ValueError(f"{name}: the run {run_dir} has {name}s {available}; choose one "
                         f"({name}=...)")
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} = {value!r}: expected an integer")
    if int(value) not in available:
        raise ValueError(f"{name} {value}: not in the run {run_dir} (its {name}s: {available})")
    return int(value)


def locate(run_dir: Path | str, seed: int | None = None, point: int | None = None):
    """(folder, spec, batch index, point, seed) of one element of a run; RunFolderError for a
    folder that is not a run, ValueError naming a seed or point the run does not hold."""
    run_dir = Path(run_dir)
    owners = []
    for folder in _run_folders(run_dir):
        spec = runs.RunSpec.from_json(runs.read_json(folder / "config.json"))
        owners += [(folder, spec, b, p, s) for b, (p, s) in enumerate(spec.batch)]
    point = _choose("point", point, sorted({o[3] for o in owners}), run_dir)
    seed = _choose("seed", seed, sorted({o[4] for o in owners if o[3] == point}), run_dir)
    return next(o for o in owners if o[3] == point and o[4] == seed)


def _restore_params(source: Path, template: Any, raw: Any, index: int | None) -> Any:
    """Batch element `index` of the networks read from `source` (a checkpoint; None: a policy
    file's single element), in the structure of `template`."""
    try:
        element = jax.tree.map(lambda x: np.asarray(x) if index is None else np.asarray(x)[index],
                               raw)
        params = serialization.from_state_dict(template, element)
    except (KeyError, ValueError, TypeError, IndexError) as err:
        raise runs.RunFolderError(
            f"{source}: its networks do not match the run's config ({err})") from None
    flat_t, _ = jax.tree_util.tree_flatten_with_path(template)
    flat_p = jax.tree.leaves(params)
    if len(flat_t) != len(flat_p):
        raise runs.RunFolderError(f"{source}: its networks do not match the "
                                  f"run's config ({len(flat_p)} arrays, expected {len(flat_t)})")
    for (where, t), x in zip(flat_t, flat_p, strict=True):
        if np.shape(x) != tuple(t.shape):
            raise runs.RunFolderError(
                f"{source}: network leaf {jax.tree_util.keystr(where)} has "
                f"shape {np.shape(x)}, the run's config gives {tuple(t.shape)}")
    return jax.tree.map(lambda t, x: jnp.asarray(x, t.dtype), template, params)


def load_policy(run_dir: Path | str, seed: int | None = None, point: int | None = None,
                with_values: bool = True) -> Policy:
    """The greedy policy of one seed and sweep point of a run folder, at its last checkpoint.

    `seed` and `point` may be left out when the run has only one. A sweep folder (with parts
    part-i-of-n) is searched for the part that trained the element. An older checkpoint format
    is read as `gdqn-jax train --resume` reads it (with a CheckpointMigrated warning).
    `run_dir` may also be a policy file that `gdqn-jax export` wrote (its seed and point, if
    given, must be the file's). A goal run's value head kept beside the checkpoint
    (`gdqn-jax skill-values`) is read into `skill_values` unless `with_values` is false."""
    if Path(run_dir).is_file():  # a policy file (read_policy_file refuses any other)
        folder = Path(run_dir)
        record = read_policy_file(folder)
        spec = runs.RunSpec.from_json(record["run_config"])
        point = _choose("point", point, [record["point"]], folder)
        seed = _choose("seed", seed, [record["seed"]], folder)
        raw, index, env_steps, source = record["params"], None, record["env_steps"], folder
    else:
        folder, spec, index, point, seed = locate(run_dir, seed, point)
        raw = env_steps = None
        source = folder / runs.CHECKPOINT
    config = spec.config
    env, env_params = make_env(config)
    algo = algo_module(config.algo)
    trainer = make_train(config, env, env_params)
    hp = algo.make_hparams(config.algo, **spec.points[point])
    template = jax.eval_shape(trainer.init, jax.random.key(0), hp).params
    if raw is None:
        state, meta = runs.read_state(folder)
        # the networks: top level (DDPG) or in the learner (GDQN, format 5)
        holder = state.get("learner", state) if isinstance(state, dict) else None
        if not isinstance(holder, dict) or "params" not in holder:
            raise runs.RunFolderError(f"{source}: no networks in the checkpoint")
        # a run that keeps a Polyak average (LoopConfig.average_rate) ships the average
        raw = holder["params"] if holder.get("average") is None else holder["average"]
        env_steps = meta["env_steps"]
    params = _restore_params(source, template, raw, index)

    if trainer.continuous:
        act_fn = trainer.policy  # mu(s), float32 [..., 2] within the limits
        q_fn = trainer.value  # Q(s, mu(s))

        def grid_fn(p, obs):
            accel = act_fn(p, obs)
            flat = accel.reshape(-1, 2)
            return jax.vmap(lambda a: env.project(a, env_params))(flat).reshape(accel.shape[:-1])
    else:
        q_fn = trainer.q_values

        def act_fn(p, obs):
            return jnp.argmax(q_fn(p, obs), axis=-1).astype(jnp.int32)

        grid_fn = act_fn

    loaded = Policy(
        params=params,
        act=lambda obs: act_fn(params, obs),
        q=lambda obs: q_fn(params, obs),
        grid_act=lambda obs: grid_fn(params, obs),
        act_fn=act_fn,
        q_fn=q_fn,
        continuous=bool(trainer.continuous),
        algo=config.algo,
        preset=config.preset,
        point=point,
        seed=seed,
        env_steps=int(env_steps),
        env_overrides=dict(config.env_overrides),
        env=env,
        env_params=env_params,
        folder=folder,
        config=config,
        skill_values=(read_skill_values(folder, point, seed, int(env_steps))
                      if with_values and config.task.goals and folder.is_dir() else None),
    )
    # the policy the run ships: for network.policy="aim_controller", the controller; for
    # "guarded", the argmax short of the back wall
    if config.network.policy == "guarded":
        return guarded_policy(loaded)
    return controller_policy(loaded) if config.network.policy == "aim_controller" else loaded


@dataclasses.dataclass
class Played:
    """One greedy episode: its return (a float32 sum, as the evaluation adds it), steps, outcome,
    and the recorded `env.rollout.Episode` for drawing it."""

    ret: float
    steps: int
    goal: bool
    strike: bool
    wall: bool
    episode: Any


def check_layout(puck_xy, env_params) -> tuple[float, float]:
    """A layout for `play`: the puck on the table in the agent's half, clear of the mallet at
    home. ValueError naming the point otherwise."""
    x, y = (float(v) for v in puck_xy)
    lo, hi = (np.asarray(b, np.float64) for b in env_params.puck_box)
    r = float(env_params.puck_radius)
    if not (np.isfinite(x) and np.isfinite(y)):
        raise ValueError(f"layout ({x}, {y}): not finite")
    if not (lo[0] <= x <= -r and lo[1] <= y <= hi[1]):
        raise ValueError(f"layout ({x:g}, {y:g}): the puck must lie on the table in the agent's "
                         f"half, x in [{lo[0]:g}, {-r:g}], y in [{lo[1]:g}, {hi[1]:g}]")
    home = np.asarray(env_params.home, np.float64)
    if np.hypot(x - home[0], y - home[1]) <= r + float(env_params.mallet_radius):
        raise ValueError(f"layout ({x:g}, {y:g}): the puck touches the mallet at home "
                         f"({home[0]:g}, {home[1]:g})")
    return x, y


def _goal_act(act_fn, params, goal, obs):
    return act_fn(params, jnp.concatenate([obs, goal]))


@functools.lru_cache(maxsize=16)
def _goal_policy(act_fn):
    """One function per policy, so that its recorded rollout compiles once."""
    return partial(_goal_act, act_fn)


def guarded_policy(policy: Policy) -> Policy:
    """A grid policy's argmax restricted to the actions after which full braking still stops
    the mallet short of the back wall (`agents.guard`; what network.policy="guarded" ships).
    Any discrete run may be flown so: `guarded_policy(load_policy(DIR))`. `q` stays the run's
    Q-network. ValueError for a continuous (DDPG) policy."""
    if policy.continuous:
        raise ValueError(f"{policy.folder}: a continuous policy has no grid to guard")
    table = policy.env_params.env if hasattr(policy.env_params, "goals") else policy.env_params
    q_fn = policy.q_fn

    def act_fn(params, obs):
        return guard.guarded_argmax(q_fn(params, obs), obs, table)

    act = lambda obs: act_fn(policy.params, obs)
    return dataclasses.replace(policy, act=act, grid_act=act, act_fn=act_fn)


def controller_policy(policy: Policy) -> Policy:
    """A features="learned_aim" run's controller as a policy: the aimed teacher's controller
    flying the run's learned aim, refined by its offset network in an `aim_refine` run
    (`learned_aim.aim_controller`; no search, no impact model). `act` and `grid_act` are its
    grid action; `q` stays the run's Q-network. ValueError for a run without a learned aim."""
    nets = policy.params.get("params", {}) if isinstance(policy.params, dict) else {}
    if "aim" not in nets:
        raise ValueError(f"{policy.folder}: not a features=learned_aim run (no learned aim "
                         "to fly)")
    env_params, refined = policy.env_params, "aim_offset" in nets
    symmetric = bool(policy.config.network.aim_symmetric)

    def act_fn(params, obs):  # obs [..., 8]
        one = learned_aim.aim_controller(params, env_params, refined, symmetric)
        return jnp.vectorize(one, signature="(8)->()")(obs)

    act = lambda obs: act_fn(policy.params, obs)
    return dataclasses.replace(policy, act=act, grid_act=act, act_fn=act_fn)


def play(policy: Policy, puck_xy, max_steps: int | None = None, goal=None) -> Played:
    """The greedy policy's episode from a layout: the recorded rollout (`env.rollout`) with the
    network parameters as its argument, ended by the episode's end or after `max_steps`.
    A goal run's policy plays towards `goal` ([y_g, bank] or (skill, y_g); default: direct at
    the centre), under that goal's reward (the run's reward setting)."""
    goal_run = hasattr(policy.env_params, "goals")
    env_params = policy.env_params.env if goal_run else policy.env_params
    xy = check_layout(puck_xy, env_params)
    if goal_run:
        g = jnp.asarray(check_goal((0.0, 0.0) if goal is None else goal, env_params))
        ep = record_episode(with_goal(env_params, g, policy.env_params.reward), xy,
                            _goal_policy(policy.act_fn),
                            args=(policy.params, g), max_steps=max_steps)
    else:
        if goal is not None:
            raise ValueError("goal=: this run was not trained with goals (TrainConfig.goals)")
        ep = record_episode(env_params, xy, policy.act_fn, args=(policy.params,),
                            max_steps=max_steps, continuous=policy.continuous,
                            history=getattr(policy.env, "history", False))
    return Played(ret=ep.ret, steps=ep.steps, goal=ep.goal, strike=ep.strike, wall=ep.wall,
                  episode=ep)


def export_policy(run_dir: Path | str, out: Path | str | None = None, seed: int | None = None,
                  point: int | None = None) -> tuple[Path, Any]:
    """Write one element's policy of a run folder (or sweep folder) to `out` (default: beside
    the run's files). Returns (path, the Policy as load_policy gives it). ValueError (or
    RunFolderError) naming what is wrong, before anything is written."""
    if out is not None and Path(out).is_dir():
        raise ValueError(f"--out {out}: a folder; give the file to write")
    policy = load_policy(run_dir, seed=seed, point=point)
    run_config = runs.read_json(policy.folder / "config.json")
    path = Path(out) if out is not None else default_path(run_dir, policy.point, policy.seed)
    data = policy_bytes(run_config, policy.point, policy.seed, policy.env_steps, policy.params)
    runs.atomic_write_bytes(path, data)
    return path, policy


