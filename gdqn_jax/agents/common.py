"""What every algorithm shares: the run's env, the trainer bundle the runner drives, the
per-chunk metrics and the helpers that summarise a chunk and run a whole training run. The static
settings, `TrainConfig`, are `gdqn_jax.agents.config`'s (re-exported here).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import chex
import jax
import jax.numpy as jnp

from gdqn_jax.agents.config import (  # noqa: F401  (re-exported: their home was this module)
    GROUPS,
    IMITATION,
    TEACHERS,
    EvalConfig,
    GuidanceConfig,
    LoopConfig,
    NetworkConfig,
    ReplayConfig,
    TaskConfig,
    TrainConfig,
)
from gdqn_jax.env import EnvParams


def make_env(config: TrainConfig):
    """(env, env_params) of a run: the striking env and its EnvParams, or with `goals` the
    goal-conditioned env and its GoalParams."""
    from gdqn_jax.env.goals import GoalStrikeEnv, goal_params, parse_goals
    from gdqn_jax.env.params import make_params
    from gdqn_jax.env.strike import StrikeEnv
    from gdqn_jax.env.tasks import is_stationary

    params = make_params(config.preset, **dict(config.env_overrides))
    if not config.task.goals:
        return StrikeEnv(config.preset, draws=not is_stationary(params),
                         history=config.task.history), params
    try:
        goals = parse_goals(config.task.goals, params)
    except ValueError as err:
        raise ValueError(f"TrainConfig.task.goals = {config.task.goals!r}: {err}") from None
    return GoalStrikeEnv(config.preset), goal_params(params, goals, config.task.goal_reward)


class ChunkMetrics(NamedTuple):
    """Per-chunk summaries (means over the chunk), all determined by the seed."""

    episodes: jax.Array  # finished in this chunk
    train_return: jax.Array  # mean return of the episodes finished (NaN-free: 0 if none)
    train_goal_rate: jax.Array
    loss: jax.Array
    first_bad_step: jax.Array  # env step of the first non-finite loss, -1 if none
    epsilon: jax.Array
    target_period: jax.Array
    target_copies: jax.Array


class Trainer(NamedTuple):
    """The compiled pieces of one training run (each for one seed: vmap them)."""

    config: TrainConfig
    env_params: EnvParams
    init: Any  # (key, hparams) -> TrainState
    run_chunk: Any  # (TrainState, hparams) -> (TrainState, ChunkMetrics)
    q_values: Any  # (params, obs[..., 8]) -> Q[..., 25]
    policy: Any  # (params, obs[8]) -> the greedy grid action (int)
    value: Any  # (params, obs[..., 8]) -> max_a Q
    continuous: bool = False  # the policy's actions are grid indices


def tree_select(pred, on_true, on_false):
    """`on_true` where `pred`, else `on_false`, leaf by leaf (both trees already computed)."""
    return jax.tree.map(lambda a, b: jnp.where(pred, a, b), on_true, on_false)


def summarize_chunk(out: dict) -> dict:
    """The algorithm-independent ChunkMetrics fields from a chunk's stacked per-step outputs
    (done, ret, goal, loss, learning, bad, step): means over the episodes finished and the
    updates made, with non-finite losses left out and the env step of the first one recorded."""
    n_done = jnp.sum(out["done"])
    n_learn = jnp.maximum(jnp.sum(out["learning"]), 1)
    first_bad = jnp.where(jnp.any(out["bad"]), out["step"][jnp.argmax(out["bad"])], -1)
    return dict(
        episodes=n_done,
        train_return=jnp.sum(jnp.where(out["done"], out["ret"], 0.0)) / jnp.maximum(n_done, 1),
        train_goal_rate=jnp.sum(out["done"] & out["goal"]) / jnp.maximum(n_done, 1),
        loss=jnp.sum(jnp.where(out["bad"], 0.0, out["loss"])) / n_learn,
        first_bad_step=first_bad.astype(jnp.int32),
    )


def whole_run(trainer: Trainer):
    """`run(key, hparams) -> (TrainState, ChunkMetrics per chunk)`: a trainer's whole run as one
    pure function (chunks under an outer scan), for one seed's hparams (vmap for many)."""

    def run(key, hp):
        chex.assert_rank(jax.tree.leaves(hp), 0)
        ts = trainer.init(key, hp)
        return jax.lax.scan(lambda c, _: trainer.run_chunk(c, hp), ts, None,
                            length=trainer.config.num_chunks)

    return run
