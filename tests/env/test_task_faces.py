"""The named tasks through every face: Gymnasium ids (checker, make_vec), the gymnax view."""

from __future__ import annotations

import warnings

import gymnasium
import jax
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import gdqn_jax
from gdqn_jax.env.tasks import task_params
from gdqn_jax.wrappers.gym import AirHockeyStrikeGym
from gdqn_jax.wrappers.gym_vector import AirHockeyStrikeVectorGym
from gdqn_jax.wrappers.registration import TASK_ENV_IDS

MOVING_IDS = [TASK_ENV_IDS["moving"], TASK_ENV_IDS["randomized"]]


@pytest.mark.parametrize("env_id", MOVING_IDS)
@pytest.mark.parametrize("preset", ["paper", "si"])
def test_the_task_ids_pass_the_checker(env_id, preset):
    env = gymnasium.make(env_id, preset=preset, render_mode="rgb_array").unwrapped
    assert isinstance(env, AirHockeyStrikeGym) and env.params == task_params(env.task, preset)
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        check_env(env)
    assert [str(w.message) for w in record if issubclass(w.category, UserWarning)] == []


@pytest.mark.parametrize("env_id", MOVING_IDS)
def test_a_random_rollout_stays_in_the_observation_space_and_ends(env_id):
    env = gymnasium.make(env_id)
    obs, _ = env.reset(seed=3)
    ends = {"strike": 0, "wall": 0, "own_goal": 0, "escaped": 0, "truncated": 0}
    rng = np.random.default_rng(0)
    for _ in range(600):
        assert env.observation_space.contains(obs)
        obs, _, terminated, truncated, info = env.step(int(rng.integers(25)))
        if terminated or truncated:
            for name in ("strike", "wall", "own_goal", "escaped"):
                ends[name] += info[name]
            ends["truncated"] += truncated
            obs, _ = env.reset()
    assert sum(ends.values()) > 3
    # the first reset's puck moves (speed U[0, 3]: zero with probability 0)
    obs, _ = env.reset(seed=3)
    assert np.hypot(obs[5], obs[7]) > 0.0


def test_make_vec_runs_the_task_and_equals_the_single_env():
    env_id = TASK_ENV_IDS["randomized"]
    vec = gymnasium.make_vec(env_id, num_envs=3)
    assert isinstance(vec.unwrapped, AirHockeyStrikeVectorGym)
    assert vec.unwrapped.params == task_params("randomized")
    obs, _ = vec.reset(seed=5)
    single = gymnasium.make(env_id)
    for i in range(3):
        np.testing.assert_array_equal(obs[i], single.reset(seed=5 + i)[0])
    for _ in range(4):
        obs, reward, terminated, truncated, info = vec.step(np.array([24, 0, 12]))
    assert obs.shape == (3, 8) and "escaped" in info and "own_goal" in info


def test_a_fixed_layout_with_a_velocity_and_the_velocity_needs_the_layout():
    env = gymnasium.make(TASK_ENV_IDS["moving"])
    obs, _ = env.reset(seed=0, options={"puck_xy": (-5.0, 0.0), "puck_vel": (1.0, -2.0)})
    np.testing.assert_array_equal(obs[[4, 6, 5, 7]], [-5.0, 0.0, 1.0, -2.0])
    with pytest.raises(ValueError, match=r"options\['puck_vel'\] needs options\['puck_xy'\]"):
        env.reset(options={"puck_vel": (1.0, 0.0)})
    with pytest.raises(ValueError, match=r"options\['puck_vel'\] = 'fast'"):
        env.reset(options={"puck_xy": (-5.0, 0.0), "puck_vel": "fast"})


def test_an_unknown_task_is_refused_by_every_face():
    with pytest.raises(ValueError, match=r"unknown task 'spinning'"):
        AirHockeyStrikeGym(task="spinning")
    with pytest.raises(ValueError, match=r"unknown task 'spinning'"):
        AirHockeyStrikeVectorGym(2, task="spinning")
    with pytest.raises(ValueError, match=r"unknown task 'spinning'"):
        gdqn_jax.StrikeEnv(task="spinning")


def test_the_gymnax_view_of_a_task_draws_its_episodes():
    env, params = gdqn_jax.make("AirHockeyStrikeRandomized-v0")
    view = gdqn_jax.as_gymnax(env)
    assert view.name == "AirHockeyStrikeRandomized-v0"
    assert view.default_params == params == env.default_params
    keys = jax.random.split(jax.random.key(0), 64)
    obs, states = jax.vmap(view.reset, in_axes=(0, None))(keys, None)
    assert np.ptp(np.asarray(states.world.gain)) > 0.2
    low, high = view.observation_space(None).low, view.observation_space(None).high
    assert np.all(np.asarray(obs) >= np.asarray(low)) and np.all(np.asarray(obs) <= high)
    _, states, reward, done, info = jax.vmap(view.step, in_axes=(0, 0, None, None))(
        keys, states, 12, None)
    assert reward.shape == (64,) and "escaped" in info
