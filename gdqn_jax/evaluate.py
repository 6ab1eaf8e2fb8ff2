"""Greedy rollouts over many layouts at once: the paper's evaluation protocol (Section 6).

The score on random layouts, on the three fixed layouts (left, middle, right), and the average of
max_a Q over a fixed sample of states (the paper's "average value").
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gdqn_jax.env import EnvParams, StrikeEnv, fixed_layouts
from gdqn_jax.env.params import FIXED_NAMES
from gdqn_jax.env.rollout import OnState, Rollout, rollout
from gdqn_jax.env.state import (
    nominal_world,
    sample_layout,
    sample_state,
    state_at,
)
from gdqn_jax.env.tasks import is_stationary
from gdqn_jax.oracle.episodes import split_keys
from gdqn_jax.oracle.results import validation_layouts
from gdqn_jax.teachers import teacher_for


class EvalSet(NamedTuple):
    """The fixed evaluation data: identical for every seed and every evaluation of a run."""

    random_layouts: jax.Array  # [N, 2]
    fixed_layouts: jax.Array  # [3, 2] left, middle, right
    q_states: jax.Array  # [M, 8] states for the average value
    # [V, 2] the first validation layouts (TrainConfig.num_validation_layouts), or None
    validation_layouts: jax.Array | None = None
    # A task that draws (a moving puck, a world: env.tasks): each random and validation
    # layout's puck velocity and world, drawn from the layout's own key as a reset draws them
    # (the fixed layouts stay at rest in the nominal world). None for the stationary task.
    random_starts: Any = None  # EnvState [N]
    validation_starts: Any = None  # EnvState [V]


def make_eval_set(env: StrikeEnv, params: EnvParams, preset: str, num_layouts: int,
                  seed: int, num_validation: int = 0) -> EvalSet:
    """Random layouts drawn from a key of their own, the paper's three fixed layouts, and as the
    sample for the average value the states that the teacher passes through from the random
    layouts (every 8th step of its approach), so the sample covers the states a striker sees.
    num_validation > 0 adds the first validation layouts (`oracle.results.validation_layouts`)."""
    keys = jax.random.split(jax.random.key(seed), num_layouts)
    layouts = jax.vmap(sample_layout, in_axes=(0, None))(keys, params)
    draws = not is_stationary(params)
    starts = jax.vmap(sample_state, in_axes=(0, None))(keys, params) if draws else None
    fixed = jnp.asarray([fixed_layouts(preset)[n] for n in FIXED_NAMES], jnp.float32)

    guide = teacher_for(env)
    teacher = OnState(lambda s: guide(s, params))

    def teacher_states(puck_xy):
        traj = rollout(env, params, puck_xy, teacher, 32, record=True).trajectory
        before = jax.tree.map(lambda x: x[:-1:8], traj.states)  # the states the steps start from
        return jax.vmap(env.observation)(before), ~traj.live[::8]  # a history env's: with it

    # jitted: one compile (a cache hit for the next run of that size), not an eager rollout's
    # many small ones; the same states
    obs, done = jax.jit(jax.vmap(teacher_states))(layouts)
    obs = np.asarray(obs).reshape(-1, obs.shape[-1])
    keep = ~np.asarray(done).reshape(-1)
    val = val_starts = None
    if num_validation:
        val = jnp.asarray(list(validation_layouts(params, num_validation).values()), jnp.float32)
        if draws:  # the validation layouts' keys (oracle.results.validation_layouts)
            val_keys = split_keys("validation", num_validation)
            val_starts = jax.vmap(sample_state, in_axes=(0, None))(val_keys, params)
    return EvalSet(random_layouts=layouts, fixed_layouts=fixed, q_states=jnp.asarray(obs[keep]),
                   validation_layouts=val, random_starts=starts, validation_starts=val_starts)


def episode_starts(eval_set: EvalSet, params: EnvParams):
    """The random, fixed and validation episodes of a task that draws, in that order, as one
    EnvState batch (the fixed layouts at rest in the nominal world); None for the stationary
    task, whose episodes are its layouts alone."""
    if eval_set.random_starts is None:
        return None
    fixed = jax.vmap(lambda xy: state_at(params, xy, world=nominal_world(params)))(
        eval_set.fixed_layouts)
    parts = [eval_set.random_starts, fixed]
    if eval_set.validation_starts is not None:
        parts.append(eval_set.validation_starts)
    return jax.tree.map(lambda *xs: jnp.concatenate(xs), *parts)


def greedy_rollout(env: StrikeEnv, params: EnvParams, policy, max_steps: int, puck_xy,
                   continuous: bool = False) -> Rollout:
    """`env.rollout.rollout` in this module's argument order: one episode of `policy(obs)` from
    a layout, frozen after it ends. The policy returns a grid action (int), or with
    `continuous` an acceleration [2] (clipped to the limits by the env)."""
    return rollout(env, params, puck_xy, policy, max_steps, continuous)


def make_evaluate(env: StrikeEnv, params: EnvParams, eval_set: EvalSet, policy, value,
                  continuous: bool = False, oracle_count: int = 0):
    """`evaluate(net_params) -> dict of scalars`, one seed (vmap for many), pure and jit-able.

    policy(net_params, obs) -> the greedy action; value(net_params, obs[N, 8]) -> [N] its value
    (max_a Q for DQN, Q(s, mu(s)) for DDPG), averaged over the fixed sample as `mean_q`.
    oracle_count K > 0 adds the mean return and goal rate over the first K random layouts, the
    ones a shipped random-layout oracle planned (`eval_oracle_set_return`, `_goal_rate`)."""
    max_steps = int(params.max_steps_in_episode)

    def evaluate(net_params) -> dict[str, Any]:
        act = lambda obs: policy(net_params, obs)
        # One rollout of the random and the fixed layouts together: one rollout program to
        # trace and compile, not two; each layout's episode is its own, whatever the batch.
        val = eval_set.validation_layouts
        sets = [eval_set.random_layouts, eval_set.fixed_layouts] + ([] if val is None else [val])
        starts = episode_starts(eval_set, params)
        if starts is None:
            roll = jax.vmap(lambda xy: rollout(env, params, xy, act, max_steps, continuous))
            both = roll(jnp.concatenate(sets))
        else:  # a task that draws: each episode's puck velocity and world
            both = jax.vmap(lambda s: rollout(env, params, s.puck_pos, act, max_steps, continuous,
                                              puck_vel=s.puck_vel, world=s.world))(starts)
        n = eval_set.random_layouts.shape[0]
        f = n + eval_set.fixed_layouts.shape[0]
        rnd = jax.tree.map(lambda x: x[:n], both)
        fix = jax.tree.map(lambda x: x[n:f], both)
        out = {
            "eval_random_return": jnp.mean(rnd.ret),
            "eval_random_goal_rate": jnp.mean(rnd.goal.astype(jnp.float32)),
            "eval_random_strike_rate": jnp.mean(rnd.strike.astype(jnp.float32)),
            "eval_random_steps": jnp.mean(rnd.steps.astype(jnp.float32)),
        }
        for i, name in enumerate(FIXED_NAMES):
            out[f"eval_{name}_return"] = fix.ret[i]
            out[f"eval_{name}_goal"] = fix.goal[i].astype(jnp.float32)
            out[f"eval_{name}_strike"] = fix.strike[i].astype(jnp.float32)
            out[f"eval_{name}_steps"] = fix.steps[i].astype(jnp.float32)
        out["mean_q"] = jnp.mean(value(net_params, eval_set.q_states))
        if val is not None:
            out["eval_validation_return"] = jnp.mean(both.ret[f:])
            out["eval_validation_goal_rate"] = jnp.mean(both.goal[f:].astype(jnp.float32))
        if oracle_count:
            out["eval_oracle_set_return"] = jnp.mean(rnd.ret[:oracle_count])
            out["eval_oracle_set_goal_rate"] = jnp.mean(
                rnd.goal[:oracle_count].astype(jnp.float32))
        return out

    return evaluate
