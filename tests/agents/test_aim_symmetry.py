"""The learned aim's fit settings (`aim_width`, `aim_fit_pucks`, `aim_fit_steps`) and its
mirror-symmetric network (`aim_symmetric`): the equivariance exactly, the centre line's tie, the
plain network unchanged, and bad settings refused."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gdqn_jax
from gdqn_jax import cli
from gdqn_jax.agents import learned_aim
from gdqn_jax.agents.common import TrainConfig

PARAMS = gdqn_jax.make()[1]
MIRROR = jnp.float32([1.0, -1.0])
SWAP = [0, 2, 1]  # direct, off +y, off -y: the mirror swaps the two bank modes


def _net(symmetric, hidden=(16, 16)):
    net = learned_aim.AimNet(hidden, symmetric)
    return net, net.init(jax.random.key(3), jnp.zeros(2))["params"]


def test_the_symmetric_network_is_equivariant_under_the_mirror_exactly():
    net, w = _net(True)
    x = jax.random.uniform(jax.random.key(4), (32, 2), minval=-1.0, maxval=1.0)
    logits, angles = jax.jit(net.apply)({"params": w}, x)
    m_logits, m_angles = jax.jit(net.apply)({"params": w}, x * MIRROR)
    np.testing.assert_array_equal(m_logits, logits[:, SWAP])
    np.testing.assert_array_equal(m_angles, -angles[:, SWAP])
    # so its aim turns over with the puck (off the centre line, where no two modes tie)
    pucks = jnp.stack([jnp.linspace(-11.0, -2.0, 32), jnp.linspace(-4.5, 4.5, 32) + 0.07], -1)
    aim = lambda p: learned_aim.fitted_aim(w, p, PARAMS, symmetric=True)  # noqa: E731
    np.testing.assert_array_equal(aim(pucks * MIRROR), -aim(pucks))
    # a plain network of the same weights is not
    plain = learned_aim.AimNet((16, 16)).apply({"params": w}, x * MIRROR)[1]
    assert not np.allclose(plain, -learned_aim.AimNet((16, 16)).apply({"params": w},
                                                                       x)[1][:, SWAP])


def test_on_the_centre_line_the_bank_modes_tie_and_mirror_each_other():
    net, w = _net(True)
    x = jnp.stack([jnp.linspace(-1.0, 1.0, 9), jnp.zeros(9)], -1)
    logits, angles = net.apply({"params": w}, x)
    np.testing.assert_array_equal(logits[:, 1], logits[:, 2])
    np.testing.assert_array_equal(angles[:, 1], -angles[:, 2])
    np.testing.assert_array_equal(angles[:, 0], 0.0)  # the direct strike goes straight


def test_the_plain_network_is_the_mlp_by_hand_and_its_widths_are_read_from_its_weights():
    net, w = _net(False, (16, 8, 4))
    assert learned_aim.aim_hidden(w) == (16, 8, 4)
    assert learned_aim.aim_hidden(learned_aim.AimNet().init(
        jax.random.key(0), jnp.zeros(2))["params"]) == learned_aim.AIM_HIDDEN
    x = np.float32([[0.3, -0.8], [-1.0, 0.5]])
    h = x
    for i in range(3):
        h = np.maximum(h @ np.asarray(w[f"Dense_{i}"]["kernel"]) + np.asarray(
            w[f"Dense_{i}"]["bias"]), 0.0)
    out = h @ np.asarray(w["Dense_3"]["kernel"]) + np.asarray(w["Dense_3"]["bias"])
    logits, angles = net.apply({"params": w}, x)
    np.testing.assert_allclose(np.concatenate([logits, angles], -1), out, rtol=1e-5,
                               atol=1e-6)


def test_the_fit_settings_reach_the_fit(monkeypatch):
    # the fit's pucks and steps are its arguments: 64 pucks, 3 steps, on a symmetric network
    seen = {}
    real = learned_aim.adam_fit

    def spy(key, weights, loss, steps, num):
        seen.update(steps=steps, num=num)
        return real(key, weights, loss, steps, num)

    monkeypatch.setattr(learned_aim, "adam_fit", spy)
    # labels without the search (its compile is not the subject): every puck straight, angle 0
    monkeypatch.setattr(learned_aim, "aim_labels", lambda pucks, *a: (
        jnp.zeros(pucks.shape[0]), jnp.zeros(pucks.shape[0], jnp.int32)))
    net, w = _net(True)
    fitted = learned_aim.fit_aim(jax.random.key(1), w, PARAMS, 100.0, "modes", None, 64, 3,
                                 symmetric=True)
    assert seen == {"steps": 3, "num": 64}
    assert not np.array_equal(np.asarray(fitted["Dense_0"]["kernel"]),
                              np.asarray(w["Dense_0"]["kernel"]))


def test_the_trainer_builds_the_aim_network_the_settings_ask_for():
    from gdqn_jax.agents.gdqn import make_q_network

    config = TrainConfig.from_settings(features="learned_aim", aim_width=12,
                                       aim_symmetric=True).validate()
    net, _ = make_q_network(config, PARAMS)
    w = jax.jit(net.init)(jax.random.key(0), jnp.zeros(8))["params"]["aim"]
    assert learned_aim.aim_hidden(w) == (12, 12, 12)
    assert net.aim_symmetric


@pytest.mark.parametrize("symmetric", [False, True])
def test_the_trainers_fit_is_told_the_runs_aim_symmetric(monkeypatch, symmetric):
    """make_components' aim fit (the one init runs) passes aim_symmetric to the fit, with the
    run's fit settings: a fit on the other network would leave weights that the run's
    (symmetric or plain) network reads as another aim."""
    from gdqn_jax.agents.gdqn import make_components
    from gdqn_jax.env.strike import StrikeEnv

    seen = []

    def spy(key, weights, params, bonus, search, margin, num_pucks, steps, symmetric=False):
        seen.append(dict(num_pucks=num_pucks, steps=steps, symmetric=symmetric))
        return weights

    monkeypatch.setattr(learned_aim, "fit_aim", spy)
    config = TrainConfig.from_settings(features="learned_aim", aim_width=8, aim_fit_pucks=32,
                                       aim_fit_steps=3, aim_symmetric=symmetric)
    c = make_components(config, StrikeEnv(), PARAMS)
    params = c.net.init(jax.random.key(0), jnp.zeros(8))
    c.fit_params(jax.random.key(0), params)
    assert seen == [dict(num_pucks=32, steps=3, symmetric=symmetric)]


@pytest.mark.parametrize("setting, value, python, features", [
    ("aim_width", "0", 0, "learned_aim"),
    ("aim_fit_pucks", "-4", -4, "learned_aim"),
    ("aim_fit_steps", "1.5", 1.5, "learned_aim"),
    ("aim_symmetric", "2", 2, "learned_aim"),
    ("aim_symmetric", "1", True, "raw"),  # no learned aim to shape
    ("aim_fit_steps", "100", 100, "aim"),
])
def test_a_bad_aim_fit_setting_exits_2_naming_it_and_writes_nothing(tmp_path, capsys, setting,
                                                                     value, python, features):
    out = tmp_path / "run"
    code = cli.main(["train", "--total-steps", "100", "--set", "chunk_steps=100", "--set",
                     f"features={features}", "--set", f"{setting}={value}", "--no-progress",
                     "--out", str(out)])
    assert code == 2
    assert setting in capsys.readouterr().err
    assert not out.exists()
    with pytest.raises(ValueError, match=setting):
        TrainConfig.from_settings(features=features, **{setting: python}).validate()


def test_the_goal_conditioned_symmetric_aim_turns_over_with_the_puck_and_the_goal():
    # the mirror takes (puck y, y_g, a bank off +y) to (-y, -y_g, a bank off -y): the aim of
    # the goal's skill turns over exactly, the direct goal's as well
    from gdqn_jax.agents import skills

    env = PARAMS
    net = skills.goal_aim_net(True)
    w = net.init(jax.random.key(5), jnp.zeros((1, 6)))["params"]
    pucks, gs = skills.sample_pucks_and_goals(jax.random.key(6), 24, env)
    obs = jnp.zeros((24, 8)).at[:, 4].set(pucks[:, 0]).at[:, 6].set(pucks[:, 1])
    obs = jnp.concatenate([obs, gs], -1)
    mirror = jnp.float32([1, 1, 1, 1, 1, 1, -1, 1, -1, -1])  # puck y, y_g, the bank code
    aim = jax.jit(lambda o: skills.learned_skill_aim(
        net.apply({"params": w}, skills.aim_input(o, env)), o[:, 8:]))
    np.testing.assert_array_equal(aim(obs * mirror), -aim(obs))
    assert set(np.asarray(gs[:, 1]).tolist()) == {-1.0, 0.0, 1.0}  # every skill was tried
    # the plain network of the same weights is not equivariant
    plain = skills.goal_aim_net(False)
    aim_plain = lambda o: skills.learned_skill_aim(  # noqa: E731
        plain.apply({"params": w}, skills.aim_input(o, env)), o[:, 8:])
    assert not np.allclose(aim_plain(obs * mirror), -aim_plain(obs))


def test_a_goal_run_takes_the_symmetric_aim():
    from gdqn_jax.agents.common import make_env
    from gdqn_jax.agents.gdqn import make_q_network

    config = TrainConfig.from_settings(goals="uniform", features="learned_aim", teacher="aimed",
                                       aim_symmetric=True).validate()
    net, _ = make_q_network(config, make_env(config)[1])
    assert net.aim_symmetric
    with pytest.raises(ValueError, match="aim_width"):  # the fit's shape stays the recipe's
        TrainConfig.from_settings(goals="uniform", features="learned_aim", aim_width=8).validate()
