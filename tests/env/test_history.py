"""The history env (`StrikeEnv(history=True)`): its observation ends with the last two commands
chosen and the mallet's previous velocity, by hand; the default env's observation is unchanged;
every state of a history env holds a world, so the history is live on the stationary task."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from gdqn_jax.env import physics
from gdqn_jax.env.params import OBS_SIZE
from gdqn_jax.env.state import HISTORY_SIZE, nominal_world
from gdqn_jax.env.strike import StrikeEnv
from gdqn_jax.env.tasks import task_params

PARAMS = task_params("randomized")


def test_the_history_is_the_last_two_commands_and_the_previous_velocity():
    env = StrikeEnv("paper", "randomized", history=True)
    assert env.obs_size == OBS_SIZE + HISTORY_SIZE
    world = nominal_world(PARAMS).replace(gain=jnp.float32(0.9), delay=jnp.int32(1))
    obs, state = env.reset_at(PARAMS, jnp.asarray([-5.0, 1.0]), jnp.zeros(2), world)
    np.testing.assert_array_equal(np.asarray(obs[OBS_SIZE:]), np.zeros(HISTORY_SIZE))
    grid = env.action_grid(PARAMS)
    step = jax.jit(lambda s, a: env.step(None, s, a, PARAMS))
    obs1, s1, *_ = step(state, 24)  # (+amax, +amax), applied one step later
    obs2, s2, *_ = step(s1, 0)  # (-amax, -amax)
    np.testing.assert_array_equal(np.asarray(obs2[OBS_SIZE:OBS_SIZE + 2]), np.asarray(grid[0]))
    np.testing.assert_array_equal(np.asarray(obs2[OBS_SIZE + 2:OBS_SIZE + 4]),
                                  np.asarray(grid[24]))
    np.testing.assert_array_equal(np.asarray(obs2[OBS_SIZE + 4:]), np.asarray(s1.mallet_vel))
    # by hand: the delay applied nothing at step 0 and grid[24] at step 1, times the gain
    _, v1 = physics.integrate(state.mallet_pos, state.mallet_vel, jnp.zeros(2), PARAMS,
                              jnp.float32(0.9))
    _, v2 = physics.integrate(s1.mallet_pos, v1, grid[24], PARAMS, jnp.float32(0.9))
    np.testing.assert_allclose(np.asarray(s2.mallet_vel), np.asarray(v2), rtol=1e-6)
    np.testing.assert_array_equal(np.asarray(obs2[:OBS_SIZE]),
                                  np.asarray(StrikeEnv("paper", "randomized").observation(s2)))


def test_a_history_env_gives_the_stationary_task_a_world():
    params = task_params("strike")
    plain, hist = StrikeEnv("paper"), StrikeEnv("paper", history=True)
    key = jax.random.key(4)
    obs, state = plain.reset(key, params)
    obs_h, state_h = hist.reset(key, params)
    assert state.world is None and state_h.world is not None
    np.testing.assert_array_equal(np.asarray(obs_h[:OBS_SIZE]), np.asarray(obs))
    # a state with no world (from state_at) is stepped in the nominal world, history and all
    o, s, *_ = hist.step(None, state, 24, params)
    assert s.world is not None and o.shape == (OBS_SIZE + HISTORY_SIZE,)
    np.testing.assert_array_equal(np.asarray(o[OBS_SIZE:OBS_SIZE + 2]),
                                  np.asarray(hist.action_grid(params)[24]))


def test_the_features_of_a_history_observation_end_with_its_scaled_history():
    from gdqn_jax.agents.features import history_scale, make_features

    obs = jnp.arange(OBS_SIZE + HISTORY_SIZE, dtype=jnp.float32) / 7.0 - 0.5
    for kind in ("raw", "line"):
        f = make_features(kind, PARAMS)
        got, plain = np.asarray(f(obs)), np.asarray(f(obs[:OBS_SIZE]))
        np.testing.assert_array_equal(got[:plain.shape[0]], plain)
        np.testing.assert_allclose(got[plain.shape[0]:],
                                   np.asarray(obs[OBS_SIZE:] / history_scale(PARAMS)), rtol=1e-6)


def test_history_refuses_the_feature_sets_that_search_an_aim():
    import pytest

    from gdqn_jax.agents.config import TrainConfig

    TrainConfig.from_settings(history=True, features="line").validate()
    with pytest.raises(ValueError, match="task.history"):
        TrainConfig.from_settings(history=True, features="aim").validate()


def test_a_history_run_plays_and_evaluates_the_same_strike(tmp_path, capsys):
    # A tiny run of the randomized task that reads the history: `play` flies it in a history
    # env, and its left layout's return is the one its evaluation logged.
    import csv
    import re

    import pytest

    from gdqn_jax.cli import main

    out = tmp_path / "run"
    assert main(["train", "--task", "randomized", "--set", "history=1", "--total-steps", "100",
                 "--set", "chunk_steps=50", "--set", "buffer_size=100", "--set", "batch_size=8",
                 "--set", "hidden=8", "--set", "learning_starts=32", "--set",
                 "num_eval_layouts=2", "--no-progress", "--no-gif", "--no-plot",
                 "--out", str(out)]) == 0
    rows = list(csv.DictReader((out / "metrics.csv").open()))
    capsys.readouterr()
    assert main(["play", str(out), "--layout", "left"]) == 0
    line = capsys.readouterr().out.splitlines()[-1]
    played = float(re.search(r"return (-?[0-9.]+)", line).group(1))
    assert played == pytest.approx(float(rows[-1]["eval_left_return"]), abs=1e-3), line
