"""An upper bound on the best return from a layout, by relaxing the mallet's path to its end.

A strike's reward depends only on the contact normal n (unit, mallet to puck) and the mallet's
velocity v at the impact: the puck, at rest until then, leaves along n at (1 + e) (v . n) (ideal
impact) or e |v| (the authors' model), and where it crosses the goal line depends on n alone. So

    best return <= max_n [ R(n, the largest speed the mallet can have when it touches along n)
                           - r_time (K_min(n) + 1) ]

with two necessary conditions on the path, each axis on its own (the box walls are per axis):

- speed: an axis moving at speed u > 0 at the impact has accelerated from its last stop, which
  lay inside the box, so the contact point is at least D(u) = T sum_{m>=1} max(0, u - m T A)
  from the wall behind it (the discrete-time distance to reach u from rest at most A);
- time: from home at rest, an axis covers at most T sum_{k=0..K} min(k T A, v_max) by the impact
  in step K, which bounds the strike step from below.

The coupling of the axes (one path for both, the same strike step, no earlier touch) is dropped,
so the bound is loose where that coupling binds; it is exact in what it keeps. The maximum over
n is taken on a fine grid of angles (2^18 by default; the reward's slope in n makes the grid's
error well under 0.1 of a point in the paper preset).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from gdqn_jax.env import physics, rewards
from gdqn_jax.env.params import EnvParams


@struct.dataclass
class Bound:
    value: jnp.ndarray  # the bound on the return
    angle: jnp.ndarray  # the contact normal's angle (radians) that attains it
    speed: jnp.ndarray  # the puck's speed after the impact at that angle
    steps: jnp.ndarray  # the smallest episode length used for the time penalty there
    goal: jnp.ndarray  # the bounding strike at that angle is a goal


def _max_speed_from(distance, params: EnvParams):
    """The largest axis speed u <= v_max with D(u) <= distance (D: see the module docstring).

    With u = (q + f) T A, q an integer, f in [0, 1): D(u) = T^2 A (q f + q (q - 1) / 2), increasing
    in u, so the inverse is piecewise linear between u = q T A, where D = T^2 A q (q - 1) / 2."""
    step = params.dt * params.max_accel
    scaled = jnp.maximum(distance, 0.0) / (params.dt * step)  # D / (T^2 A)
    # The largest q with q (q - 1) / 2 <= scaled, then f from scaled = q f + q (q - 1) / 2.
    q = jnp.floor(0.5 + jnp.sqrt(0.25 + 2.0 * scaled))
    f = jnp.where(q > 0, (scaled - q * (q - 1) / 2) / jnp.maximum(q, 1.0), 1.0)
    u = (q + jnp.clip(f, 0.0, 1.0)) * step
    return jnp.minimum(u, params.max_speed)


def _min_strike_step(distance, params: EnvParams, max_steps: int):
    """The smallest K with T sum_{k=0..K} min(k T A, v_max) >= distance (max_steps if none)."""
    k = jnp.arange(max_steps)
    reach = params.dt * jnp.cumsum(jnp.minimum(k * params.dt * params.max_accel, params.max_speed))
    return jnp.minimum(jnp.sum(reach < distance), max_steps - 1)


def strike_upper_bound(params: EnvParams, puck_xy, max_steps: int,
                       num_angles: int = 1 << 18) -> Bound:
    """The bound for one layout (the puck at rest at puck_xy, the mallet at home at rest).

    max_steps: the episode length H (static). A layout from which no strike is possible has
    bound -r_time H (the episode runs out)."""
    puck = jnp.asarray(puck_xy, jnp.float32)
    theta = jnp.linspace(-jnp.pi, jnp.pi, num_angles, endpoint=False)
    n = jnp.stack([jnp.cos(theta), jnp.sin(theta)], axis=-1)  # [N, 2]
    contact = puck - (params.puck_radius + params.mallet_radius) * n
    lo, hi = params.mallet_box
    inside = jnp.all((contact >= lo) & (contact <= hi), axis=-1)
    # Per axis and direction of motion, the wall behind the mallet sets its top speed.
    up = _max_speed_from(contact - lo, params)  # moving towards +axis
    down = _max_speed_from(hi - contact, params)  # moving towards -axis
    closing = jnp.sum(jnp.where(n > 0, up, down) * jnp.abs(n), axis=-1)  # ideal: max v . n
    # Authors' model: the largest |v| among the sign patterns that approach the puck (v . n > 0).
    signs = jnp.array([[1.0, 1.0], [1.0, -1.0], [-1.0, 1.0], [-1.0, -1.0]])
    v = signs[None] * jnp.where(signs[None] > 0, up[:, None], down[:, None])  # [N, 4, 2]
    approaching = jnp.sum(v * n[:, None], axis=-1) > 0
    mallet_speed = jnp.max(jnp.where(approaching, jnp.linalg.norm(v, axis=-1), 0.0), axis=-1)
    fastest = jnp.where(params.impact_model == 1, params.restitution * mallet_speed,
                        (1.0 + params.restitution) * closing)

    def reward(direction, speed):
        vel = speed * direction
        cross = physics.goal_crossing(puck, vel, params)
        return rewards.strike_reward(vel, puck, cross, params), rewards.is_goal(cross, params)

    # The reward is monotone in the speed along a fixed n, so the best is at one of its ends.
    fast, goal = jax.vmap(reward)(n, fastest)
    slow, _ = jax.vmap(reward)(n, jnp.full_like(fastest, 1e-4))
    best = jnp.maximum(fast, slow)
    speed = jnp.where(fast >= slow, fastest, 0.0)
    home = params.home
    travel = jnp.max(jnp.abs(contact - home), axis=-1)
    k_min = jax.vmap(lambda d: _min_strike_step(d, params, max_steps))(travel)
    value = jnp.where(inside, best - params.time_penalty * (k_min + 1), -jnp.inf)
    i = jnp.argmax(value)
    no_strike = -params.time_penalty * max_steps
    return Bound(value=jnp.maximum(value[i], no_strike), angle=theta[i], speed=speed[i],
                 steps=k_min[i] + 1, goal=goal[i] & (fast[i] >= slow[i]))
