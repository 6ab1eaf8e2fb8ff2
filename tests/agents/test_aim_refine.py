"""The refinement of a learned aim by its flown strikes (`learned_aim.fit_offset`, a library
piece since the trainer's aim_refine option was retired): the flown returns it is fitted to,
its pieces by hand, an offset network that finds the side that pays, and a puck where the
searched aim's margin costs."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gdqn_jax.agents import learned_aim
from gdqn_jax.env.params import make_params
from gdqn_jax.env.rollout import OnState, rollout
from gdqn_jax.env.strike import StrikeEnv
from gdqn_jax.teachers import aimed

ENV, PARAMS = StrikeEnv(), make_params("paper")
# A validation layout (val_002) on which the searched aim's margin costs its strike most.
PUCK = jnp.float32([-9.80745792388916, 3.1907596588134766])


def test_the_window_min_and_the_interpolation_by_hand():
    r = jnp.float32([[9.0, 1.0, 3.0, 4.0, 4.0]])
    np.testing.assert_array_equal(learned_aim.window_min(r, 0), r)
    # each offset's worst within one grid step; the ends by what lies inside
    np.testing.assert_array_equal(learned_aim.window_min(r, 1), [[1.0, 1.0, 1.0, 3.0, 4.0]])
    grid = jnp.float32([-0.2, -0.1, 0.0, 0.1, 0.2])
    got = learned_aim.interpolated_return(jnp.repeat(r, 4, axis=0),
                                          jnp.float32([0.0, 0.05, -0.175, 0.5]), grid)
    # on a grid point; halfway from 3 to 4; a quarter of the way from 9 to 1; clipped to the end
    np.testing.assert_allclose(got, [3.0, 3.5, 7.0, 4.0], rtol=1e-6)


def test_a_refinement_offset_learns_the_side_that_pays(monkeypatch):
    # the flown returns replaced by a landscape whose best offset is +0.6 degrees for pucks
    # with y > 0 and -0.6 for y < 0: the fitted offset network must find each side
    best = np.deg2rad(0.6)

    def fake_returns(pucks, theta, offsets, params, goal_bonus=0.0):
        want = jnp.where(pucks[:, 1:2] > 0, best, -best)
        return 600.0 - 5e4 * (offsets[None, :] - want) ** 2

    monkeypatch.setattr(learned_aim, "flown_returns", fake_returns)
    monkeypatch.setattr(learned_aim, "REFINE_PUCKS", 512)
    monkeypatch.setattr(learned_aim, "REFINE_STEPS", 500)
    aim_w = learned_aim.AimNet().init(jax.random.key(0), jnp.zeros(2))["params"]
    off_w = learned_aim.OffsetNet().init(jax.random.key(1), jnp.zeros(2))["params"]
    fitted = jax.jit(lambda w: learned_aim.fit_offset(jax.random.key(2), w, aim_w, PARAMS))(off_w)
    pucks = jnp.float32([[-6.0, 3.0], [-9.0, 1.5], [-4.0, -2.0], [-8.0, -3.5]])
    x = learned_aim.scaled_pucks(pucks, PARAMS)
    got = np.rad2deg(np.asarray(learned_aim.OffsetNet().apply({"params": fitted}, x)))
    np.testing.assert_allclose(got, [0.6, 0.6, -0.6, -0.6], atol=0.15)


@pytest.mark.integration
def test_the_flown_returns_are_the_rollouts_and_beat_the_searched_aim_where_its_margin_costs():
    # the refinement's grid, and one offset of 17 degrees that misses
    offsets = jnp.concatenate([jnp.asarray(learned_aim.REFINE_OFFSETS), jnp.float32([0.3])])

    @jax.jit  # one program
    def flown_and_played(theta):
        def played(t):
            teacher = OnState(lambda s: aimed.aimed_teacher_action(s, PARAMS, 100.0, t))
            out = rollout(ENV, PARAMS, PUCK, teacher)
            return out.ret, out.goal

        return (learned_aim.flown_returns(PUCK[None], theta[None], offsets, PARAMS)[0],
                learned_aim.flown_returns(PUCK[None], theta[None], offsets, PARAMS, 100.0)[0],
                *jax.vmap(played)(theta + offsets))

    theta = aimed.aim(PUCK, PARAMS, 100.0, "modes")
    flown, bonused, ret, goal = (np.asarray(x) for x in flown_and_played(theta))
    np.testing.assert_allclose(flown, ret, rtol=1e-6)
    np.testing.assert_allclose(bonused, ret + 100.0 * goal, rtol=1e-6)
    assert goal[centre := len(learned_aim.REFINE_OFFSETS) // 2] and not goal.all()  # and misses
    assert len(np.unique(flown)) > 5  # the aim matters
    best = float(np.max(learned_aim.window_min(jnp.asarray(flown[:-1]),
                                               learned_aim.REFINE_WINDOW)))
    assert best - flown[centre] > 10.0, (best, flown[centre])  # measured: about 50 of some 600


def test_the_controller_of_a_run_without_a_learned_aim_is_refused(tmp_path):
    from gdqn_jax.policy import controller_policy

    class Fake:  # only what controller_policy reads
        params = {"params": {"q": {}}}
        folder = tmp_path

    with pytest.raises(ValueError, match="not a features=learned_aim run"):
        controller_policy(Fake())
