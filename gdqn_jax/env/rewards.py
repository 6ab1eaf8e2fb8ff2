"""Named reward terms of the paper's Section 4.2 and their sum.

R = r_c + sign(V) V^2 + r_d at a strike, 0 otherwise, minus r_time at every step.
"""

from __future__ import annotations

import jax.numpy as jnp

from gdqn_jax.env.params import EnvParams
from gdqn_jax.env.physics import Crossing

# EnvParams.bank = STRAIGHT: a direct shot whose accuracy term counts only with no side wall
# before the line (the paper's bank = 0 pays it whatever the path). The goal env's skill reward
# codes a direct goal so (`goals.with_goal`, docs/skills.md).
STRAIGHT = 2


def target_point(params: EnvParams) -> jnp.ndarray:
    """The aimed point on the goal line: (x_max, x_g), or for a bank shot its mirror image across
    the chosen side wall (where the puck's centre bounces), so that the straight line to it is
    the unfolded path of the bank shot."""
    wall = params.y_max - params.puck_radius
    mirrored = 2.0 * params.bank * wall - params.target_y
    y = jnp.where((params.bank == 0) | (params.bank == STRAIGHT), params.target_y, mirrored)
    return jnp.stack([params.x_max, y])


def speed_term(puck_vel, puck_pos, params: EnvParams) -> jnp.ndarray:
    """r_v = sign(V) V^2, V the puck's velocity projected on the unit vector towards the target."""
    direction = target_point(params) - puck_pos
    direction = direction / jnp.maximum(jnp.linalg.norm(direction), 1e-12)
    v = jnp.dot(puck_vel, direction)
    return jnp.sign(v) * v * v


def crossing_distance(cross: Crossing, params: EnvParams) -> jnp.ndarray:
    """|y* - x_g| on the goal line; 2 y_max (farther than any crossing) when the puck never gets
    there."""
    return jnp.where(cross.crosses, jnp.abs(cross.y - params.target_y), 2.0 * params.y_max)


def accuracy_term(cross: Crossing, params: EnvParams) -> jnp.ndarray:
    """r_d = c if |y* - x_g| <= w, else c exp(-d (|y* - x_g| - w)); 0 if the puck never reaches the
    line, and unless the path is the one params.bank asks for (`path_ok`)."""
    dist = crossing_distance(cross, params)
    r_d = params.accuracy_scale * jnp.exp(
        -params.accuracy_decay * jnp.maximum(dist - params.accuracy_window, 0.0)
    )
    return jnp.where(cross.crosses & path_ok(cross, params), r_d, 0.0)


def path_ok(cross: Crossing, params: EnvParams) -> jnp.ndarray:
    """The crossing's path is the one params.bank asks for: any (0, the paper's direct shot),
    off that side wall first (+1 / -1), or no side wall before the line (STRAIGHT)."""
    lenient = (params.bank == 0) | (cross.first_wall == params.bank)
    return jnp.where(params.bank == STRAIGHT, cross.first_wall == 0, lenient)


def is_goal(cross: Crossing, params: EnvParams) -> jnp.ndarray:
    """The puck passes cleanly through the mouth: |y*| <= goal_half_width - puck_radius."""
    return cross.crosses & (jnp.abs(cross.y) <= params.goal_half_width - params.puck_radius)


def strike_reward(puck_vel, puck_pos, cross: Crossing, params: EnvParams) -> jnp.ndarray:
    """R_terminal = r_c + r_v + r_d for a strike leaving the puck at puck_pos with puck_vel.
    With backward_strike_zero (the authors' code) a strike with v_x <= 0 pays nothing."""
    total = params.strike_bonus + speed_term(puck_vel, puck_pos, params) + accuracy_term(
        cross, params
    )
    backward = (params.backward_strike_zero == 1) & (puck_vel[0] <= 0.0)
    return jnp.where(backward, 0.0, total)


def step_reward(strike, puck_vel, puck_pos, cross: Crossing, params: EnvParams) -> jnp.ndarray:
    """The reward of one step: R_terminal on a strike, minus r_time always."""
    terminal = jnp.where(strike, strike_reward(puck_vel, puck_pos, cross, params), 0.0)
    return terminal - params.time_penalty
