"""The state of one table and the functions of it alone: the observation, a layout's start.

Kept apart from the env (`strike.py`) and its teachers (`aimed.py`), which all build on it.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
from flax import struct

from gdqn_jax.env.params import MAX_DELAY, EnvParams


@struct.dataclass
class World:
    """What one episode's world is beyond the nominal model (`EnvParams`), drawn at reset: the
    motor gain, the mallet-puck restitution, the command delay and the observation noise, and the
    commands chosen but not yet applied. A teacher that plans with the params does not see it."""

    gain: jnp.ndarray  # float32: the applied acceleration is gain * the clipped command
    restitution: jnp.ndarray  # float32: the mallet-puck e of this episode
    delay: jnp.ndarray  # int32 in [0, MAX_DELAY]: the command applied at t was chosen at t - delay
    pos_noise: jnp.ndarray  # float32: sd of the noise on the observed puck position
    vel_noise: jnp.ndarray  # float32: sd of the noise on the observed puck velocity
    seed: jnp.ndarray  # uint32: the observation noise at step t is drawn from key(seed), t
    queue: jnp.ndarray  # [MAX_DELAY, 2]: queue[i] is the command chosen i + 1 steps ago
    prev_vel: jnp.ndarray  # [2]: the mallet's velocity before the last step (0 at reset)


@struct.dataclass
class EnvState:
    mallet_pos: jnp.ndarray  # [2]
    mallet_vel: jnp.ndarray  # [2]
    puck_pos: jnp.ndarray  # [2]
    puck_vel: jnp.ndarray  # [2]
    time: jnp.ndarray  # int32 steps taken this episode
    # The episode's world. None: the nominal world of the params with the puck at rest until
    # the strike (today's task), stepped by the stationary program.
    world: World | None = None


def nominal_world(params: EnvParams, seed=0) -> World:
    """The world the params model: gain 1, the model's restitution, no delay, no noise."""
    zero = jnp.zeros((), jnp.float32)
    return World(
        gain=jnp.ones((), jnp.float32),
        restitution=jnp.asarray(params.restitution, jnp.float32),
        delay=jnp.zeros((), jnp.int32),
        pos_noise=zero,
        vel_noise=zero,
        seed=jnp.asarray(seed, jnp.uint32),
        queue=jnp.zeros((MAX_DELAY, 2), jnp.float32),
        prev_vel=jnp.zeros(2, jnp.float32),
    )


def _between(key, lo, hi):
    """U[lo, hi]; exactly lo when the range has zero width (the defaults' bits)."""
    return jnp.asarray(lo + jax.random.uniform(key, ()) * (hi - lo), jnp.float32)


def sample_world(key, params: EnvParams) -> World:
    """A world drawn from the params' ranges, each from its own key."""
    k_gain, k_e, k_delay, k_pos, k_vel, k_seed = jax.random.split(key, 6)
    delay = jax.random.randint(k_delay, (), params.delay_lo, params.delay_hi + 1, jnp.int32)
    return World(
        gain=_between(k_gain, params.gain_lo, params.gain_hi),
        restitution=_between(k_e, params.restitution_lo, params.restitution_hi),
        delay=delay,
        pos_noise=_between(k_pos, params.pos_noise_lo, params.pos_noise_hi),
        vel_noise=_between(k_vel, params.vel_noise_lo, params.vel_noise_hi),
        seed=jax.random.bits(k_seed, (), jnp.uint32),
        queue=jnp.zeros((MAX_DELAY, 2), jnp.float32),
        prev_vel=jnp.zeros(2, jnp.float32),
    )


def sample_puck_velocity(key, params: EnvParams) -> jnp.ndarray:
    """The puck's initial velocity: a speed U[puck_speed_lo, puck_speed_hi], a heading uniform
    on [0, 2 pi). Exactly zero (not -0.0) when the speed is zero."""
    k_speed, k_heading = jax.random.split(key)
    speed = _between(k_speed, params.puck_speed_lo, params.puck_speed_hi)
    heading = jax.random.uniform(k_heading, (), maxval=2.0 * jnp.pi)
    vel = speed * jnp.stack([jnp.cos(heading), jnp.sin(heading)])
    return jnp.where(speed > 0.0, vel, 0.0).astype(jnp.float32)


def _noise(state: EnvState) -> jnp.ndarray:
    """The observation noise of this step, [8] in the observation's order (mallet terms 0)."""
    w = state.world
    key = jax.random.fold_in(jax.random.key(w.seed), state.time)
    n = jax.random.normal(key, (4,), jnp.float32)
    p = w.pos_noise * n[:2]
    v = w.vel_noise * n[2:]
    zero = jnp.zeros((), jnp.float32)
    return jnp.stack([zero, zero, zero, zero, p[0], v[0], p[1], v[1]])


@jax.jit  # traced once per process, not at each of its many call sites
def observation(state: EnvState) -> jnp.ndarray:
    """What the agent sees: the paper's state vector, with the world's noise on the puck's terms
    (none in the nominal world: the noise is sd 0 times a draw, which leaves every bit)."""
    m, mv, p, pv = state.mallet_pos, state.mallet_vel, state.puck_pos, state.puck_vel
    obs = jnp.stack([m[0], mv[0], m[1], mv[1], p[0], pv[0], p[1], pv[1]]).astype(jnp.float32)
    if state.world is None:
        return obs
    return obs + _noise(state)


HISTORY_SIZE = 6  # `history`'s length


def history(state: EnvState) -> jnp.ndarray:
    """What a learner needs to tell the world's delay and gain from its own past, [6]: the last
    two commands it chose (queue[0], queue[1]) and the mallet's velocity before the last step.
    The velocity's change over the step is gain times the command applied, which is the last
    one chosen (no delay) or the one before (a step of delay). Zeros for a state with no world
    (a history env gives every state one: `StrikeEnv(history=True)`)."""
    w = state.world
    if w is None:
        return jnp.zeros(HISTORY_SIZE, jnp.float32)
    return jnp.concatenate([w.queue[0], w.queue[1], w.prev_vel]).astype(jnp.float32)


def state_at(params: EnvParams, puck_xy, puck_vel=None, world: World | None = None) -> EnvState:
    """The puck at puck_xy (at rest, or moving at puck_vel), the mallet at home at rest, in the
    given world. A puck at rest with no world given is today's stationary task: a state with no
    world, which steps the nominal world with the stationary program (`strike.transition`); a
    moving puck with no world given is in the nominal world."""
    puck_xy = jnp.asarray(puck_xy, jnp.float32)
    chex.assert_shape(puck_xy, (2,))
    zero = jnp.zeros(2, jnp.float32)
    moving = puck_vel is not None
    puck_vel = zero if puck_vel is None else jnp.asarray(puck_vel, jnp.float32)
    chex.assert_shape(puck_vel, (2,))
    return EnvState(
        mallet_pos=params.home.astype(jnp.float32),
        mallet_vel=zero,
        puck_pos=puck_xy,
        puck_vel=puck_vel,
        time=jnp.zeros((), jnp.int32),
        world=nominal_world(params) if world is None and moving else world,
    )


def sample_layout(key, params: EnvParams) -> jnp.ndarray:
    """A puck position drawn uniformly from the spawn box in the agent's half."""
    u = jax.random.uniform(key, (2,))
    lo = jnp.stack([params.spawn_x_lo, params.spawn_y_lo])
    hi = jnp.stack([params.spawn_x_hi, params.spawn_y_hi])
    return lo + u * (hi - lo)


def sample_state(key, params: EnvParams) -> EnvState:
    """A random episode start: the layout from `key` itself (today's draw, so a stationary task's
    layouts are unchanged), the puck's velocity and the world from keys folded out of it."""
    return state_at(params, sample_layout(key, params),
                    sample_puck_velocity(jax.random.fold_in(key, 1), params),
                    sample_world(jax.random.fold_in(key, 2), params))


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
