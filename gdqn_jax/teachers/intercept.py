"""The intercepting teacher: the aimed teacher's strike, flown at where a moving puck will be.

The aimed teacher (`teachers.aimed`) plans for a puck at rest. For a moving puck this one
predicts the puck's free flight with the nominal model, its wall bounces included
(`physics.fly`), and looks for the strike time T at which the aimed plan for a puck at rest at
p(T) takes T to fly: T_{k+1} = E(p(T_k)) from T_0 = 0, `ITERATIONS` times (E: the plan's time to
go, `aimed.time_to_go`). It then flies the aimed controller at p(T), re-planning every step
from what it sees, so the prediction shortens as the strike nears. A puck at rest has
p(T) = p: the intercepting teacher is the aimed teacher.

What it does not model, by design (it is the nominal-model baseline the learned strikers must
beat): the puck's own velocity in the impact (the aim assumes a puck at rest), the world's motor
gain, restitution and command delay, and the observation noise (it plans from the observation).
A prediction past the puck's escape over the centre line is cut at the last moment it is still
in the agent's half.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp

from gdqn_jax.env import physics
from gdqn_jax.env.params import GRID_LEVELS, EnvParams
from gdqn_jax.env.state import state_from_obs
from gdqn_jax.teachers.aimed import aim, aimed_accel_levels, time_to_go

ITERATIONS = 3  # fixed-point steps T <- E(p(T)); the third moves T by under a step (tests)


def escape_time(puck_pos, puck_vel, params: EnvParams) -> jnp.ndarray:
    """When a free puck's centre reaches x = -puck_radius moving away, the last place a mallet
    can still meet it squarely; inf for a puck not heading there."""
    toward = puck_vel[0] > 1e-12
    t = (-params.puck_radius - puck_pos[0]) / jnp.where(toward, puck_vel[0], 1.0)
    return jnp.where(toward, jnp.maximum(t, 0.0), jnp.inf)


def intercept(state, params: EnvParams, goal_bonus=0.0, iterations: int = ITERATIONS,
              search: str = "grid"):
    """(p, theta, T): where the teacher will meet the puck, the aim there and when."""
    t_max = escape_time(state.puck_pos, state.puck_vel, params)
    t = jnp.zeros((), jnp.float32)
    p, theta = state.puck_pos, None
    for _ in range(iterations):
        p, _ = physics.fly(state.puck_pos, state.puck_vel, jnp.minimum(t, t_max), params)
        theta = aim(p, params, goal_bonus, search)
        t = time_to_go(state.replace(puck_pos=p), params, theta)
    # A puck that gets away before the chosen strike can be flown: chase it with the straight
    # strike along +x (the shortest run-up behind a receding puck) at its last reachable place.
    late = t > t_max
    p_last, _ = physics.fly(state.puck_pos, state.puck_vel, jnp.minimum(t_max, 1e3), params)
    p = jnp.where(late, p_last, p)
    theta = jnp.where(late, 0.0, theta)
    return p, theta, jnp.minimum(t, t_max)


@partial(jax.jit, static_argnames=("iterations", "search"))
def intercept_teacher_action(state, params: EnvParams, goal_bonus=0.0,
                             iterations: int = ITERATIONS, search: str = "grid") -> jnp.ndarray:
    """The intercepting teacher's grid action (int32 in [0, 25)) for an env state."""
    p, theta, _ = intercept(state, params, goal_bonus, iterations, search)
    at_rest = state.replace(puck_pos=p, puck_vel=jnp.zeros(2, jnp.float32))
    ix, iy, _ = aimed_accel_levels(at_rest, params, goal_bonus, theta)
    return (ix * GRID_LEVELS + iy).astype(jnp.int32)


def intercept_policy(params: EnvParams, goal_bonus=0.0):
    """The teacher as a policy of the observation alone (what it would see in a noisy world)."""
    return lambda obs: intercept_teacher_action(state_from_obs(obs), params, goal_bonus)
