"""The learned aim (`features=learned_aim`): its pieces by hand, the aim network frozen under
the Q-network's gradient, and a small fit that learns the teacher's aim."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gdqn_jax
from gdqn_jax.agents import learned_aim
from gdqn_jax.agents.features import feature_size, make_features
from gdqn_jax.teachers import aimed

PARAMS = gdqn_jax.make()[1]


def test_aim_of_takes_the_likeliest_modes_angle():
    logits = jnp.asarray([[0.1, 2.0, -1.0], [3.0, 0.0, 0.0], [0.0, 0.0, 0.5]])
    angles = jnp.asarray([[0.1, 0.6, -0.6], [0.2, 0.7, -0.5], [0.3, 0.8, -0.4]])
    np.testing.assert_allclose(learned_aim.aim_of(logits, angles), [0.6, 0.2, -0.4])


def test_the_puck_input_scales_the_spawn_box_to_the_unit_square():
    obs = jnp.zeros((3, 8)).at[:, 4].set(jnp.asarray([PARAMS.spawn_x_lo, PARAMS.spawn_x_hi,
                                                      -6.2]))
    obs = obs.at[:, 6].set(jnp.asarray([PARAMS.spawn_y_lo, PARAMS.spawn_y_hi, 0.0]))
    # the box is x in [-11.4, -1], y in [-5, 5]: its centre is (-6.2, 0)
    np.testing.assert_allclose(learned_aim.puck_input(obs, PARAMS),
                               [[-1, -1], [1, 1], [0, 0]], atol=1e-6)


def test_the_learned_aim_features_need_the_aim():
    feats = jax.jit(make_features("learned_aim", PARAMS))
    with pytest.raises(ValueError, match="learned aim"):
        feats(jnp.zeros(8))
    # the aim features' layout: the same width, and for the same aim the same values
    assert feature_size("learned_aim") == feature_size("aim")
    obs = jnp.asarray([-17.0, 1.0, 2.0, -1.0, -5.0, 0.0, 3.0, 0.0])
    theta = jnp.float32(-0.4)
    np.testing.assert_array_equal(feats(obs, theta),
                                  jax.jit(make_features("aim", PARAMS))(obs, theta))


def test_the_q_networks_gradient_leaves_the_aim_network_alone():
    net = learned_aim.AimedQNetwork(features=make_features("learned_aim", PARAMS),
                                    env_params=PARAMS, hidden=(8,))
    obs = jnp.asarray([[-17.0, 0.0, 0.0, 0.0, -5.0, 0.0, 1.0, 0.0],
                       [-12.0, 3.0, 2.0, -1.0, -8.0, 0.0, -2.0, 0.0]])
    params = jax.jit(net.init)(jax.random.key(0), obs)
    grads = jax.jit(jax.grad(lambda p: jnp.sum(net.apply(p, obs) ** 2)))(params)["params"]
    assert all(np.all(np.asarray(g) == 0) for g in jax.tree.leaves(grads["aim"]))
    assert any(np.any(np.asarray(g) != 0) for g in jax.tree.leaves(grads["q"]))


@pytest.mark.integration
def test_a_small_fit_learns_the_teachers_aim(monkeypatch):
    # 512 pucks and 600 steps (the default: 16,384 and 4,000); scored on pucks of its own
    monkeypatch.setattr(learned_aim, "FIT_BATCH", 128)
    net = learned_aim.AimNet()
    w0 = net.init(jax.random.key(0), jnp.zeros(2))["params"]
    pucks = jax.random.uniform(jax.random.key(2), (64, 2), minval=jnp.asarray([-11.0, -4.5]),
                               maxval=jnp.asarray([-1.5, 4.5]))

    @jax.jit  # one program: the fit and the labels of the pucks it is scored on
    def fit_and_label(w):
        return (learned_aim.fit_aim(jax.random.key(1), w, PARAMS, 100.0, "modes",
                                    num_pucks=512, steps=600),
                learned_aim.aim_labels(pucks, PARAMS, 100.0, "modes"))

    w, (theta, mode) = fit_and_label(w0)
    obs = jnp.zeros((64, 8)).at[:, 4].set(pucks[:, 0]).at[:, 6].set(pucks[:, 1])
    x = learned_aim.puck_input(obs, PARAMS)

    def scores(params):
        logits, angles = net.apply({"params": params}, x)
        err = np.abs(np.asarray(learned_aim.aim_of(logits, angles) - theta))
        return np.mean(np.asarray(jnp.argmax(logits, -1)) == np.asarray(mode)), np.median(err)

    (acc0, err0), (acc, err) = scores(w0), scores(w)
    assert acc >= 0.8 and acc > acc0, (acc0, acc)  # measured: 0.25 before, 0.92 after
    assert err < np.deg2rad(2.0) and err < err0 / 5, (err0, err)  # 27 and 0.17 degrees
    # the labels: each aim's mode is the wall that its strike, flown through the env by the
    # teacher's controller, touches first (the env's own first_wall at the strike: none is
    # mode 0, +y mode 1, -y mode 2), not strike_mode's formula read back
    struck, wall = jax.jit(jax.vmap(_flown_first_wall))(pucks, theta)
    struck, wall, mode = np.asarray(struck), np.asarray(wall), np.asarray(mode)
    flown = np.where(wall > 0.5, 1, np.where(wall < -0.5, 2, 0))
    assert struck.mean() > 0.9 and set(mode[struck]) == {0, 1, 2}
    assert np.mean(mode[struck] == flown[struck]) >= 0.95, (mode, flown)


def _flown_first_wall(puck, theta):
    """(struck, first_wall) of the episode the aimed teacher's controller flies from `puck`
    towards the contact normal `theta`."""
    from gdqn_jax.env.rollout import rollout
    from gdqn_jax.env.state import state_from_obs
    from gdqn_jax.env.strike import StrikeEnv

    out = rollout(StrikeEnv(), PARAMS, puck, lambda obs: aimed.aimed_teacher_action(
        state_from_obs(obs), PARAMS, 0.0, theta), record=True)
    info, live = out.trajectory.info, out.trajectory.live
    struck = info["strike"] & live
    return jnp.any(struck), jnp.sum(jnp.where(struck, info["first_wall"], 0.0))
