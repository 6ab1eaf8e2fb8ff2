"""Exploration: epsilon-greedy and the Ornstein-Uhlenbeck noise of the paper's local exploration.

The OU process is the Euler-Maruyama discretisation of dx = theta (mu - x) dt + sigma dW:

    x_{t+1} = x_t + theta (mu - x_t) dt + sigma sqrt(dt) eps_t,    eps_t ~ N(0, I).

It is mean-REVERTING: E[x_t] = mu + (1 - theta dt)^t (x_0 - mu). The authors' code updated
x += theta (x - mu) dt, which repels from mu and makes the noise drift away without bound; that
sign is not reproduced. Their driving noise was N(0, 0.3^2) rather than N(0, 1), i.e. their
sigma = 50 corresponds to sigma = 0.3 * 50 = 15 here. theta, sigma, dt and mu may be traced
arrays (hyper-parameters vmapped over); a stable process needs 0 < theta dt < 2.
"""

import chex
import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class OUState:
    """x: the current noise value, float32, any shape (e.g. [2] for a 2-axis acceleration)."""

    x: jax.Array


def ou_init(shape: tuple[int, ...] | int, x0: float | jax.Array = 0.0) -> OUState:
    """A fresh process at x0 (default 0); reset at the start of every episode."""
    shape = (shape,) if isinstance(shape, int) else tuple(shape)
    return OUState(x=jnp.broadcast_to(jnp.asarray(x0, jnp.float32), shape))


def ou_step(
    state: OUState,
    key: jax.Array,
    theta: float | jax.Array,
    sigma: float | jax.Array,
    dt: float | jax.Array,
    mu: float | jax.Array = 0.0,
    repel: bool | jax.Array = False,
) -> OUState:
    """One Euler-Maruyama step x <- x + theta (mu - x) dt + sigma sqrt(dt) N(0, 1).

    `repel` (may be traced) flips the drift to the authors' x <- x + theta (x - mu) dt + ...,
    which pushes the noise away from mu, so it grows like (1 + theta dt)^t: offered to replicate
    their runs, never as the default. Returns the new state; its `.x` is the noise to add.
    """
    x = state.x
    noise = jax.random.normal(key, x.shape, x.dtype)
    pull = jnp.where(jnp.asarray(repel, bool), x - mu, mu - x)
    x = x + theta * pull * dt + sigma * jnp.sqrt(dt) * noise
    return OUState(x=x.astype(state.x.dtype))


def ou_stationary_variance(
    theta: float | jax.Array, sigma: float | jax.Array, dt: float | jax.Array
) -> jax.Array:
    """The exact stationary variance of the discretised process `ou_step` (per component).

    With a = 1 - theta dt, x_{t+1} - mu = a (x_t - mu) + sigma sqrt(dt) eps_t is an AR(1)
    process whose stationary variance is

        sigma^2 dt / (1 - (1 - theta dt)^2) = sigma^2 / (theta (2 - theta dt)),

    valid for 0 < theta dt < 2; it tends to the continuous-time sigma^2 / (2 theta) as dt -> 0.
    The right-hand form is used because it does not cancel catastrophically for small dt.
    """
    theta = jnp.asarray(theta, jnp.float32)
    return jnp.asarray(sigma, jnp.float32) ** 2 / (theta * (2.0 - theta * dt))


def epsilon_greedy(key: jax.Array, q_values: jax.Array, epsilon: float | jax.Array) -> jax.Array:
    """With probability epsilon a uniform random action, else argmax q_values (first on ties).

    q_values: [num_actions] for one state (vmap for a batch). Returns an int32 scalar. The
    random draw may coincide with the greedy action, so P(greedy) = 1 - epsilon + epsilon / A.
    """
    chex.assert_rank(q_values, 1)
    explore_key, action_key = jax.random.split(key)
    greedy = jnp.argmax(q_values).astype(jnp.int32)
    random_action = jax.random.randint(action_key, (), 0, q_values.shape[0], dtype=jnp.int32)
    explore = jax.random.uniform(explore_key) < epsilon
    return jnp.where(explore, random_action, greedy)
