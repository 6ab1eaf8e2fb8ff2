"""Physics: the paper's integrator, the limits, time of impact, the impulse, wall bounces, the
puck's path to the goal line, and no tunnelling at top speed in either preset.

Every expected number is computed by hand (written out below), never with the code under test.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

import gdqn_jax
from gdqn_jax import EnvState
from gdqn_jax.env import physics

ENV, PAPER = gdqn_jax.make(preset="paper")
_, SI = gdqn_jax.make(preset="si")
F32 = jnp.float32

INTEGRATE = jax.jit(physics.integrate)
TOI = jax.jit(physics.time_of_impact)
IMPACT = jax.jit(physics.impact)
FLY_1D = jax.jit(physics.fly_1d)
FLY = jax.jit(physics.fly)
CROSS = jax.jit(physics.goal_crossing)
STEP_ACCEL = jax.jit(ENV.step_accel)
TOI_BATCH = jax.jit(jax.vmap(physics.time_of_impact, in_axes=(0, 0, None, None)))
STEP_ACCEL_BATCH = jax.jit(jax.vmap(ENV.step_accel, in_axes=(None, 0, None, None)))

HYP = settings(deadline=None, max_examples=150, suppress_health_check=[HealthCheck.too_slow])


def a32(*v):
    return jnp.asarray(v, F32)


def _state(mallet, mallet_vel, puck, puck_vel=(0.0, 0.0)):
    f = lambda v: jnp.asarray(v, F32)
    return EnvState(mallet_pos=f(mallet), mallet_vel=f(mallet_vel), puck_pos=f(puck),
                    puck_vel=f(puck_vel), time=jnp.zeros((), jnp.int32))


# ----------------------------------------------------------------------------- integrator


def test_one_step_from_rest_keeps_position_and_gives_velocity_T_a():
    pos, vel = INTEGRATE(a32(-17.0, 0.0), a32(0.0, 0.0), a32(10.0, -5.0), PAPER)
    np.testing.assert_array_equal(np.asarray(pos), [-17.0, 0.0])  # x' = x + T * 0, exactly
    np.testing.assert_allclose(np.asarray(vel), [0.5, -0.25], rtol=1e-6)  # T a = 0.05 (10, -5)


def test_one_step_is_the_papers_matrix_not_semi_implicit():
    # x' = x + T v = (1 + 0.05 * 3, 2 + 0.05 * -4) = (1.15, 1.8); v' = v + T a = (3.1, -3.7).
    # A semi-implicit integrator would give x' = x + T v' = (1.155, 1.815).
    pos, vel = INTEGRATE(a32(1.0, 2.0), a32(3.0, -4.0), a32(2.0, 6.0), PAPER)
    np.testing.assert_allclose(np.asarray(pos), [1.15, 1.8], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(vel), [3.1, -3.7], rtol=1e-6)


def test_acceleration_is_clipped_per_axis():
    # a = (100, -3) -> (10, -3): v' = 0.05 (10, -3) = (0.5, -0.15)
    _, vel = INTEGRATE(a32(0.0, 0.0), a32(0.0, 0.0), a32(100.0, -3.0), PAPER)
    np.testing.assert_allclose(np.asarray(vel), [0.5, -0.15], rtol=1e-6)
    # a = (10, 10) is legal on both axes (a component clip, not a norm clip to 10 / sqrt 2)
    _, vel = INTEGRATE(a32(0.0, 0.0), a32(0.0, 0.0), a32(10.0, 10.0), PAPER)
    np.testing.assert_allclose(np.asarray(vel), [0.5, 0.5], rtol=1e-6)
    # si: max_accel 10 m/s^2 too: a = (-30, 30) -> (-10, 10) -> v' = (-0.5, 0.5)
    _, vel = INTEGRATE(a32(0.0, 0.0), a32(0.0, 0.0), a32(-30.0, 30.0), SI)
    np.testing.assert_allclose(np.asarray(vel), [-0.5, 0.5], rtol=1e-6)


def test_speed_is_clipped_per_axis():
    # (9.9, -9.9) + 0.05 (10, -10) = (10.4, -10.4) -> (10, -10), not scaled to norm 10
    pos, vel = INTEGRATE(a32(0.0, 0.0), a32(9.9, -9.9), a32(10.0, -10.0), PAPER)
    np.testing.assert_allclose(np.asarray(vel), [10.0, -10.0], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(pos), [0.495, -0.495], rtol=1e-6)
    # si: top speed 2 m/s per axis: (1.9, 2.0) + 0.05 (10, 10) -> (2, 2)
    _, vel = INTEGRATE(a32(0.0, 0.0), a32(1.9, 2.0), a32(10.0, 10.0), SI)
    np.testing.assert_allclose(np.asarray(vel), [2.0, 2.0], rtol=1e-6)


# ----------------------------------------------------------------------------- time of impact


def _toi(rel_pos, rel_vel, contact=3.0, horizon=0.05):
    hit, tau = TOI(a32(*rel_pos), a32(*rel_vel), F32(contact), F32(horizon))
    return bool(hit), float(tau)


def test_toi_head_on():
    # gap 3.25 - 3 = 0.25 closed at 10 -> tau = 0.025
    hit, tau = _toi((3.25, 0.0), (-10.0, 0.0))
    assert hit and tau == pytest.approx(0.025, abs=1e-7)


def test_toi_oblique_with_a_known_offset():
    # puck offset 1.8 across: contact when the along-track gap is sqrt(9 - 1.8^2) = 2.4,
    # so from 2.65 at speed 10: tau = 0.25 / 10 = 0.025
    hit, tau = _toi((2.65, 1.8), (-10.0, 0.0))
    assert hit and tau == pytest.approx(0.025, abs=1e-6)


def test_toi_miss_by_a_hair_and_hit_by_a_hair():
    assert _toi((0.5, 3.0005), (-10.0, 0.0)) == (False, pytest.approx(0.05))
    # offset 2.999: contact at along-track gap sqrt(9 - 2.999^2) = sqrt(0.005999) = 0.0774532
    # tau = (0.5 - 0.0774532) / 10 = 0.0422547
    hit, tau = _toi((0.5, 2.999), (-10.0, 0.0))
    assert hit and tau == pytest.approx(0.0422547, abs=2e-6)


def test_toi_exact_graze_is_a_hit():
    # offset exactly 3 (tangent): b = -2.5, a = 100, c = 0.0625, disc = 6.25 - 6.25 = 0
    # (all exact in binary): tau = c / -b = 0.025
    hit, tau = _toi((0.25, 3.0), (-10.0, 0.0))
    assert hit and tau == pytest.approx(0.025, abs=1e-7)


def test_toi_already_touching():
    assert _toi((3.0, 0.0), (10.0, 0.0))[0] is False  # touching and separating
    assert _toi((3.0, 0.0), (0.0, 10.0))[0] is False  # touching, moving tangentially
    assert _toi((3.0, 0.0), (0.0, 0.0))[0] is False  # touching, at rest
    assert _toi((3.0, 0.0), (-1.0, 0.0)) == (True, 0.0)  # touching and approaching
    assert _toi((2.0, 1.0), (-1.0, 0.0)) == (True, 0.0)  # overlapping and approaching
    assert _toi((2.0, 1.0), (1.0, 0.0))[0] is False  # overlapping and separating


def test_toi_beyond_the_horizon_and_moving_away():
    assert _toi((3.6, 0.0), (-10.0, 0.0))[0] is False  # contact at tau = 0.06 > 0.05
    hit, tau = _toi((3.5, 0.0), (-10.0, 0.0))  # contact exactly at the horizon, 0.05
    assert hit and tau == pytest.approx(0.05, abs=1e-7)
    assert _toi((-3.5, 0.0), (-10.0, 0.0))[0] is False  # behind and moving away


def test_toi_concentric_and_zero_velocity_are_finite():
    for rel_pos, rel_vel in [((0.0, 0.0), (0.0, 0.0)), ((0.0, 0.0), (-10.0, 0.0)),
                             ((5.0, 0.0), (0.0, 0.0))]:
        hit, tau = TOI(a32(*rel_pos), a32(*rel_vel), F32(3.0), F32(0.05))
        assert np.isfinite(float(tau))


# ----------------------------------------------------------------------------- the impulse


@pytest.mark.parametrize("e", [0.0, 0.5, 0.8, 0.99, 1.0])
def test_head_on_strike_of_a_stationary_puck_gives_1_plus_e_v(e):
    params = PAPER.replace(restitution=F32(e))
    v = IMPACT(a32(10.0, 0.0), a32(0.0, 0.0), a32(3.0, 0.0), params)
    np.testing.assert_allclose(np.asarray(v), [(1 + e) * 10.0, 0.0], rtol=1e-6, atol=1e-6)
    # and diagonally: v_m = (6, 8) along n = (0.6, 0.8) -> (1 + e) (6, 8)
    v = IMPACT(a32(6.0, 8.0), a32(0.0, 0.0), a32(0.3, 0.4), params)
    np.testing.assert_allclose(np.asarray(v), [(1 + e) * 6.0, (1 + e) * 8.0], rtol=1e-6)


def test_oblique_strike_impulse_is_along_n_with_the_hand_magnitude():
    # v_m = (10, 0), n = (0.8, 0.6): closing = 8, |dv| = 1.99 * 8 = 15.92,
    # v' = 15.92 (0.8, 0.6) = (12.736, 9.552)
    v = IMPACT(a32(10.0, 0.0), a32(0.0, 0.0), a32(2.4, 1.8), PAPER)
    np.testing.assert_allclose(np.asarray(v), [12.736, 9.552], rtol=1e-6)
    # a moving puck: v_p = (1, -2), closing = (9, 2) . (0.8, 0.6) = 8.4, |dv| = 1.99 * 8.4 = 16.716
    # v' = (1, -2) + 16.716 (0.8, 0.6) = (14.3728, 8.0296)
    v = IMPACT(a32(10.0, 0.0), a32(1.0, -2.0), a32(2.4, 1.8), PAPER)
    np.testing.assert_allclose(np.asarray(v), [14.3728, 8.0296], rtol=1e-6)


def test_no_impulse_when_already_separating():
    v = IMPACT(a32(1.0, 0.0), a32(5.0, 1.0), a32(1.0, 0.0), PAPER)
    np.testing.assert_allclose(np.asarray(v), [5.0, 1.0], rtol=1e-6)


def test_authors_impact_model_is_e_times_mallet_speed_along_n():
    params = PAPER.replace(impact_model=F32(1.0))
    # |v_m| = 10, n = (0.8, 0.6): v' = 0.99 * 10 (0.8, 0.6) = (7.92, 5.94), whatever the angle
    v = IMPACT(a32(10.0, 0.0), a32(0.0, 0.0), a32(2.4, 1.8), params)
    np.testing.assert_allclose(np.asarray(v), [7.92, 5.94], rtol=1e-6)


def test_zero_normal_gives_no_nan():
    v = IMPACT(a32(10.0, 0.0), a32(0.0, 0.0), a32(0.0, 0.0), PAPER)
    assert np.all(np.isfinite(np.asarray(v)))


vec = st.tuples(st.floats(-30, 30), st.floats(-30, 30))
unit_angle = st.floats(0, 2 * math.pi)


@HYP
@given(v_m=vec, v_p=vec, angle=unit_angle, e=st.floats(0, 1), scale=st.floats(0.05, 5))
@example(v_m=(10.0, 0.0), v_p=(0.0, 0.0), angle=math.pi, e=0.99, scale=3.0)  # mallet behind
@example(v_m=(0.0, 0.0), v_p=(-5.0, 0.0), angle=0.0, e=1.0, scale=3.0)  # puck runs into it
def test_impulse_never_pulls_the_puck_towards_the_mallet(v_m, v_p, angle, e, scale):
    n = np.array([math.cos(angle), math.sin(angle)])
    params = PAPER.replace(restitution=F32(e))
    v_new = np.asarray(IMPACT(a32(*v_m), a32(*v_p), jnp.asarray(scale * n, F32), params),
                       np.float64)
    dv = v_new - np.asarray(v_p)
    tol = 1e-5 * (1 + np.abs(v_m).max() + np.abs(v_p).max())
    assert dv @ n >= -tol  # the impulse pushes along +n (mallet -> puck)
    assert abs(dv @ np.array([-n[1], n[0]])) <= tol  # and only along n (frictionless)
    # afterwards the two do not approach along n
    assert (v_new - np.asarray(v_m)) @ n >= -tol


# ----------------------------------------------------------------------------- walls


def _ref_fly_1d(x, v, t, lo, hi, e):
    """Event-driven reference in float64: fly to the next wall, bounce with v <- -e v, repeat."""
    bounces = 0
    last_event = 0.0
    elapsed = 0.0
    while True:
        if v == 0.0:
            return x, 0.0, bounces, last_event, math.inf
        wall = hi if v > 0 else lo
        t_wall = (wall - x) / v
        if t_wall > t:
            return x + v * t, v, bounces, elapsed, elapsed + t_wall
        x, t, v = wall, t - t_wall, -e * v
        elapsed += t_wall
        last_event = elapsed
        bounces += 1
        assert bounces < 100_000


def _check_fly_1d(x, v, t, e, lo=-9.0, hi=9.0):
    x, v, t, e = (float(np.float32(z)) for z in (x, v, t, e))  # what the float32 code sees
    rx, rv, rk, t_last, t_next = _ref_fly_1d(x, v, t, lo, hi, e)
    cx, cv, ck = (np.asarray(z, np.float64) for z in
                  FLY_1D(F32(x), F32(v), F32(t), F32(lo), F32(hi), F32(e)))
    width = hi - lo
    assert abs(cx - rx) <= 1e-4 * width + 1e-4 * abs(rx), (cx, rx)
    assert lo - 1e-4 * width <= cx <= hi + 1e-4 * width
    # the velocity and the bounce count jump at a bounce: compare them away from those instants
    # (t itself is rounded to float32)
    near_event = min(t - t_last, t_next - t) <= 1e-4 * max(t, 1e-3)
    at_rest = abs(v) < 1e-9  # below the code's guard a speed counts as zero
    if not near_event and not at_rest:
        assert abs(cv - rv) <= 1e-4 * abs(v) + 1e-5, (cv, rv)
        assert int(ck) == rk, (int(ck), rk)


@settings(deadline=None, max_examples=300)
@given(x=st.floats(-9, 9), v=st.one_of(st.floats(-60, 60), st.just(0.0)), t=st.floats(0, 5),
       e=st.one_of(st.floats(0, 1), st.floats(0.999, 1), st.sampled_from([0.0, 1.0])))
@example(x=0.0, v=10.0, t=1.0, e=0.5)
@example(x=0.0, v=0.0, t=3.0, e=0.99)
@example(x=9.0, v=5.0, t=1.0, e=1.0)  # starting on the wall, moving into it
@example(x=-3.0, v=-60.0, t=5.0, e=0.0)  # sticks to the wall
@example(x=1.0, v=60.0, t=5.0, e=1.0)  # 16 elastic bounces
@example(x=1.0, v=60.0, t=5.0, e=0.99)
@example(x=4.0, v=1.0, t=4.999999999999998, e=0.0)  # t rounds onto the bounce in float32
@example(x=9.0, v=6.0e-301, t=1.0, e=0.0)  # a speed that is zero in float32
@example(x=0.0, v=50.0, t=5.0, e=0.9999)  # near-elastic: 14 bounces
def test_fly_1d_matches_an_event_driven_reference(x, v, t, e):
    _check_fly_1d(x, v, t, e)


@pytest.mark.parametrize("e", [0.999, 0.9999, 0.99999, 0.9999989, 0.999999])
def test_fly_1d_near_elastic_precision(e):
    """x = 0, v = 50 over 5 time units on [-9, 9]: 14 bounces. (e^-m - 1) / (1 - e) cancels in
    float32 near e = 1 (errors of ~1e-3 of the width at e = 0.9999): expm1 must be used."""
    _check_fly_1d(0.0, 50.0, 5.0, e)
    _check_fly_1d(-8.0, -60.0, 5.0, e)


def test_fly_1d_one_bounce_by_hand():
    # from 0 at +10 on [-9, 9]: the wall at t = 0.9, then 0.1 at 10 e = 5 back: x = 8.5, v = -5
    x, v, k = FLY_1D(F32(0.0), F32(10.0), F32(1.0), F32(-9.0), F32(9.0), F32(0.5))
    assert (float(x), float(v), int(k)) == (pytest.approx(8.5, abs=1e-5), pytest.approx(-5.0), 1)
    # e = 0: the puck stops on the wall
    x, v, k = FLY_1D(F32(0.0), F32(10.0), F32(1.0), F32(-9.0), F32(9.0), F32(0.0))
    assert float(x) == pytest.approx(9.0, abs=1e-4) and abs(float(v)) <= 1e-4


@pytest.mark.parametrize("e", [0.0, 0.5, 0.99, 1.0])
def test_wall_bounce_mirrors_the_normal_velocity_scaled_by_e(e):
    params = PAPER.replace(wall_restitution=F32(e))
    # the puck centre box is x in [-19, 19], y in [-9, 9].
    # opponent's end: from (18, 0) at (5, 3) the wall x = 19 is reached at t = 0.2; at t = 0.4
    # x = 19 - 0.2 * 5 e, vx = -5 e, while y = 0.4 * 3 = 1.2 and vy = 3 are untouched
    pos, vel = FLY(a32(18.0, 0.0), a32(5.0, 3.0), F32(0.4), params)
    np.testing.assert_allclose(np.asarray(pos), [19.0 - e * 1.0, 1.2], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.asarray(vel), [-5.0 * e, 3.0], rtol=1e-5, atol=1e-5)
    # side wall y = -9: from (0, -8) at (2, -4): wall at t = 0.25; at t = 0.5: y = -9 + 0.25 * 4 e
    pos, vel = FLY(a32(0.0, -8.0), a32(2.0, -4.0), F32(0.5), params)
    np.testing.assert_allclose(np.asarray(pos), [1.0, -9.0 + e * 1.0], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.asarray(vel), [2.0, 4.0 * e], rtol=1e-5, atol=1e-5)


def test_wall_bounce_si():
    # si: centre box y in [-0.519 + 0.03165, ...] = [-0.48735, 0.48735]; from y = 0.4 at vy = 1,
    # wall at t = 0.08735; at t = 0.1 y = 0.48735 - 0.01265 * 0.85 = 0.4765975, vy = -0.85
    pos, vel = FLY(a32(0.0, 0.4), a32(0.0, 1.0), F32(0.1), SI)
    np.testing.assert_allclose(np.asarray(pos), [0.0, 0.4765975], atol=1e-6)
    np.testing.assert_allclose(np.asarray(vel), [0.0, -0.85], atol=1e-6)


# ----------------------------------------------------------------------------- goal crossing


def _cross(pos, vel, params=PAPER):
    c = CROSS(a32(*pos), a32(*vel), params)
    return (bool(c.crosses), float(c.y), int(c.side_bounces), float(c.first_wall), float(c.time))


def test_straight_shot_crossing():
    # the centre reaches x = 20 - 1 = 19: from (-5, 0) at (19.9, 0): t = 24 / 19.9, y = 0
    crosses, y, k, first, t = _cross((-5.0, 0.0), (19.9, 0.0))
    assert crosses and y == pytest.approx(0.0, abs=1e-6) and k == 0 and first == 0.0
    assert t == pytest.approx(24 / 19.9, rel=1e-6)
    # oblique, no wall: from (-5, 0) at (12, 3): t = 2, y = 6
    crosses, y, k, first, t = _cross((-5.0, 0.0), (12.0, 3.0))
    assert crosses and y == pytest.approx(6.0, abs=1e-5) and k == 0 and first == 0.0
    assert t == pytest.approx(2.0, rel=1e-6)


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_bank_shot_crossing_by_unfolding(side):
    """From (-5, 0) aimed at the mirror image of (19, 0) across the centre's wall y = +-9, i.e.
    at (19, +-18): direction (24, +-18) = 10 (0.8, +-0.6); velocity (8, +-6).
    Time to the line 24 / 8 = 3; the wall at 9 / 6 = 1.5, then 1.5 back at 6 e:
      e = 1:    y* = +-(9 - 6 * 1.5)        = 0
      e = 0.99: y* = +-(9 - 0.99 * 6 * 1.5) = +-(9 - 8.91) = +-0.09
    """
    elastic = PAPER.replace(wall_restitution=F32(1.0))
    crosses, y, k, first, t = _cross((-5.0, 0.0), (8.0, side * 6.0), elastic)
    assert crosses and y == pytest.approx(0.0, abs=1e-5) and k == 1 and first == side
    assert t == pytest.approx(3.0, rel=1e-6)
    crosses, y, k, first, t = _cross((-5.0, 0.0), (8.0, side * 6.0), PAPER)
    assert crosses and y == pytest.approx(side * 0.09, abs=1e-5) and k == 1 and first == side


def test_two_bank_crossing():
    """From (-5, 0) at (4, 6): t* = 24 / 4 = 6. Top wall at 1.5; e = 0.99: then 18 / 5.94 to the
    bottom wall (t = 1.5 + 3.0303... = 4.5303...), then up at 5.8806 for 6 - 4.5303... :
    y* = -9 + 0.99^2 * 6 * (6 - 1.5 - 18 / 5.94) = -9 + 5.8806 * 1.469697 = -0.357270"""
    crosses, y, k, first, _ = _cross((-5.0, 0.0), (4.0, 6.0))
    assert crosses and k == 2 and first == 1.0
    assert y == pytest.approx(-9 + 0.99**2 * 6 * (6 - 1.5 - 18 / 5.94), abs=1e-4)
    assert y == pytest.approx(-0.357270, abs=1e-4)


def test_si_bank_crossing():
    """si: centre line x = 0.974 - 0.03165 = 0.94235, side wall at y = 0.48735.
    From (-0.2435, 0) at (2, 1): t* = 1.18585 / 2 = 0.592925; wall at 0.48735;
    y* = 0.48735 - 0.85 * (0.592925 - 0.48735) = 0.48735 - 0.08973875 = 0.39761125"""
    crosses, y, k, first, _ = _cross((-0.2435, 0.0), (2.0, 1.0), SI)
    assert crosses and k == 1 and first == 1.0
    assert y == pytest.approx(0.39761125, abs=1e-5)


@pytest.mark.parametrize("vel", [(-5.0, 1.0), (0.0, 3.0), (0.0, 0.0), (-20.0, 0.0)])
def test_a_backward_or_sideways_puck_does_not_cross(vel):
    crosses, y, k, first, t = _cross((-5.0, 0.0), vel)
    assert not crosses and k == 0 and first == 0.0 and y == 0.0


# ----------------------------------------------------------------------------- no tunnelling


def _ref_min_distance(m0, v, p, dt, samples=4001):
    """(analytic min over the segment of |p - m(t)|, the same on a fine grid)."""
    m0, v, p = (np.asarray(z, np.float64) for z in (m0, v, p))
    d = p - m0
    seg = v * dt
    s = np.clip(d @ seg / (seg @ seg), 0.0, 1.0)
    analytic = np.linalg.norm(d - s * seg)
    ts = np.linspace(0.0, 1.0, samples)[:, None]
    sampled = np.min(np.linalg.norm(p - (m0 + ts * seg), axis=1))
    return analytic, sampled


PRESETS = {"paper": PAPER, "si": SI}
# a region of mallet starts whose one-step segment at top speed stays in the mallet box and whose
# pucks (within 1.5 contact distances) lie on the table
START_BOX = {"paper": ((-14.0, -3.5), (-6.0, 3.5)), "si": ((-0.6, -0.15), (-0.3, 0.15))}


def _grazing_cases():
    """Explicit paths whose start and end are out of contact but whose middle is in contact.

    With segment length L and the puck at perpendicular distance d from the segment's midpoint,
    the end points are at sqrt(d^2 + (L / 2)^2) from the puck:
    paper (contact 3): one axis L = 0.5, d = 2.995: ends at sqrt(8.970025 + 0.0625) = 3.00541;
                       both axes L = 0.70711, d = 2.99: ends at sqrt(8.9401 + 0.125) = 3.01083.
    si (contact 0.0798): one axis L = 0.1, d = 0.065: ends at sqrt(0.004225 + 0.0025) = 0.0820;
                         both axes L = 0.14142, d = 0.05: ends at sqrt(0.0025 + 0.005) = 0.0866.
    """
    cases = []
    for preset, vmax, d_one, d_both, m0 in [("paper", 10.0, 2.995, 2.99, (-10.0, 0.0)),
                                            ("si", 2.0, 0.065, 0.05, (-0.5, 0.0))]:
        m0 = np.array(m0)
        for v in [(vmax, 0.0), (0.0, -vmax), (-vmax, 0.0), (vmax, vmax), (-vmax, vmax)]:
            v = np.array(v)
            seg = v * 0.05
            normal = np.array([-seg[1], seg[0]]) / np.linalg.norm(seg)
            d = d_both if v[0] != 0 and v[1] != 0 else d_one
            for sign in (1.0, -1.0):
                cases.append((preset, m0, v, m0 + 0.5 * seg + sign * d * normal))
    return cases


@pytest.mark.parametrize("preset, m0, v, puck", _grazing_cases())
def test_grazing_paths_that_an_end_of_step_overlap_test_misses_are_strikes(preset, m0, v, puck):
    params = PRESETS[preset]
    contact = float(params.puck_radius + params.mallet_radius)
    end = m0 + 0.05 * v
    # the premise: both end points out of contact, the middle in contact
    assert np.linalg.norm(puck - m0) > contact and np.linalg.norm(puck - end) > contact
    assert _ref_min_distance(m0, v, puck, 0.05)[1] < contact
    _, _, reward, terminated, _, info = STEP_ACCEL(
        None, _state(m0, v, puck), a32(0.0, 0.0), params)
    assert bool(info["strike"]) and bool(terminated) and not bool(info["wall"])
    # the impulse pushes the puck away from the path, towards its side of it
    dv = np.asarray(info["puck_vel_after"])
    assert dv @ (puck - (m0 + 0.5 * 0.05 * v)) > 0


@pytest.mark.parametrize("preset", ["paper", "si"])
def test_a_miss_by_a_hair_beside_the_path_is_not_a_strike(preset):
    params = PRESETS[preset]
    contact = float(params.puck_radius + params.mallet_radius)
    vmax = float(params.max_speed)
    m0 = np.array([-10.0, 0.0]) if preset == "paper" else np.array([-0.5, 0.0])
    v = np.array([vmax, vmax])
    seg = 0.05 * v
    normal = np.array([-seg[1], seg[0]]) / np.linalg.norm(seg)
    puck = m0 + 0.5 * seg + contact * 1.001 * normal
    *_, info = STEP_ACCEL(None, _state(m0, v, puck), a32(0.0, 0.0), params)
    assert not bool(info["strike"])


def _check_against_reference(preset, m0, v, puck, strike, tau=None):
    params = PRESETS[preset]
    contact = float(params.puck_radius + params.mallet_radius)
    analytic, sampled = _ref_min_distance(m0, v, puck, 0.05)
    assert abs(analytic - sampled) <= 1e-3 * contact  # the two references agree
    assume(abs(analytic - contact) > 1e-4 * contact)  # else too close to call in float32
    assert strike == (analytic < contact), (analytic, contact)


top_speed_velocity = st.sampled_from(
    [(sx, sy) for sx in (-1, 0, 1) for sy in (-1, 0, 1) if (sx, sy) != (0, 0)])


@settings(deadline=None, max_examples=200)
@given(preset=st.sampled_from(["paper", "si"]), u=st.floats(0, 1), w=st.floats(0, 1),
       signs=top_speed_velocity, s=st.floats(0, 1), d=st.floats(-1.2, 1.2))
def test_no_tunnelling_at_top_speed(preset, u, w, signs, s, d):
    """A mallet at top speed (both axes or one) whose straight path passes within contact
    distance of the puck registers a strike, whatever the offset; one that stays out does not."""
    params = PRESETS[preset]
    contact = float(params.puck_radius + params.mallet_radius)
    (x0, y0), (x1, y1) = START_BOX[preset]
    m0 = np.array([x0 + u * (x1 - x0), y0 + w * (y1 - y0)])
    v = float(params.max_speed) * np.asarray(signs, np.float64)
    seg = 0.05 * v
    length = np.linalg.norm(seg)
    along, normal = seg / length, np.array([-seg[1], seg[0]]) / length
    # the puck anywhere in a box around the swept path, out of contact at the start
    puck = m0 + (-contact + s * (length + 2 * contact)) * along + d * contact * normal
    assume(np.linalg.norm(puck - m0) > contact * (1 + 1e-4))  # in contact: tested by hand
    *_, info = STEP_ACCEL(None, _state(m0, v, puck), a32(0.0, 0.0), params)
    _check_against_reference(preset, m0, v, puck, bool(info["strike"]))


@pytest.mark.parametrize("preset", ["paper", "si"])
def test_no_tunnelling_batch_of_random_paths(preset):
    """20,000 random top-speed paths per preset against the swept-distance reference, and at the
    time of impact the discs touch."""
    params = PRESETS[preset]
    contact = float(params.puck_radius + params.mallet_radius)
    rng = np.random.default_rng(7)
    n = 20_000
    (x0, y0), (x1, y1) = START_BOX[preset]
    m0 = np.stack([rng.uniform(x0, x1, n), rng.uniform(y0, y1, n)], axis=1)
    signs = rng.choice([-1.0, 0.0, 1.0], size=(n, 2))
    signs[np.all(signs == 0, axis=1), 0] = 1.0
    v = float(params.max_speed) * signs
    seg = 0.05 * v
    length = np.linalg.norm(seg, axis=1, keepdims=True)
    along = seg / length
    normal = np.stack([-along[:, 1], along[:, 0]], axis=1)
    # half the pucks anywhere in a box around the swept path, half in a band of +-2% around the
    # grazing distance beside it (where an end-of-step overlap test fails)
    box = np.arange(n) < n // 2
    s = np.where(box[:, None], -contact + rng.uniform(0, 1, (n, 1)) * (length + 2 * contact),
                 rng.uniform(0, 1, (n, 1)) * length)
    d = np.where(box[:, None], rng.uniform(-1.2, 1.2, (n, 1)),
                 rng.choice([-1.0, 1.0], (n, 1)) * rng.uniform(0.98, 1.02, (n, 1)))
    puck = m0 + s * along + d * contact * normal
    # (fixed shapes: one compile serves both presets; starts in contact are masked out below)
    start_out = np.linalg.norm(puck - m0, axis=1) > contact * (1 + 1e-4)
    states = EnvState(mallet_pos=jnp.asarray(m0, F32), mallet_vel=jnp.asarray(v, F32),
                      puck_pos=jnp.asarray(puck, F32), puck_vel=jnp.zeros_like(jnp.asarray(v, F32)),
                      time=jnp.zeros(len(m0), jnp.int32))
    *_, info = STEP_ACCEL_BATCH(None, states, a32(0.0, 0.0), params)
    strike = np.asarray(info["strike"])
    d = puck - m0
    s_star = np.clip(np.sum(d * seg, 1) / np.sum(seg * seg, 1), 0, 1)
    dmin = np.linalg.norm(d - s_star[:, None] * seg, axis=1)
    clear = start_out & (np.abs(dmin - contact) > 1e-4 * contact)
    assert clear.sum() > 0.5 * n
    np.testing.assert_array_equal(strike[clear], (dmin < contact)[clear])
    assert np.sum(strike & start_out) > 1000  # the sample holds many strikes
    # grazes that an end-of-step overlap test would miss are among them
    end_out = np.linalg.norm(puck - (m0 + seg), axis=1) > contact
    assert np.sum(strike & start_out & end_out) > 100
    # at the time of impact the discs touch
    hit, tau = TOI_BATCH(jnp.asarray(puck - m0, F32), jnp.asarray(-v, F32), F32(contact),
                         F32(0.05))
    sel = strike & start_out
    tau = np.asarray(tau, np.float64)[sel]
    gap = np.linalg.norm(puck[sel] - (m0[sel] + tau[:, None] * v[sel]), axis=1)
    np.testing.assert_allclose(gap, contact, rtol=2e-3)


def test_a_wall_earlier_in_the_step_pre_empts_the_strike():
    """Mallet at (-2.2, 0) moving at (10, 0): the centre line (x > -2) is crossed at tau = 0.02.
    Puck at (1.1, 0): contact when the mallet is at -1.9, tau = 0.03 > 0.02 -> a wall contact.
    Puck at (0.9, 0): contact at -2.1, tau = 0.01 < 0.02 -> a strike."""
    *_, info = STEP_ACCEL(None, _state((-2.2, 0.0), (10.0, 0.0), (1.1, 0.0)), a32(0.0, 0.0), PAPER)
    assert bool(info["wall"]) and not bool(info["strike"])
    *_, info = STEP_ACCEL(None, _state((-2.2, 0.0), (10.0, 0.0), (0.9, 0.0)), a32(0.0, 0.0), PAPER)
    assert bool(info["strike"]) and not bool(info["wall"])
