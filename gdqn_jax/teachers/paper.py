"""The guidance policy of the paper's Section 4.5: head for the puck at top speed."""

from __future__ import annotations

import jax.numpy as jnp

from gdqn_jax.env.actions import project
from gdqn_jax.env.params import EnvParams
from gdqn_jax.env.state import EnvState


def _unit(v):
    norm = jnp.linalg.norm(v)
    return jnp.where(norm > 1e-12, v / jnp.where(norm > 1e-12, norm, 1.0), 0.0)


def teacher_accel(mallet_pos, mallet_vel, puck_pos, params: EnvParams) -> jnp.ndarray:
    """V_next = MaxVelocity (P_puck - P_agent) / |.|;  a = MaxForce u((V_next - V_agent) / dt).

    Returns the continuous acceleration [2]; zero where a direction is undefined."""
    v_next = _unit(puck_pos - mallet_pos) * params.max_speed
    return _unit((v_next - mallet_vel) / params.dt) * params.max_accel


def teacher_grid_action(mallet_pos, mallet_vel, puck_pos, params: EnvParams) -> jnp.ndarray:
    """The teacher's acceleration projected onto the grid, P_A{pi(s)} (int32)."""
    return project(teacher_accel(mallet_pos, mallet_vel, puck_pos, params), params)


def teacher_action(state: EnvState, params: EnvParams) -> jnp.ndarray:
    """The paper's teacher at a state of the striking env: `teacher_grid_action` (int32)."""
    return teacher_grid_action(state.mallet_pos, state.mallet_vel, state.puck_pos, params)
