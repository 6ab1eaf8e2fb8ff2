"""The back-wall guard of a grid policy: the network's argmax over the actions after which full
braking still stops the mallet short of the wall behind it (the agent's end of the table).

A DAgger copy flies its teacher's time-optimal run-ups, which brake at the last step before the
back wall. One action a level short of the teacher's there leaves a state from which no action
stops in time, and the episode ends in the wall with no strike (docs/skills-results.md, "The
back wall"). The guard needs only the mallet's own state and its nominal kinematics (the grid's
accelerations, `max_accel`, `dt` and the mallet box), no puck and no impact model: what a
robot's joint-limit layer knows. It leaves the centre line and the side walls alone, where the
strike itself runs at full speed."""

from __future__ import annotations

import jax.numpy as jnp

from gdqn_jax.env.actions import action_grid
from gdqn_jax.env.params import EnvParams
from gdqn_jax.teachers.aimed import braking_distance

# The guard keeps this fraction of max_speed * dt clear of the wall: the float32 sums of a
# trajectory that brakes to exactly the wall can end a rounding error past it.
GUARD_TOL = 1e-3


def stopping_room(obs: jnp.ndarray, params: EnvParams) -> jnp.ndarray:
    """[A]: for an observation [8 or more] (the paper's first 8 terms), how far short of the
    back wall full braking stops the mallet after each grid action (negative: past it). On the
    env's discrete dynamics (`physics.integrate`): the step moves at the old velocity, then the
    velocity takes the action, then each braking step moves at the velocity it starts with."""
    x, vx = obs[0], obs[1]
    accel = action_grid(params)[:, 0]
    x1 = x + params.dt * vx
    v1 = jnp.clip(vx + params.dt * accel, -params.max_speed, params.max_speed)
    return x1 - braking_distance(-v1, params) - params.mallet_box[0][0]


def _safe(room: jnp.ndarray, params: EnvParams) -> jnp.ndarray:
    return room >= GUARD_TOL * params.max_speed * params.dt


def back_wall_safe(obs: jnp.ndarray, params: EnvParams) -> jnp.ndarray:
    """[A] bool: after each grid action, full braking still stops the mallet short of the back
    wall (by GUARD_TOL of a step at max_speed)."""
    return _safe(stopping_room(obs, params), params)


def _one(q, obs, params: EnvParams):
    room = stopping_room(obs, params)  # once per step: the safe set and the fallback read it
    safe = _safe(room, params)
    keep = jnp.where(jnp.any(safe), safe, room >= jnp.max(room))
    return jnp.argmax(jnp.where(keep, q, -jnp.inf)).astype(jnp.int32)


def guarded_argmax(q: jnp.ndarray, obs: jnp.ndarray, params: EnvParams) -> jnp.ndarray:
    """The argmax of q [..., A] over the actions `back_wall_safe` keeps at obs [..., n]; where
    it keeps none, over the actions that stop the mallet farthest from the wall (the hardest
    braking). int32 [...]."""
    one = lambda q1, o1: _one(q1, o1, params)
    return jnp.vectorize(one, signature="(a),(n)->()")(q, jnp.asarray(obs))
