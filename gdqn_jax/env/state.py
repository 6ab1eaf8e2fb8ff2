"""The state of one table and the functions of it alone: the observation, a layout's start.

Kept apart from the env (`strike.py`) and its teachers (`aimed.py`), which all build on it.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
from flax import struct

from gdqn_jax.env.params import EnvParams


@struct.dataclass
class EnvState:
    mallet_pos: jnp.ndarray  # [2]
    mallet_vel: jnp.ndarray  # [2]
    puck_pos: jnp.ndarray  # [2]
    puck_vel: jnp.ndarray  # [2]
    time: jnp.ndarray  # int32 steps taken this episode


@jax.jit  # traced once per process, not at each of its many call sites
def observation(state: EnvState) -> jnp.ndarray:
    m, mv, p, pv = state.mallet_pos, state.mallet_vel, state.puck_pos, state.puck_vel
    return jnp.stack([m[0], mv[0], m[1], mv[1], p[0], pv[0], p[1], pv[1]]).astype(jnp.float32)


def state_at(params: EnvParams, puck_xy) -> EnvState:
    """The puck at rest at puck_xy, the mallet at home at rest."""
    puck_xy = jnp.asarray(puck_xy, jnp.float32)
    chex.assert_shape(puck_xy, (2,))
    zero = jnp.zeros(2, jnp.float32)
    return EnvState(
        mallet_pos=params.home.astype(jnp.float32),
        mallet_vel=zero,
        puck_pos=puck_xy,
        puck_vel=zero,
        time=jnp.zeros((), jnp.int32),
    )


def sample_layout(key, params: EnvParams) -> jnp.ndarray:
    """A puck position drawn uniformly from the spawn box in the agent's half."""
    u = jax.random.uniform(key, (2,))
    lo = jnp.stack([params.spawn_x_lo, params.spawn_y_lo])
    hi = jnp.stack([params.spawn_x_hi, params.spawn_y_hi])
    return lo + u * (hi - lo)


def state_from_obs(obs):
    """The EnvState of an observation [m_x, m_vx, m_y, m_vy, p_x, p_vx, p_y, p_vy] (time 0: the
    policy does not use it)."""
    obs = jnp.asarray(obs, jnp.float32)
    return EnvState(
        mallet_pos=jnp.stack([obs[0], obs[2]]),
        mallet_vel=jnp.stack([obs[1], obs[3]]),
        puck_pos=jnp.stack([obs[4], obs[6]]),
        puck_vel=jnp.stack([obs[5], obs[7]]),
        time=jnp.zeros((), jnp.int32),
    )
