"""The Q-network's input features (gdqn_jax.agents.features) and the trainer's `features` option.

The geometric features are checked by hand on the left layout with the mallet at home; the aim
features against the aimed teacher's own plan; the trainer's network takes the wider input.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gdqn_jax import cli
from gdqn_jax.agents.features import FEATURES, feature_size, make_features, obs_scale
from gdqn_jax.agents.gdqn import TrainConfig, make_hparams, make_q_network, make_train
from gdqn_jax.env import StrikeEnv, make_params
from gdqn_jax.teachers import aimed

PARAMS = make_params("paper")
# mallet at home (-17, 0) moving (3, -4); the puck at rest on the left layout (-5, -4)
OBS = jnp.asarray([-17.0, 3.0, 0.0, -4.0, -5.0, 0.0, -4.0, 0.0])


def test_raw_features_are_the_scaled_observation():
    f = make_features("raw", PARAMS)(OBS)
    np.testing.assert_allclose(f, np.asarray(OBS) / np.array([20, 20, 20, 20] * 2), rtol=1e-6)


def test_geom_features_by_hand():
    f = np.asarray(make_features("geom", PARAMS)(OBS))
    assert f.shape == (feature_size("geom"),) == (21,)
    g = f[8:]
    # puck - mallet = (12, -4), over the half-length 20
    np.testing.assert_allclose(g[0:2], [0.6, -0.2], rtol=1e-6)
    # puck -> target (20, 0) is (25, 4): u = (25, 4) / sqrt(641)
    u = np.array([25.0, 4.0]) / np.sqrt(641.0)
    np.testing.assert_allclose(g[2:4], u, rtol=1e-6)
    # (12, -4) in u's frame: (u . d, u_perp . d) with u_perp = (-u_y, u_x)
    d = np.array([12.0, -4.0])
    np.testing.assert_allclose(g[4:6], [u @ d / 20, (-u[1] * d[0] + u[0] * d[1]) / 20],
                               rtol=1e-5)
    v = np.array([3.0, -4.0])
    np.testing.assert_allclose(g[6:8], [u @ v / 10, (-u[1] * v[0] + u[0] * v[1]) / 10],
                               rtol=1e-5)
    np.testing.assert_allclose(g[8], np.sqrt(160.0) / 20, rtol=1e-6)
    # the mallet box is x in [-18, -2], y in [-8, 8]: clearances 1, 8 behind and 15, 8 ahead
    np.testing.assert_allclose(g[9:13], np.array([1.0, 8.0, 15.0, 8.0]) / 20, rtol=1e-5)


def test_aim_features_are_the_aimed_teachers_plan():
    f = np.asarray(jax.jit(make_features("aim", PARAMS))(OBS))
    assert f.shape == (feature_size("aim"),) == (28,)
    a = f[21:]
    theta = float(jax.jit(aimed.aim)(jnp.asarray([-5.0, -4.0]), PARAMS))
    n = np.array([np.cos(theta), np.sin(theta)])
    np.testing.assert_allclose(a[0:2], n, rtol=1e-5)
    # the contact point is r_puck + r_mallet = 3 behind the puck along n
    c = np.array([-5.0, -4.0]) - 3.0 * n
    np.testing.assert_allclose(a[2:4], (c - np.array([-17.0, 0.0])) / 20, rtol=1e-4, atol=1e-6)
    assert a[6] == (1.0 if n[1] >= 0 else -1.0)


def test_intercept_features_are_the_intercepting_teachers_strike():
    from gdqn_jax.env.state import state_from_obs
    from gdqn_jax.teachers import intercept

    moving = OBS.at[5].set(1.0).at[7].set(1.5)  # the puck moving at (1, 1.5)
    f = np.asarray(jax.jit(make_features("intercept", PARAMS))(moving))
    assert f.shape == (feature_size("intercept"),) == (29,)
    p, theta, t = jax.jit(intercept.intercept)(state_from_obs(moving), PARAMS)
    n = np.array([np.cos(float(theta)), np.sin(float(theta))])
    np.testing.assert_allclose(f[21:23], n, rtol=1e-5)
    c = np.asarray(p) - 3.0 * n
    np.testing.assert_allclose(f[23:25], (c - np.array([-17.0, 0.0])) / 20, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(f[28], float(t) / (PARAMS.dt * intercept.CANDIDATES), rtol=1e-5)
    # where the puck will be, not where it is: its contact point moved with it
    at_rest = np.asarray(jax.jit(make_features("aim", PARAMS))(OBS))
    assert not np.allclose(f[23:25], at_rest[23:25], atol=1e-3)


def test_line_features_by_hand():
    """The strike straight at the target, in closed form: the geom features, then the normal
    along puck -> target, the contact point and the run-up start relative to the mallet."""
    f = np.asarray(make_features("line", PARAMS)(OBS))
    assert f.shape == (feature_size("line"),) == (28,)
    np.testing.assert_array_equal(f[:21], np.asarray(make_features("geom", PARAMS)(OBS)))
    a = f[21:]
    n = np.array([25.0, 4.0]) / np.sqrt(641.0)  # puck (-5, -4) -> target (20, 0)
    np.testing.assert_allclose(a[0:2], n, rtol=1e-6)
    c = np.array([-5.0, -4.0]) - 3.0 * n  # r_puck + r_mallet = 3 behind the puck
    np.testing.assert_allclose(a[2:4], (c - np.array([-17.0, 0.0])) / 20, rtol=1e-5)
    # run-up: 20 steps of 0.05 s to 10 (0.05^2 * 10 * 20 * 19 / 2 = 4.75) plus 2 steps' coast
    # (1.0), back along (+1, +1) from c; y stops at the box's -8 plus its margin of
    # 0.1 * 10 * 0.05 + 1e-4 * 10 = 0.051
    start = np.array([c[0] - 5.75, -8.0 + 0.051])
    np.testing.assert_allclose(a[4:6], (start - np.array([-17.0, 0.0])) / 20, rtol=1e-5)
    assert a[6] == 1.0


def test_features_take_any_leading_axes_and_match_one_by_one():
    feats = make_features("geom", PARAMS)
    batch = jnp.stack([OBS, OBS.at[4].set(-8.0), OBS.at[6].set(3.0)]).reshape(3, 1, 8)
    out = feats(batch)
    assert out.shape == (3, 1, 21)
    for i in range(3):
        np.testing.assert_array_equal(out[i, 0], feats(batch[i, 0]))


def test_an_unknown_feature_set_is_refused_by_name():
    with pytest.raises(ValueError, match="features must be one of raw, geom, line, learned_aim, "
                                         "aim, advice, intercept"):
        make_features("polar", PARAMS)
    with pytest.raises(ValueError, match=r"TrainConfig.network.features = 'polar'"):
        TrainConfig.from_settings(features="polar").validate()
    with pytest.raises(ValueError,
                       match=r"TrainConfig.network.features = 'geom': DDPG supports only"):
        TrainConfig.from_settings(algo="ddpg", features="geom").validate()
    assert FEATURES == ("raw", "geom", "line", "learned_aim", "aim", "advice", "intercept")


def test_the_cli_refuses_an_unknown_feature_set_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "run"
    assert cli.main(["train", "--set", "features=polar", "--out", str(out),
                     "--no-progress"]) == 2
    assert "TrainConfig.network.features = 'polar'" in capsys.readouterr().err
    assert not out.exists()


def test_the_trainer_feeds_the_features_to_its_network():
    cfg = TrainConfig.from_settings(total_steps=120, chunk_steps=60, buffer_size=240, batch_size=8,
                                    hidden=(8,), learning_starts=40, num_eval_layouts=2,
                                    features="geom")
    trainer = make_train(cfg, StrikeEnv(), PARAMS)
    hp = make_hparams("gdqn")
    ts = trainer.init(jax.random.key(0), hp)
    kernel = ts.params["params"]["torso"]["Dense_0"]["kernel"]
    assert kernel.shape == (21, 8)
    assert ts.buffer.layout.width == 21 + 1 + 1 + 21 + 1  # the features are stored
    q = trainer.q_values(ts.params, jnp.stack([OBS, OBS]))
    assert q.shape == (2, 25)
    first_obs = ts.obs
    ts, m = jax.jit(trainer.run_chunk)(ts, hp)
    assert int(ts.updates) == 60 - 40 + 1 and np.isfinite(float(m.loss))
    # slot 0 holds the features of the first observation, which the network takes as they are
    stored = ts.buffer.data.obs[0]
    np.testing.assert_allclose(stored, make_features("geom", PARAMS)(first_obs), rtol=1e-6)
    net, _ = make_q_network(cfg, PARAMS)
    np.testing.assert_allclose(trainer.q_values(ts.params, first_obs),
                               net.apply(ts.params, stored), rtol=1e-5, atol=1e-5)


def test_aim_features_follow_the_aimed_teachers_goal_bonus():
    # at (-8, -2) the reward's best normal (22.25 deg) is a near miss; a goal bonus of 100 turns
    # the aim to a goal (about 36 deg): the features show the aim of the teacher that guides
    obs = OBS.at[4].set(-8.0).at[6].set(-2.0)
    puck = jnp.asarray([-8.0, -2.0])
    normals = {}
    for bonus in (0.0, 100.0):
        f = np.asarray(jax.jit(make_features("aim", PARAMS, bonus))(obs))
        theta = float(jax.jit(aimed.aim)(puck, PARAMS, bonus))
        np.testing.assert_allclose(f[21:23], [np.cos(theta), np.sin(theta)], rtol=1e-5)
        normals[bonus] = np.degrees(np.arctan2(f[22], f[21]))
    assert normals[100.0] - normals[0.0] > 10.0


# key 1: both tables end an episode within 60 steps; guided and unguided steps both occur
KEY = 1


@pytest.mark.integration
def test_advice_features_one_hot_the_teachers_action_and_the_guide_plays_it():
    # features="advice" are the aim features plus the aimed teacher's action one-hot; with
    # teacher="aimed" the trainer's guided steps read their action off them instead of a second
    # search, and imitation=2 stores the teacher's label on every step, the learner's own
    # (unguided) ones too. The trainer searches each table's aim once per episode, at its reset,
    # and carries it (TrainState.aim). Each stored row's observation is recovered from its first
    # 8 entries (obs / obs_scale) and the teacher called on it afresh, searching its own aim:
    # every label must be its action, the advice one-hot that action, the first 28 entries the
    # aim features, a guided step's action the label, and the carried aims the current pucks'.
    bonus, env = 100.0, StrikeEnv()
    cfg = TrainConfig.from_settings(total_steps=240, chunk_steps=120, buffer_size=240, batch_size=8,
                                    hidden=(8,), learning_starts=40, num_eval_layouts=2,
                                    imitation=2, teacher="aimed", features="advice",
                                    aim_goal_bonus=bonus, num_envs=2)
    trainer = make_train(cfg, env, PARAMS)
    hp = make_hparams("gdqn", eps_p=0.5)
    ts0 = jax.jit(trainer.init)(jax.random.key(KEY), hp)  # jitted: eagerly the search takes 20 s
    ts, _ = jax.jit(trainer.run_chunk)(ts0, hp)
    data = ts.buffer.data
    stored, nxt, label, action, guided, done = (np.asarray(x[:120]) for x in (
        data.obs, data.next_obs, data.teacher, data.action, data.guided, data.terminated))
    assert stored.shape == (120, feature_size("advice")) == (120, 28 + 25)
    scale = np.asarray(obs_scale(PARAMS))
    obs = stored[:, :8] * scale
    np.testing.assert_allclose(obs[:2], ts0.obs, rtol=1e-6, atol=1e-6)

    def fresh(o):
        a = aimed.aimed_teacher_action(aimed.state_from_obs(o), PARAMS, bonus)
        return a, make_features("advice", PARAMS, bonus)(o)

    # one program for every fresh search: the stored observations, the next observations that
    # are not terminal (a strike moves the puck), and the tables' observations now
    live = ~done
    now = np.asarray(ts.obs)
    every = np.concatenate([obs, nxt[live, :8] * scale, now])
    teacher_all, adv_all = (np.asarray(x) for x in jax.jit(jax.vmap(fresh))(every))
    n, m = len(obs), int(live.sum())
    teacher, adv_f = teacher_all[:n], adv_all[:n]
    # both kinds of step, an episode end, more than one advised action on each
    assert guided.any() and (~guided).any() and done.any()
    assert len(set(teacher[guided].tolist())) > 1 and len(set(teacher[~guided].tolist())) > 1
    np.testing.assert_array_equal(label, teacher)  # guided and unguided steps alike
    np.testing.assert_array_equal(stored[:, 28:], np.eye(25, dtype=np.float32)[teacher])
    np.testing.assert_allclose(stored, adv_f, rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(action[guided], teacher[guided])  # the guide plays it
    assert (action[~guided] != teacher[~guided]).any()  # the learner's own steps are not its
    np.testing.assert_allclose(nxt[live], adv_all[n:n + m], rtol=1e-5, atol=1e-6)
    # episodes ended mid-chunk (new aims searched), and the carried aims are the pucks' now:
    # the contact normal (cos, sin) of the aim features (columns 21-22)
    assert int(ts.episodes) >= 1
    aim = np.asarray(ts.aim)
    np.testing.assert_allclose(np.stack([np.cos(aim), np.sin(aim)], axis=1),
                               adv_all[n + m:, 21:23], rtol=0, atol=1e-6)


def test_features_refuse_an_aim_they_do_not_use():
    with pytest.raises(ValueError, match="features 'geom' take no aim"):
        make_features("geom", PARAMS)(jnp.zeros(8), aim=jnp.float32(0))
