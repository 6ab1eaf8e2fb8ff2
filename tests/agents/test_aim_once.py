"""The aim is searched once per episode: the trainer carries each table's aim from its reset,
and what it stores and plays must be what a fresh search on every observation gives."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gdqn_jax
from gdqn_jax.agents.features import make_features, obs_scale
from gdqn_jax.agents.gdqn import TrainConfig, make_hparams, make_train
from gdqn_jax.env import aimed
from gdqn_jax.env.params import NUM_ACTIONS


def test_the_carried_aim_gives_the_features_and_labels_of_a_search_at_every_step():
    # short episodes (cap 12), so tables reset inside the chunk; half the episodes guided
    env, params = gdqn_jax.make(max_steps_in_episode=12)
    bonus = 100.0
    cfg = TrainConfig(total_steps=96, chunk_steps=96, buffer_size=96, batch_size=4,
                      hidden=(8,), learning_starts=100_000, num_eval_layouts=1, num_envs=2,
                      features="advice", teacher="aimed", imitation=2, aim_goal_bonus=bonus)
    trainer = make_train(cfg, env, params)
    hp = make_hparams("gdqn", eps_p=0.5, epsilon_warmup=0, epsilon_end=0.5)
    ts = jax.jit(trainer.init)(jax.random.key(2), hp)
    ts, m = jax.jit(trainer.run_chunk)(ts, hp)
    assert int(m.episodes) >= 4  # resets happened, so new aims were searched mid-chunk
    data = ts.buffer.data
    x, nx = np.asarray(data.obs), np.asarray(data.next_obs)
    scale = np.asarray(obs_scale(params))
    obs, next_obs = x[:, :8] * scale, nx[:, :8] * scale
    searched = jax.jit(make_features("advice", params, bonus))
    # every stored observation: its puck at rest, its features those of a fresh search
    np.testing.assert_allclose(x, np.asarray(searched(obs)), rtol=0, atol=1e-5)
    # next observations that are not terminal (a strike moves the puck) likewise
    live = ~np.asarray(data.terminated)
    assert live.sum() > 80
    np.testing.assert_allclose(nx[live], np.asarray(searched(next_obs[live])), rtol=0,
                               atol=1e-5)
    # the labels: the teacher's action in a fresh search's advice, on every stored state
    want = np.argmax(np.asarray(searched(obs))[:, -NUM_ACTIONS:], axis=1)
    np.testing.assert_array_equal(np.asarray(data.teacher), want)
    guided = np.asarray(data.guided)
    assert guided.any() and not guided.all()
    np.testing.assert_array_equal(np.asarray(data.action)[guided], want[guided])
    # the carried aims are the current layouts' aims
    np.testing.assert_allclose(
        np.asarray(ts.aim),
        np.asarray(jax.vmap(lambda p: aimed.aim(p, params, bonus))(ts.env_state.puck_pos)),
        rtol=0, atol=1e-6)


def test_features_refuse_an_aim_they_do_not_use():
    _, params = gdqn_jax.make()
    with pytest.raises(ValueError, match="features 'geom' take no aim"):
        make_features("geom", params)(jnp.zeros(8), aim=jnp.float32(0))
