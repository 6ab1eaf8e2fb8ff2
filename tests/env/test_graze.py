"""A contact that imparts no impulse is not a strike.

Paper preset: mallet radius 2, puck radius 1, so the discs touch at a centre distance C = 3;
r_c = 50, r_time = 0.5, c = 100, e = 0.99, T = 0.05. The mallet at (-10, 0) moves at (8, 0)
under the zero action (index 12); the puck is at rest at (-9.75, h).

Exact tangent, h = 3: rel_pos = (0.25, 3), rel_vel = (-8, 0), so a = 64, b = -2, c = 0.0625 and
disc = b^2 - a c = 4 - 4 = 0 (every product exact in binary): the discs touch at tau = c / -b =
0.03125 with the mallet at (-9.75, 0), straight below the puck. The normal n = (0, 1) is
perpendicular to the mallet's velocity, the closing speed (v_m - v_p) . n is exactly 0, and the
puck receives no impulse.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gdqn_jax
from gdqn_jax import EnvState
from gdqn_jax.env import physics

ENV, PAPER = gdqn_jax.make(preset="paper")
STEP = jax.jit(ENV.step)
TOI = jax.jit(physics.time_of_impact)
ZERO = 12  # the (0, 0) action
F32 = jnp.float32


def _state(mallet, mallet_vel, puck, puck_vel=(0.0, 0.0), time=0):
    f = lambda v: jnp.asarray(v, F32)
    return EnvState(mallet_pos=f(mallet), mallet_vel=f(mallet_vel), puck_pos=f(puck),
                    puck_vel=f(puck_vel), time=jnp.asarray(time, jnp.int32))


def _step(state, action=ZERO):
    obs, new, reward, terminated, truncated, info = STEP(None, state, action, PAPER)
    return new, float(reward), bool(terminated), bool(truncated), info


def test_exact_tangent_touches_but_is_no_strike():
    state = _state((-10.0, 0.0), (8.0, 0.0), (-9.75, 3.0))
    # the geometry does find the contact: the discs touch at tau = 0.0625 / 2
    hit, tau = TOI(state.puck_pos - state.mallet_pos, state.puck_vel - state.mallet_vel,
                   F32(3.0), F32(0.05))
    assert bool(hit) and float(tau) == 0.03125
    new, reward, terminated, truncated, info = _step(state)
    assert not bool(info["strike"]) and not bool(info["goal"]) and not bool(info["wall"])
    assert not terminated and not truncated
    assert reward == -0.5  # the time penalty only, no r_c = 50
    # the mallet goes on through its whole step: x' = -10 + 0.05 * 8, v' = v (zero action)
    np.testing.assert_array_equal(np.asarray(new.mallet_pos), np.float32([-9.6, 0.0]))
    np.testing.assert_array_equal(np.asarray(new.mallet_vel), np.float32([8.0, 0.0]))
    # the puck has not moved
    np.testing.assert_array_equal(np.asarray(new.puck_pos), np.float32([-9.75, 3.0]))
    np.testing.assert_array_equal(np.asarray(new.puck_vel), np.float32([0.0, 0.0]))
    np.testing.assert_array_equal(np.asarray(info["puck_vel_after"]), np.float32([0.0, 0.0]))
    assert int(new.time) == 1


def test_after_a_graze_the_episode_goes_on_and_a_later_push_strikes():
    state = _state((-10.0, 0.0), (8.0, 0.0), (-9.75, 3.0))
    state, _, terminated, _, _ = _step(state)
    assert not terminated
    # the mallet has passed the puck: going on along x it never touches it again
    new, reward, terminated, _, info = _step(state)
    assert not bool(info["strike"]) and not terminated and reward == -0.5
    np.testing.assert_allclose(np.asarray(new.mallet_pos), [-9.2, 0.0], atol=1e-6)
    # the same mallet driven straight at the puck from below does strike it, head-on:
    # v' = (1 + e) 8 n with n = (0, 1)
    up = _state((-9.75, -0.25), (0.0, 8.0), (-9.75, 3.0))
    _, _, terminated, _, info = _step(up)
    assert bool(info["strike"]) and terminated
    np.testing.assert_allclose(np.asarray(info["puck_vel_after"]), [0.0, 15.92], atol=1e-5)


@pytest.mark.parametrize("mallet_vel", [(-8.0, 0.0), (0.0, 8.0), (0.0, 0.0)],
                         ids=["separating", "touching-tangent", "touching-at-rest"])
def test_receding_or_resting_contact_is_no_strike(mallet_vel):
    """The discs touch at the start of the step (puck 3 to the right of the mallet) and the mallet
    moves away, along the common tangent, or not at all: closing speed -8, 0, 0."""
    mallet = np.float32([-10.0, 0.0])
    state = _state(mallet, mallet_vel, (-7.0, 0.0))
    new, reward, terminated, truncated, info = _step(state)
    assert not bool(info["strike"]) and not terminated and not truncated
    assert reward == -0.5
    np.testing.assert_allclose(np.asarray(new.mallet_pos), mallet + 0.05 * np.float32(mallet_vel),
                               atol=1e-6)
    np.testing.assert_array_equal(np.asarray(new.puck_vel), np.float32([0.0, 0.0]))


def test_just_positive_contact_is_a_strike_with_the_closed_form_impulse():
    """h = 3 - 2^-20: the mallet clips the puck. The contact is at along-track gap
    g = sqrt(9 - h^2) = 0.0023921, n = (g, h) / 3, closing speed 8 g / 3 = 0.0063789 > 0, and the
    puck leaves at (1 + e) * 8 g / 3 * n (float64 here, float32 in the env)."""
    h = 3.0 - 2.0**-20
    g = math.sqrt(9.0 - h * h)
    closing = 8.0 * g / 3.0
    assert closing == pytest.approx(0.0063789, rel=1e-4)
    v_after = 1.99 * closing * np.array([g, h]) / 3.0
    state = _state((-10.0, 0.0), (8.0, 0.0), (-9.75, h))
    new, reward, terminated, truncated, info = _step(state)
    assert bool(info["strike"]) and terminated and not truncated
    np.testing.assert_allclose(np.asarray(info["puck_vel_after"]), v_after, rtol=2e-3)
    # it pays r_c: R = 50 + sign(V) V^2 + r_d - 0.5 with |V| <= |v_after| = 0.0127 and
    # 0 <= r_d <= c = 100
    speed2 = float(np.dot(v_after, v_after))
    assert 49.5 - speed2 <= reward <= 149.5 + speed2
