"""The Gymnasium ids and their registration, by entry-point strings: registering imports neither
face, so the package top level can register as soon as Gymnasium is imported."""

from __future__ import annotations

import gymnasium

ENV_ID = "gdqn_jax/AirHockeyStrike-v0"
GOAL_ENV_ID = "gdqn_jax/AirHockeyGoal-v0"


def register_strike_env() -> None:
    """Register `gdqn_jax/AirHockeyStrike-v0` with Gymnasium (idempotent). No TimeLimit: the env
    truncates itself at its own `max_steps_in_episode`."""
    if ENV_ID in gymnasium.registry:
        return
    gymnasium.register(
        id=ENV_ID,
        entry_point="gdqn_jax.wrappers.gym:AirHockeyStrikeGym",
        vector_entry_point="gdqn_jax.wrappers.gym_vector:AirHockeyStrikeVectorGym",
        max_episode_steps=None,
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
