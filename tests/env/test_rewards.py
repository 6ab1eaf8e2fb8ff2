"""The reward R = r_c + sign(V) V^2 + r_d at a strike, minus r_time every step (Section 4.2).

The hand numbers use the paper preset: r_c = 50, c = 100, w = 1, d = 2, r_time = 0.5, e = 0.99,
target (20, 0), the puck centre's goal line x = 19, side walls for the centre at y = +-9.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gdqn_jax
from gdqn_jax import EnvState
from gdqn_jax.env import rewards
from gdqn_jax.env.physics import Crossing

ENV, PAPER = gdqn_jax.make(preset="paper")
_, SI = gdqn_jax.make(preset="si")
F32 = jnp.float32
STEP_ACCEL = jax.jit(ENV.step_accel)
ACCURACY = jax.jit(rewards.accuracy_term)
SPEED = jax.jit(rewards.speed_term)
STRIKE_REWARD = jax.jit(rewards.strike_reward)


def _state(mallet, mallet_vel, puck):
    f = lambda v: jnp.asarray(v, F32)
    return EnvState(mallet_pos=f(mallet), mallet_vel=f(mallet_vel), puck_pos=f(puck),
                    puck_vel=f((0.0, 0.0)), time=jnp.zeros((), jnp.int32))


def _crossing(y, crosses=True, first_wall=0.0, bounces=0):
    return Crossing(crosses=jnp.asarray(crosses), y=F32(y),
                    side_bounces=jnp.asarray(bounces, jnp.int32), first_wall=F32(first_wall),
                    time=F32(1.0))


def _strike(params, mallet, mallet_vel, puck):
    _, _, reward, terminated, truncated, info = STEP_ACCEL(
        None, _state(mallet, mallet_vel, puck), jnp.zeros(2, F32), params)
    assert bool(info["strike"]) and bool(terminated) and not bool(truncated)
    return float(reward), info


def _contact_start(puck, direction, gap=0.25, contact=3.0):
    """A mallet start `gap` short of contact with the puck along the unit `direction`."""
    return tuple(np.asarray(puck) - (contact + gap) * np.asarray(direction))


# ----------------------------------------------------------------------------- a known strike


def test_reward_of_a_head_on_strike_from_the_middle_layout():
    """Puck at (-5, 0), mallet 0.25 short of contact moving at (10, 0): v' = 1.99 (10, 0).
    V = 19.9, r_v = 396.01, the puck crosses at y* = 0 (|y*| <= w): r_d = 100.
    R = r_c + V^2 + c - r_time = 50 + 396.01 + 100 - 0.5 = 545.51."""
    reward, info = _strike(PAPER, (-8.25, 0.0), (10.0, 0.0), (-5.0, 0.0))
    assert reward == pytest.approx(545.51, rel=1e-6)
    assert bool(info["goal"])
    assert float(info["cross_y"]) == pytest.approx(0.0, abs=1e-6)
    assert float(info["cross_dist"]) == pytest.approx(0.0, abs=1e-6)


def test_reward_of_a_head_on_strike_si():
    """si: 2 m/s head-on, e = 0.8: V = 3.6, R = 10 + 12.96 + 10 - 0.05 = 32.91."""
    reward, info = _strike(SI, (-0.2435 - 0.0798 - 0.02, 0.0), (2.0, 0.0), (-0.2435, 0.0))
    assert reward == pytest.approx(32.91, rel=1e-5)
    assert bool(info["goal"])


def test_reward_of_an_oblique_strike():
    """Puck at (-5, 1.8), mallet moving at (10, 0) from (-7.65, 0): contact at (-7.4, 0) with
    n = (0.8, 0.6), v' = 1.99 * 8 (0.8, 0.6) = (12.736, 9.552). The target direction from
    (-5, 1.8) to (20, 0) is (25, -1.8) / sqrt(628.24) = (25, -1.8) / 25.064716:
      V = (12.736 * 25 - 9.552 * 1.8) / 25.064716 = (318.4 - 17.1936) / 25.064716 = 12.017147
      r_v = 144.411842
    Path: t* = 24 / 12.736 = 1.884422; top wall (y = 9) at (9 - 1.8) / 9.552 = 0.753769;
      y* = 9 - 0.99 * 9.552 * (1.884422 - 0.753769) = 9 - 10.692 = -1.692
      |y*| - w = 0.692, r_d = 100 exp(-1.384) = 25.057425
    """
    reward, info = _strike(PAPER, (-7.65, 0.0), (10.0, 0.0), (-5.0, 1.8))
    v_prime = np.array([12.736, 9.552])
    np.testing.assert_allclose(np.asarray(info["puck_vel_after"]), v_prime, rtol=1e-5)
    big_v = (318.4 - 17.1936) / math.sqrt(628.24)
    y_star = 9 - 0.99 * 9.552 * (24 / 12.736 - 7.2 / 9.552)
    assert float(info["cross_y"]) == pytest.approx(y_star, abs=1e-4)
    assert y_star == pytest.approx(-1.692, abs=1e-5)
    r_d = 100 * math.exp(-2 * (abs(y_star) - 1))
    assert reward == pytest.approx(50 + big_v**2 + r_d - 0.5, rel=1e-5)
    assert reward == pytest.approx(50 + 144.411842 + 25.057425 - 0.5, rel=1e-5)
    assert not bool(info["goal"])  # |y*| > goal half-width 2 - puck radius 1


# ----------------------------------------------------------------------------- accuracy


@pytest.mark.parametrize(
    "dist, expected",
    [(0.0, 100.0), (0.5, 100.0), (1.0, 100.0),  # inside the window w = 1: c
     (1.5, 100 * math.exp(-1.0)),  # c exp(-d (|y - x_g| - w)) = 100 e^-1 = 36.787944
     (2.0, 13.533528),  # 100 e^-2
     (3.0, 1.8315639),  # 100 e^-4
     (9.0, 100 * math.exp(-16.0))],
)
def test_accuracy_window_and_exponential_decay(dist, expected):
    for sign in (1.0, -1.0):
        assert float(ACCURACY(_crossing(sign * dist), PAPER)) == pytest.approx(expected, rel=1e-5)


def test_accuracy_around_an_off_centre_target():
    params = PAPER.replace(target_y=F32(2.0))
    assert float(ACCURACY(_crossing(2.5), params)) == pytest.approx(100.0)  # |2.5 - 2| <= 1
    assert float(ACCURACY(_crossing(0.0), params)) == pytest.approx(100 * math.exp(-2.0))
    assert float(ACCURACY(_crossing(4.5), params)) == pytest.approx(100 * math.exp(-3.0))


def test_accuracy_si_window():
    # si: c = 10, w = 0.093, d = 20: at 0.193, 10 e^(-20 * 0.1) = 10 e^-2 = 1.3533528
    assert float(ACCURACY(_crossing(0.193), SI)) == pytest.approx(1.3533528, rel=1e-4)
    assert float(ACCURACY(_crossing(0.09), SI)) == pytest.approx(10.0)


def test_no_accuracy_reward_when_the_puck_never_reaches_the_line():
    assert float(ACCURACY(_crossing(0.0, crosses=False), PAPER)) == 0.0


def test_goal_flag_is_a_clean_pass_through_the_mouth():
    # mouth |y| <= 2, puck radius 1: the centre must cross at |y*| <= 1
    assert bool(rewards.is_goal(_crossing(0.99), PAPER))
    assert bool(rewards.is_goal(_crossing(-0.99), PAPER))
    assert not bool(rewards.is_goal(_crossing(1.01), PAPER))
    assert not bool(rewards.is_goal(_crossing(0.0, crosses=False), PAPER))


# ----------------------------------------------------------------------------- speed term


def test_speed_term_signs():
    puck = jnp.asarray([-5.0, 0.0], F32)
    assert float(SPEED(jnp.asarray([3.0, 4.0], F32), puck, PAPER)) == pytest.approx(9.0)
    assert float(SPEED(jnp.asarray([-3.0, 4.0], F32), puck, PAPER)) == pytest.approx(-9.0)
    assert float(SPEED(jnp.asarray([0.0, 4.0], F32), puck, PAPER)) == pytest.approx(0.0)


def test_backward_strike_pays_minus_V_squared():
    """Mallet at (-4.75, 0) moving at (-10, 0) hits the puck at (-8, 0) from its goal side
    (gap 0.25, tau = 0.025): v' = (-19.9, 0), V = -19.9, r_v = -396.01, no crossing: r_d = 0.
    R = 50 - 396.01 + 0 - 0.5 = -346.51; with backward_strike_zero, R = -0.5."""
    reward, info = _strike(PAPER, (-4.75, 0.0), (-10.0, 0.0), (-8.0, 0.0))
    assert reward == pytest.approx(-346.51, rel=1e-6)
    assert not bool(info["goal"])
    reward, _ = _strike(PAPER.replace(backward_strike_zero=F32(1.0)),
                        (-4.75, 0.0), (-10.0, 0.0), (-8.0, 0.0))
    assert reward == pytest.approx(-0.5)


def test_backward_strike_zero_leaves_forward_strikes_alone():
    params = PAPER.replace(backward_strike_zero=F32(1.0))
    reward, _ = _strike(params, (-8.25, 0.0), (10.0, 0.0), (-5.0, 0.0))
    assert reward == pytest.approx(545.51, rel=1e-6)
    # a puck sent sideways (v_x = 0 exactly) counts as backward: 0 - r_time
    reward, _ = _strike(params, (-5.0, -3.25), (0.0, 10.0), (-5.0, 0.0))
    assert reward == pytest.approx(-0.5)


def test_off_centre_target_changes_V_direction():
    """v = (19.9, 0) from (-5, 0): towards (20, 5) the unit direction is (25, 5) / sqrt(650),
    V^2 = 396.01 * 625 / 650 = 380.778846. v = (10, 2): towards (20, 5) V = |v| (V^2 = 104);
    towards (20, -5) V = (250 - 10) / sqrt(650), V^2 = 57600 / 650 = 88.615385; towards the
    centre V^2 = 100."""
    puck = jnp.asarray([-5.0, 0.0], F32)
    left, right = PAPER.replace(target_y=F32(5.0)), PAPER.replace(target_y=F32(-5.0))
    v = jnp.asarray([19.9, 0.0], F32)
    assert float(SPEED(v, puck, left)) == pytest.approx(380.778846, rel=1e-6)
    assert float(SPEED(v, puck, right)) == pytest.approx(380.778846, rel=1e-6)
    v = jnp.asarray([10.0, 2.0], F32)
    assert float(SPEED(v, puck, left)) == pytest.approx(104.0, rel=1e-6)
    assert float(SPEED(v, puck, right)) == pytest.approx(88.615385, rel=1e-6)
    assert float(SPEED(v, puck, PAPER)) == pytest.approx(100.0, rel=1e-6)


def test_aimed_strike_rewards_the_aimed_side():
    """A head-on strike along n = (25, 5) / sqrt(650) = (0.980581, 0.196116) with the mallet at
    (9.80581, 1.96116): v' = 1.99 * 10 n, V = 19.9 towards (20, 5), r_v = 396.01; the path
    reaches x = 19 at y* = 24 / 5 = 4.8 (no wall): |y* - 5| = 0.2 <= w, r_d = 100.
    R = 50 + 396.01 + 100 - 0.5 = 545.51 with target_y = 5. With target_y = 0 the same strike
    has V = 19.9 cos(angle between (25, 5) and (25, 0)) with cos^2 = 625 / 650:
    r_v = 380.778846 and r_d = 100 exp(-2 (4.8 - 1)) = 100 exp(-7.6) = 0.050045."""
    n = np.array([25.0, 5.0]) / math.sqrt(650.0)
    start = _contact_start((-5.0, 0.0), n)
    aimed = PAPER.replace(target_y=F32(5.0))
    reward, info = _strike(aimed, start, tuple(10.0 * n), (-5.0, 0.0))
    assert float(info["cross_y"]) == pytest.approx(4.8, abs=1e-4)
    assert reward == pytest.approx(545.51, rel=1e-5)
    reward, _ = _strike(PAPER, start, tuple(10.0 * n), (-5.0, 0.0))
    assert reward == pytest.approx(50 + 380.778846 + 0.050045 - 0.5, rel=1e-5)


# ----------------------------------------------------------------------------- bank shots


def _bank(side):
    return PAPER.replace(bank=F32(side))


def test_bank_target_is_the_mirror_image_across_the_chosen_wall():
    # the puck centre bounces at y = +-9: the image of (20, 0) is (20, +-18), of (20, 1) (20, 17)
    np.testing.assert_allclose(np.asarray(rewards.target_point(_bank(1))), [20.0, 18.0])
    np.testing.assert_allclose(np.asarray(rewards.target_point(_bank(-1))), [20.0, -18.0])
    p = _bank(1).replace(target_y=F32(1.0))
    np.testing.assert_allclose(np.asarray(rewards.target_point(p)), [20.0, 17.0])
    p = _bank(-1).replace(target_y=F32(1.0))
    np.testing.assert_allclose(np.asarray(rewards.target_point(p)), [20.0, -19.0])


@pytest.mark.parametrize("bank", [1, -1])
def test_bank_shot_pays_r_d_only_when_the_chosen_wall_is_touched_first(bank):
    params = _bank(bank)
    hit = float(ACCURACY(_crossing(0.0, first_wall=float(bank), bounces=1), params))
    assert hit == pytest.approx(100.0)
    for wrong in (0.0, -float(bank)):
        assert float(ACCURACY(_crossing(0.0, first_wall=wrong, bounces=1), params)) == 0.0
    # a direct shot (bank 0) pays whatever the walls
    assert float(ACCURACY(_crossing(0.0, first_wall=1.0, bounces=1), PAPER)) == pytest.approx(100)


def test_bank_shot_strike_by_hand():
    """A head-on strike along n = (0.8, 0.6) (mallet at (8, 6)): v' = 1.99 (8, 6) = (15.92, 11.94).
    t* = 24 / 15.92; the wall y = 9 at 9 / 11.94; y* = 9 - 0.99 * 11.94 (24 / 15.92 - 9 / 11.94)
    = 9 - 0.99 * (18 - 9) = 0.09: inside the window, r_d = 100.
    With bank = +1 the target is (20, 18), direction (25, 18) / sqrt(949):
      V = 1.99 (8 * 25 + 6 * 18) / sqrt(949) = 612.92 / sqrt(949), V^2 = 375670.9264 / 949
        = 395.859775, R = 50 + 395.859775 + 100 - 0.5 = 545.359775.
    The mirrored strike (8, -6) towards the other wall, bank = +1: first wall -1, r_d = 0, and
      V = 1.99 (200 - 108) / sqrt(949) = 183.08 / sqrt(949), V^2 = 33518.2864 / 949 = 35.319585,
      R = 50 + 35.319585 - 0.5 = 84.819585.
    With bank = 0 the bank strike is a direct shot at the centre: V = 1.99 * 8 = 15.92,
      V^2 = 253.4464, y* = 0.09 within the window: R = 50 + 253.4464 + 100 - 0.5 = 402.9464."""
    up, down = np.array([0.8, 0.6]), np.array([0.8, -0.6])
    reward, info = _strike(_bank(1), _contact_start((-5.0, 0.0), up), (8.0, 6.0), (-5.0, 0.0))
    assert float(info["cross_y"]) == pytest.approx(0.09, abs=1e-4)
    assert reward == pytest.approx(545.359775, rel=1e-5)
    reward, _ = _strike(_bank(1), _contact_start((-5.0, 0.0), down), (8.0, -6.0), (-5.0, 0.0))
    assert reward == pytest.approx(84.819585, rel=1e-5)
    reward, _ = _strike(PAPER, _contact_start((-5.0, 0.0), up), (8.0, 6.0), (-5.0, 0.0))
    assert reward == pytest.approx(402.9464, rel=1e-5)
    # the mirrored world: bank = -1 with the strike (8, -6) pays what bank = +1 with (8, 6) does
    reward, _ = _strike(_bank(-1), _contact_start((-5.0, 0.0), down), (8.0, -6.0), (-5.0, 0.0))
    assert reward == pytest.approx(545.359775, rel=1e-5)


def test_strike_reward_sums_the_terms():
    cross = _crossing(1.5)
    v, p = jnp.asarray([6.0, 8.0], F32), jnp.asarray([-5.0, 0.0], F32)
    # r_c 50 + sign(6) 36 + 100 e^-1
    assert float(STRIKE_REWARD(v, p, cross, PAPER)) == pytest.approx(
        50 + 36 + 100 * math.exp(-1), rel=1e-6)
    zero_c = PAPER.replace(strike_bonus=F32(0.0), accuracy_scale=F32(0.0))
    assert float(STRIKE_REWARD(v, p, cross, zero_c)) == pytest.approx(36.0, rel=1e-6)
