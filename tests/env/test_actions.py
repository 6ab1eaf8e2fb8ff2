"""The 5x5 action grid, the projection P_A onto it, and the teacher policy (paper Section 4.5)."""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st

import gdqn_jax
from gdqn_jax.teachers import paper as teacher

ENV, PAPER = gdqn_jax.make(preset="paper")
_, SI = gdqn_jax.make(preset="si")
F32 = jnp.float32

GRID = jax.jit(ENV.action_grid)
PROJECT = jax.jit(ENV.project)
TEACHER_ACCEL = jax.jit(teacher.teacher_accel)
TEACHER_ACTION = jax.jit(teacher.teacher_grid_action)

LEVELS = [-10.0, -5.0, 0.0, 5.0, 10.0]
# action k = (LEVELS[k // 5], LEVELS[k % 5]), written out
EXPECTED_GRID = np.array(list(itertools.product(LEVELS, LEVELS)))


def test_the_grid_is_the_5x5_product_of_the_levels():
    for params in (PAPER, SI):  # both presets have max_accel 10
        grid = np.asarray(GRID(params))
        assert grid.shape == (25, 2)
        np.testing.assert_allclose(grid, EXPECTED_GRID, atol=1e-6)


def test_the_grid_has_25_distinct_actions_with_zero_and_the_extremes():
    grid = np.asarray(GRID(PAPER))
    assert len({tuple(row) for row in grid.tolist()}) == 25
    rows = {tuple(row) for row in grid.tolist()}
    assert (0.0, 0.0) in rows
    for corner in itertools.product((-10.0, 10.0), repeat=2):
        assert corner in rows
    np.testing.assert_array_equal(grid[12], [0.0, 0.0])  # the zero action is index 12


def test_the_grid_scales_with_max_accel():
    grid = np.asarray(GRID(PAPER.replace(max_accel=F32(4.0))))
    np.testing.assert_allclose(np.unique(grid[:, 0]), [-4.0, -2.0, 0.0, 2.0, 4.0], atol=1e-6)
    np.testing.assert_allclose(np.unique(grid[:, 1]), [-4.0, -2.0, 0.0, 2.0, 4.0], atol=1e-6)


def test_every_grid_point_projects_onto_itself():
    idx = jax.vmap(ENV.project, in_axes=(0, None))(jnp.asarray(EXPECTED_GRID, F32), PAPER)
    np.testing.assert_array_equal(np.asarray(idx), np.arange(25))


@settings(deadline=None, max_examples=300)
@given(ax=st.floats(-25, 25), ay=st.floats(-25, 25))
@example(ax=2.5, ay=2.5)  # a four-way tie: the lowest index, (0, 0) = 12
@example(ax=7.5, ay=-10.0)  # a two-way tie between (5, -10) = 15 and (10, -10) = 20
@example(ax=100.0, ay=-100.0)  # far outside: the corner (10, -10) = 20
def test_projection_picks_the_nearest_grid_point(ax, ay):
    k = int(PROJECT(jnp.asarray([ax, ay], F32), PAPER))
    d2 = np.sum((EXPECTED_GRID - np.array([ax, ay])) ** 2, axis=1)
    assert 0 <= k < 25
    assert d2[k] <= d2.min() + 1e-4 * (1 + d2.min())
    exact = np.flatnonzero(d2 == d2.min())
    near = np.flatnonzero(d2 <= d2.min() + 1e-4 * (1 + d2.min()))
    if len(exact) > 1:  # an exact tie goes to the lowest index (documented)
        assert k == exact[0]
    if len(near) == 1:  # a clear nearest point, beyond float32 noise
        assert k == near[0]


def test_projection_ties_by_hand():
    assert int(PROJECT(jnp.asarray([2.5, 2.5], F32), PAPER)) == 12
    assert int(PROJECT(jnp.asarray([7.5, -10.0], F32), PAPER)) == 15
    assert int(PROJECT(jnp.asarray([7.0, 7.0], F32), PAPER)) == 18  # (5, 5)
    assert int(PROJECT(jnp.asarray([8.0, 7.0], F32), PAPER)) == 23  # (10, 5)


# ----------------------------------------------------------------------------------- teacher


def _teacher(mallet, mallet_vel, puck, params=PAPER):
    a = TEACHER_ACCEL(jnp.asarray(mallet, F32), jnp.asarray(mallet_vel, F32),
                      jnp.asarray(puck, F32), params)
    k = TEACHER_ACTION(jnp.asarray(mallet, F32), jnp.asarray(mallet_vel, F32),
                       jnp.asarray(puck, F32), params)
    return np.asarray(a, np.float64), int(k)


def test_teacher_heads_straight_for_the_puck_at_full_force():
    # from rest at home towards the middle layout: V_next = (10, 0), a = 10 (1, 0): action 22
    a, k = _teacher((-17.0, 0.0), (0.0, 0.0), (-5.0, 0.0))
    np.testing.assert_allclose(a, [10.0, 0.0], atol=1e-6)
    assert k == 22
    # already at V_next = (10, 0): (V_next - V) / dt = 0, no direction, a = 0: action 12
    a, k = _teacher((-12.0, 0.0), (10.0, 0.0), (-5.0, 0.0))
    np.testing.assert_allclose(a, [0.0, 0.0], atol=1e-6)
    assert k == 12


def test_teacher_diagonal_and_correction_by_hand():
    # puck at 45 degrees from rest: a = 10 (1, 1) / sqrt 2 = (7.0711, 7.0711) -> grid (5, 5) = 18
    a, k = _teacher((-17.0, 0.0), (0.0, 0.0), (-12.0, 5.0))
    np.testing.assert_allclose(a, [7.0710678, 7.0710678], rtol=1e-6)
    assert k == 18
    # moving at (10, 0) with the puck straight across (+y): V_next = (0, 10),
    # (V_next - V) / dt = (-200, 200) -> a = (-7.0711, 7.0711) -> grid (-5, 5) = 8
    a, k = _teacher((-10.0, 0.0), (10.0, 0.0), (-10.0, 6.0))
    np.testing.assert_allclose(a, [-7.0710678, 7.0710678], rtol=1e-6)
    assert k == 8
    # V_next = 10 (0.6, -0.8) = (6, -8) from rest: a = 10 (0.6, -0.8) = (6, -8) -> (5, -10) = 15
    a, k = _teacher((-17.0, 0.0), (0.0, 0.0), (-14.0, -4.0))
    np.testing.assert_allclose(a, [6.0, -8.0], rtol=1e-6)
    assert k == 15


def test_teacher_uses_the_presets_limits():
    # si: max speed 2, max accel 10: from rest to the middle layout a = (10, 0): action 22;
    # at (2, 0) already: action 12
    _, k = _teacher((-0.8, 0.0), (0.0, 0.0), (-0.2435, 0.0), SI)
    assert k == 22
    _, k = _teacher((-0.6, 0.0), (2.0, 0.0), (-0.2435, 0.0), SI)
    assert k == 12
    # si: at (1, 0) the target (2, 0) is still ahead: a = (10, 0)
    a, _ = _teacher((-0.6, 0.0), (1.0, 0.0), (-0.2435, 0.0), SI)
    np.testing.assert_allclose(a, [10.0, 0.0], atol=1e-6)


def test_teacher_with_the_mallet_on_the_puck_is_finite():
    a, k = _teacher((-5.0, 0.0), (0.0, 0.0), (-5.0, 0.0))
    assert np.all(np.isfinite(a)) and 0 <= k < 25
    a, k = _teacher((-5.0, 0.0), (3.0, -4.0), (-5.0, 0.0))
    assert np.all(np.isfinite(a)) and 0 <= k < 25
