"""The Gymnasium ids and their registration, by entry-point strings: registering imports neither
face, so the package top level can register as soon as Gymnasium is imported."""

from __future__ import annotations

import gymnasium

from gdqn_jax.env.tasks import TASK_IDS

ENV_ID = "gdqn_jax/AirHockeyStrike-v0"
GOAL_ENV_ID = "gdqn_jax/AirHockeyGoal-v0"
# One id per named task (gdqn_jax.env.tasks): strike, moving, randomized.
TASK_ENV_IDS = {task: f"gdqn_jax/{name}" for task, name in TASK_IDS.items()}


def register_strike_env() -> None:
    """Register the striking tasks' ids with Gymnasium (idempotent), `gdqn_jax/AirHockeyStrike-v0`
    and the moving and randomized tasks. No TimeLimit: the env truncates itself at its own
    `max_steps_in_episode`."""
    for task, env_id in TASK_ENV_IDS.items():
        if env_id in gymnasium.registry:
            continue
        gymnasium.register(
            id=env_id,
            entry_point="gdqn_jax.wrappers.gym:AirHockeyStrikeGym",
            vector_entry_point="gdqn_jax.wrappers.gym_vector:AirHockeyStrikeVectorGym",
            max_episode_steps=None,
            kwargs={"task": task},
        )


def register_goal_env() -> None:
    """Register `gdqn_jax/AirHockeyGoal-v0` (idempotent; the env truncates itself)."""
    if GOAL_ENV_ID not in gymnasium.registry:
        gymnasium.register(id=GOAL_ENV_ID,
                           entry_point="gdqn_jax.wrappers.gym_goal:AirHockeyGoalGym",
                           max_episode_steps=None)


def register_envs() -> None:
    """Register both ids (idempotent)."""
    register_strike_env()
    register_goal_env()
