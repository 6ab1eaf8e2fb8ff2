"""The aimed teacher: its strikes from the fixed layouts, and its per-axis pieces by hand."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gdqn_jax
from gdqn_jax.env.strike import EnvState, observation, state_at
from gdqn_jax.evaluate import greedy_rollout
from gdqn_jax.teachers import aimed

ENV, PAPER = gdqn_jax.make(preset="paper")
LAYOUTS = {"left": (-5.0, -4.0), "middle": (-5.0, 0.0), "right": (-5.0, 4.0)}
# The shipped oracle's best returns on the fixed layouts (gdqn_jax/oracle/data/paper_fixed.json).
ORACLE = {"left": 643.2, "middle": 633.6, "right": 640.2}
# The fraction of the oracle a fixed-layout strike must reach. A strike along the puck-goal line
# at the full diagonal speed (10, 10) would give V ~ 1.99 (10 |u_x| + 10 |u_y|), V^2 ~ 519 from
# the left layout: 50 + 519 + 100 - 0.5 * 56 = 641, 0.997 of the oracle. Arriving one grid notch
# (0.5) slower costs 2 V * 1.99 * 0.5 |u_i| of V^2: ~45 on x, ~7 on y; two more steps cost 1.
# So 0.95 (~32 below the oracle) leaves room for a notch on y and a few steps, not for a notch
# on x; the naive teacher (385 / 531 / 385) is far below it. (Measured: 0.97 to 0.99.)
FRACTION = 0.95

# Everything jitted: run eagerly, each small op of the search would be compiled on its own.
ACTION = jax.jit(aimed.aimed_teacher_action)
AIM = jax.jit(aimed.aim)
RUN_UP = jax.jit(aimed.run_up)
TIME_TO_REST = jax.jit(aimed.time_to_rest)
BRAKING = jax.jit(aimed.braking_distance)


@pytest.fixture(scope="module")
def fixed_rollouts():
    policy = lambda obs: aimed.aimed_teacher_action(aimed.state_from_obs(obs), PAPER)
    xy = jnp.asarray([LAYOUTS[k] for k in ORACLE], jnp.float32)
    roll = jax.jit(jax.vmap(lambda p: greedy_rollout(ENV, PAPER, policy, 70, p)))
    out = jax.device_get(roll(xy))
    return {name: jax.tree.map(lambda a, i=i: a[i], out) for i, name in enumerate(ORACLE)}


@pytest.mark.parametrize("name", list(ORACLE))
def test_goal_from_each_fixed_layout(fixed_rollouts, name):
    out = fixed_rollouts[name]
    assert bool(out.strike) and bool(out.goal), name
    assert int(out.steps) <= 60  # a swing, not a stall: the oracle's take 54-59 steps


@pytest.mark.parametrize("name", list(ORACLE))
def test_fixed_layout_return_near_the_oracle(fixed_rollouts, name):
    assert float(fixed_rollouts[name].ret) >= FRACTION * ORACLE[name]


def test_middle_layout_is_a_bank_shot():
    theta = float(AIM(jnp.asarray(LAYOUTS["middle"]), PAPER))
    # Straight at the goal (theta = 0) pays V = v_x only; off a side wall (|theta| ~ 35 deg)
    # the diagonal mallet speed counts too.
    assert 25.0 < abs(np.rad2deg(theta)) < 45.0


def test_run_up_by_hand():
    # From rest, full acceleration 10 at T = 0.05: v_k = 0.5 k, x_k = 0.0125 k (k - 1).
    # x_19 = 4.275 at v_19 = 9.5 and x_20 = 4.75: c = 4.75 is crossed at the end of step 19.
    tau, v_arr, ok, _ = RUN_UP(0.0, 0.0, 4.75, -1.0, PAPER)
    assert bool(ok)
    np.testing.assert_allclose([float(tau), float(v_arr)], [1.0, 9.5], rtol=1e-5)
    # One step further: step 20 runs at top speed 10 from 4.75 to 5.25, so tau = 1.05.
    tau, v_arr, ok, _ = RUN_UP(0.0, 0.0, 5.25, -1.0, PAPER)
    np.testing.assert_allclose([float(tau), float(v_arr)], [1.05, 10.0], rtol=1e-5)
    # Moving back at 1: it travels 0.05 then 0.025 before turning, so it dips to -0.075; a wall
    # behind at -0.07 makes the run-up infeasible.
    _, _, ok_free, _ = RUN_UP(0.0, -1.0, 2.0, -0.08, PAPER)
    _, _, ok_wall, _ = RUN_UP(0.0, -1.0, 2.0, -0.07, PAPER)
    assert bool(ok_free) and not bool(ok_wall)
    np.testing.assert_allclose(float(BRAKING(1.0, PAPER)), 0.075, rtol=1e-5)
    assert float(BRAKING(-1.0, PAPER)) == 0.0


def test_time_to_rest_by_hand():
    # Bang-bang over 1: accelerate to sqrt(a d) = sqrt(10) and brake: 2 sqrt(10) / 10.
    np.testing.assert_allclose(float(TIME_TO_REST(0.0, 0.0, 1.0, PAPER)),
                               2 * np.sqrt(10.0) / 10.0, rtol=1e-5)
    # Over 20 the speed saturates: 1 s up (5), 1 s down (5), 10 at top speed 10 (1 s).
    np.testing.assert_allclose(float(TIME_TO_REST(0.0, 0.0, 20.0, PAPER)), 3.0, rtol=1e-5)
    # Mirror image, and from a moving start: at 2 towards a target 0.2 ahead (its stopping
    # distance), braking takes exactly 2 / 10.
    np.testing.assert_allclose(float(TIME_TO_REST(0.0, 0.0, -1.0, PAPER)),
                               2 * np.sqrt(10.0) / 10.0, rtol=1e-5)
    np.testing.assert_allclose(float(TIME_TO_REST(0.0, 2.0, 0.2, PAPER)), 0.2, rtol=1e-5)


def test_state_from_obs_round_trip():
    # (The fixed-layout rollouts above run the teacher under jit, vmap and scan.)
    keys = jax.random.split(jax.random.key(3), 4)
    obs, states = jax.vmap(ENV.reset, in_axes=(0, None))(keys, PAPER)
    back = jax.vmap(aimed.state_from_obs)(obs)
    np.testing.assert_array_equal(np.asarray(jax.vmap(observation)(back)), np.asarray(obs))
    one = ACTION(jax.tree.map(lambda a: a[0], states), PAPER)
    assert one.dtype == jnp.int32 and 0 <= int(one) < 25
    assert int(one) == int(ACTION(jax.tree.map(lambda a: a[0], back), PAPER))
    shape = jax.eval_shape(aimed.aimed_teacher_action, jax.tree.map(lambda a: a[0], states), PAPER)
    assert shape.shape == () and shape.dtype == jnp.int32


def test_first_action_from_home_is_finite_for_a_degenerate_state():
    # The puck touching the mallet at rest, and a mallet resting on a wall: an action, no NaN.
    for mallet, puck in [((-17.0, 0.0), (-14.0, 0.0)), ((-18.0, -8.0), (-5.0, 4.0))]:
        state = state_at(PAPER, jnp.asarray(puck))
        state = EnvState(mallet_pos=jnp.asarray(mallet, jnp.float32),
                         mallet_vel=state.mallet_vel, puck_pos=state.puck_pos,
                         puck_vel=state.puck_vel, time=state.time)
        a = int(ACTION(state, PAPER))
        assert 0 <= a < 25


def test_strike_mode_by_hand():
    # From (-5, 0) the goal line is 25 away and the puck's centre meets a side wall at |y| = 9:
    # a path steeper than atan(9 / 25) = 19.8 degrees reaches that wall first.
    mode = jax.jit(aimed.strike_mode)
    p = jnp.asarray([-5.0, 0.0])
    for deg, want in ((0.0, 0), (10.0, 0), (-19.0, 0), (21.0, 1), (-21.0, 2), (60.0, 1)):
        assert int(mode(p, jnp.deg2rad(deg), PAPER)) == want, deg
    # From (-5, 6) the +y wall is 3 away: 7 degrees (25 tan 7 = 3.07) already reaches it.
    assert int(mode(jnp.asarray([-5.0, 6.0]), jnp.deg2rad(7.0), PAPER)) == 1
    assert int(mode(jnp.asarray([-5.0, 6.0]), jnp.deg2rad(6.0), PAPER)) == 0


def _grid_aim_reference(puck, goal_bonus):
    """The two-stage search as first written (coarse best, then fine around it)."""
    def best(thetas, spacing):
        score = jax.vmap(lambda t: aimed._aim_score(puck, t, PAPER, goal_bonus))(thetas)
        half = max(1, int(round(aimed.AIM_MARGIN / spacing)))
        padded = jnp.pad(score, half, constant_values=jnp.inf)
        worst = jnp.min(jnp.stack([padded[i:i + score.shape[0]] for i in range(2 * half + 1)]), 0)
        return thetas[jnp.argmax(worst)]

    coarse = best(jnp.asarray(aimed.AIM_COARSE), aimed.AIM_COARSE_STEP)
    return best(coarse + jnp.asarray(aimed.AIM_FINE), aimed.AIM_FINE_STEP)


def test_the_grid_search_is_the_two_stage_search():
    pucks = jnp.asarray([[-5.0, 0.0], [-8.0, 1.3], [-3.0, -4.2], [-10.5, 3.7]], jnp.float32)
    got = jax.jit(jax.vmap(lambda p: aimed.aim(p, PAPER, 100.0)))(pucks)
    want = jax.jit(jax.vmap(lambda p: _grid_aim_reference(p, 100.0)))(pucks)
    np.testing.assert_array_equal(np.asarray(got), np.asarray(want))


def test_the_per_mode_search_scores_at_least_the_grid_and_is_steady():
    # A column of pucks 0.05 apart across the band where a bank off either wall scores alike:
    # the grid search's choice flips between the walls from one puck to the next (how each
    # wall's best angle falls between the 1-degree steps), the per-mode search's does not.
    ys = np.arange(0.6, 1.9, 0.05)
    pucks = jnp.asarray([[-8.0, y] for y in ys], jnp.float32)
    search = lambda kind: jax.jit(jax.vmap(lambda p: aimed.aim(p, PAPER, 100.0, kind)))(pucks)
    grid, modes = np.asarray(search("grid")), np.asarray(search("modes"))
    flips = lambda th: int(np.sum(np.sign(th[1:]) != np.sign(th[:-1])))
    assert flips(grid) >= 2 and flips(modes) == 0, (np.rad2deg(grid), np.rad2deg(modes))  # 3, 0
    # The grid search's aim is the refined best of its own mode, one of the per-mode search's
    # three candidates: the per-mode aim scores at least as well on the fine search's measure.
    fine = lambda p, th: jnp.min(jax.vmap(lambda t: aimed._aim_score(p, t, PAPER, 100.0))(
        th + aimed.AIM_FINE_STEP * jnp.arange(-14, 15)))
    score = jax.jit(jax.vmap(fine))
    assert np.all(np.asarray(score(pucks, modes)) >= np.asarray(score(pucks, grid)) - 1e-3)


def test_an_unknown_aim_search_is_refused():
    with pytest.raises(ValueError, match="aim search"):
        aimed.aim(jnp.zeros(2), PAPER, 0.0, "fine")
