"""EnvParams: the presets, validation of bad input, and a batch of parameter sets through step."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gdqn_jax
from gdqn_jax import EnvParams, EnvState

ENV, PAPER = gdqn_jax.make("AirHockeyStrike-v0", preset="paper")
_, SI = gdqn_jax.make("AirHockeyStrike-v0", preset="si")
STEP_BATCH = jax.jit(jax.vmap(ENV.step, in_axes=(None, 0, None, 0)))


def _state(mallet, mallet_vel, puck):
    f = lambda v: jnp.asarray(v, jnp.float32)
    return EnvState(mallet_pos=f(mallet), mallet_vel=f(mallet_vel), puck_pos=f(puck),
                    puck_vel=f((0.0, 0.0)), time=jnp.zeros((), jnp.int32))


# ----------------------------------------------------------------------------------- presets


def test_paper_preset_holds_the_constants_of_the_paper_and_the_authors_code():
    expected = dict(x_min=-20.0, x_max=20.0, y_max=10.0, goal_half_width=2.0, puck_radius=1.0,
                    mallet_radius=2.0, dt=0.05, max_speed=10.0, max_accel=10.0, restitution=0.99,
                    max_steps_in_episode=150, home_x=-17.0, home_y=0.0, spawn_x_lo=-11.4,
                    spawn_x_hi=-1.0, spawn_y_lo=-5.0, spawn_y_hi=5.0, strike_bonus=50.0,
                    accuracy_scale=100.0, accuracy_window=1.0, accuracy_decay=2.0,
                    time_penalty=0.5, target_y=0.0, bank=0, backward_strike_zero=0,
                    impact_model=0)
    for name, value in expected.items():
        np.testing.assert_allclose(np.asarray(getattr(PAPER, name)), value, rtol=1e-6,
                                   err_msg=name)
    assert PAPER.max_steps_in_episode.dtype == jnp.int32


def test_si_preset_is_the_real_table_in_metres():
    # Air Hockey Challenge: 1.948 m x 1.038 m, goal 0.25 m, radii 0.03165 / 0.04815 m.
    np.testing.assert_allclose(float(SI.x_max - SI.x_min), 1.948, rtol=1e-6)
    np.testing.assert_allclose(float(2 * SI.y_max), 1.038, rtol=1e-6)
    np.testing.assert_allclose(float(2 * SI.goal_half_width), 0.25, rtol=1e-6)
    np.testing.assert_allclose(float(SI.puck_radius), 0.03165, rtol=1e-6)
    np.testing.assert_allclose(float(SI.mallet_radius), 0.04815, rtol=1e-6)
    np.testing.assert_allclose(float(SI.max_speed), 2.0, rtol=1e-6)


@pytest.mark.parametrize("preset", ["paper", "si"])
def test_presets_validate_and_every_field_is_a_scalar_array(preset):
    params = gdqn_jax.make_params(preset)
    # re-validating a valid preset is the identity
    from gdqn_jax.env.params import validate

    assert validate(params) is params
    for f in dataclasses.fields(EnvParams):
        leaf = getattr(params, f.name)
        assert isinstance(leaf, jax.Array), f.name
        assert leaf.shape == (), f.name


def test_the_name_may_carry_the_gymnasium_namespace():
    _, params = gdqn_jax.make("gdqn_jax/AirHockeyStrike-v0", restitution=0.5)
    assert float(params.restitution) == 0.5


def test_overrides_replace_only_the_named_fields():
    _, params = gdqn_jax.make(restitution=0.0, time_penalty=2.0)
    assert float(params.restitution) == 0.0
    assert float(params.time_penalty) == 2.0
    assert float(params.wall_restitution) == pytest.approx(0.99)
    _, params = gdqn_jax.make(restitution=1.0)  # both ends of [0, 1] are legal
    assert float(params.restitution) == 1.0


# ----------------------------------------------------------------------------------- bad input


def _raises_naming(match_name, match_value=None, name="AirHockeyStrike-v0", **kw):
    with pytest.raises(ValueError) as err:
        gdqn_jax.make(name, **kw)
    msg = str(err.value)
    assert match_name in msg, msg
    if match_value is not None:
        assert match_value in msg, msg
    return msg


def test_unknown_env_name():
    _raises_naming("AirHockeyPass-v9", name="AirHockeyPass-v9")


def test_unknown_preset():
    _raises_naming("metric", preset="metric")


def test_unknown_override():
    _raises_naming("restitutoin", restitutoin=0.5)


@pytest.mark.parametrize("value", [-0.25, 1.5, 2.0])  # exact in float32, so the message is exact
def test_restitution_outside_unit_interval(value):
    _raises_naming("restitution", str(value), restitution=value)
    _raises_naming("wall_restitution", str(value), wall_restitution=value)


def test_the_message_shows_the_value_as_given():
    _raises_naming("restitution", "= 1.01:", restitution=1.01)


@pytest.mark.parametrize(
    "name", ["dt", "puck_radius", "mallet_radius", "max_speed", "max_accel", "y_max",
             "goal_half_width"])
@pytest.mark.parametrize("value", [0.0, -1.0])
def test_non_positive_step_radii_and_limits(name, value):
    _raises_naming(name, str(value), **{name: value})


@pytest.mark.parametrize(
    "override, name",
    [
        (dict(spawn_y_hi=9.5), "spawn_y_hi"),  # the puck centre must stay 1 from the wall at 10
        (dict(spawn_y_lo=-9.5), "spawn_y_lo"),
        (dict(spawn_x_lo=-19.5), "spawn_x_lo"),  # past the agent's goal line at -20 (+ radius)
        (dict(spawn_x_hi=3.0), "spawn_x_hi"),  # across the centre line
        (dict(spawn_x_hi=-0.5), "spawn_x_hi"),  # the puck would overlap the centre line
        (dict(spawn_x_lo=-5.0, spawn_x_hi=-6.0), "spawn_x_lo"),  # empty box
        (dict(spawn_x_lo=-16.0), "spawn_x_lo"),  # reaches the mallet at home (-17, 0)
    ],
)
def test_spawn_box_off_the_table_or_across_the_centre_line(override, name):
    _raises_naming(name, **override)


def test_si_spawn_box_across_the_centre_line():
    _raises_naming("spawn_x_hi", preset="si", spawn_x_hi=0.01)


def test_zero_step_cap():
    _raises_naming("max_steps_in_episode", "0", max_steps_in_episode=0)
    _raises_naming("max_steps_in_episode", max_steps_in_episode=-3)


@pytest.mark.parametrize("value", ["fast", object(), {"a": 1}])
def test_non_numeric_value(value):
    _raises_naming("restitution", restitution=value)


def test_non_finite_value():
    _raises_naming("dt", "nan", dt=float("nan"))
    _raises_naming("max_speed", "inf", max_speed=float("inf"))


def test_none_value_names_the_field():
    _raises_naming("restitution", restitution=None)


def test_huge_step_cap_is_a_value_error_naming_the_field():
    _raises_naming("max_steps_in_episode", max_steps_in_episode=1e10)


def test_fractional_step_cap_is_rejected():
    _raises_naming("max_steps_in_episode", max_steps_in_episode=1.7)


def test_other_range_checks():
    _raises_naming("impact_model", impact_model=2)
    _raises_naming("bank", bank=3)
    _raises_naming("backward_strike_zero", backward_strike_zero=0.5)
    _raises_naming("target_y", target_y=11.0)
    _raises_naming("home_x", home_x=-1.0)  # home across the centre line (x > -r_m)
    _raises_naming("home_y", home_y=9.0)  # home touching the side wall (|y| > 10 - 2)
    _raises_naming("goal_half_width", goal_half_width=12.0)
    _raises_naming("time_penalty", time_penalty=-0.5)


# ----------------------------------------------------------------------------------- batched


def _stack(*ps):
    return jax.tree.map(lambda *leaves: jnp.stack(leaves), *ps)


def test_a_batch_of_parameter_sets_vmaps_through_step():
    """Two parameter sets (the default and one with e = 0.5 and r_time = 1), stacked leaf by leaf,
    step a head-on strike each: the puck leaves at (1 + e) 10 along x.

    Hand numbers (paper geometry, puck at (-5, 0), mallet at (-8.25, 0) moving at (10, 0)):
      e = 0.99: V = 19.9, R = 50 + 19.9^2 + 100 - 0.5 = 50 + 396.01 + 100 - 0.5 = 545.51
      e = 0.5:  V = 15.0, R = 50 + 225 + 100 - 1.0 = 374.0
    """
    _, other = gdqn_jax.make(restitution=0.5, time_penalty=1.0)
    batch = _stack(PAPER, other)
    from gdqn_jax.env.params import validate

    validate(batch)  # a batched parameter set validates too
    state = _state((-8.25, 0.0), (10.0, 0.0), (-5.0, 0.0))
    states = _stack(state, state)
    key = jax.random.key(0)
    obs, new_state, reward, terminated, truncated, info = STEP_BATCH(key, states, 12, batch)
    np.testing.assert_allclose(np.asarray(info["puck_vel_after"]),
                               [[19.9, 0.0], [15.0, 0.0]], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.asarray(reward), [545.51, 374.0], rtol=1e-5)
    assert np.all(np.asarray(terminated)) and not np.any(np.asarray(truncated))
    assert obs.shape == (2, 8)


def test_validate_rejects_one_bad_member_of_a_batch():
    from gdqn_jax.env.params import validate

    bad = PAPER.replace(restitution=jnp.asarray(1.5, jnp.float32))
    with pytest.raises(ValueError, match="restitution"):
        validate(_stack(PAPER, bad))


def test_paper_and_si_presets_stack_and_vmap_together():
    """The two presets share one pytree structure: one compiled step serves both."""
    states = _stack(
        _state((-8.25, 0.0), (10.0, 0.0), (-5.0, 0.0)),
        # si: gap 0.2435 - 0.0798 - ... : mallet 0.09 behind contact distance 0.0798, 2 m/s
        _state((-0.2435 - 0.0798 - 0.05, 0.0), (2.0, 0.0), (-0.2435, 0.0)),
    )
    *_, reward, terminated, _, info = STEP_BATCH(jax.random.key(0), states, 12,
                                                 _stack(PAPER, SI))
    # si: e = 0.8, V = 1.8 * 2 = 3.6, R = 10 + 12.96 + 10 - 0.05 = 32.91
    np.testing.assert_allclose(np.asarray(info["puck_vel_after"])[:, 0], [19.9, 3.6], rtol=1e-5)
    np.testing.assert_allclose(np.asarray(reward), [545.51, 32.91], rtol=1e-5)
    assert np.all(np.asarray(terminated))


@pytest.mark.parametrize("value", [[0.5, 0.6], True])
def test_make_takes_scalars_only(value):
    # a list would give a half-batched EnvParams that cannot vmap; a bool is not a number here
    _raises_naming("restitution", restitution=value)
