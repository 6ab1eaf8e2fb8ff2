"""The goal run's mirror augmentation (TrainConfig.task.mirror_prob, skills.mirror_rows): the action
grid's mirror by hand, the env and the skill teacher turned over with the table (what makes a
mirrored row a true transition), the rows it turns, and bad settings refused."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gdqn_jax.agents import replay, skills
from gdqn_jax.agents.common import TrainConfig
from gdqn_jax.env import actions, goals
from gdqn_jax.env.state import state_from_obs
from gdqn_jax.teachers import skill_teacher_action

ENV = goals.GoalStrikeEnv()
GP = ENV.default_params
P = GP.env


def test_the_action_mirror_turns_the_lateral_acceleration_over():
    grid = np.asarray(actions.action_grid(P))
    np.testing.assert_array_equal(grid[skills.ACTION_MIRROR], grid * [1.0, -1.0])
    np.testing.assert_array_equal(skills.ACTION_MIRROR[skills.ACTION_MIRROR], np.arange(25))
    assert skills.ACTION_MIRROR[0] == 4 and skills.ACTION_MIRROR[12] == 12  # by hand


def _teacher(o):
    return skill_teacher_action(state_from_obs(o[:8]), goals.with_goal(P, o[8:]), 100.0)


XY = (-6.0, 1.3)
GOALS = ((0.4, 1.0), (-0.7, 0.0), (0.8, -1.0))


@pytest.fixture(scope="module")
def teacher_episodes():
    """The skill teacher's episodes from XY towards each of GOALS, 60 steps (the env stepped on
    past a strike): (observations [3, 60, 10], actions [3, 60], live [3, 60]: the step is the
    episode's, up to its strike); one compile of the teacher's search."""
    def episode(goal):
        def step(carry, _):
            state, live = carry
            o = goals.goal_observation(state)
            a = _teacher(o)
            _, state, _, term, _, _ = ENV.step(None, state, a, GP)
            return (state, live & ~term), (o, a, live)

        _, state = ENV.reset_at(GP, jnp.float32(XY), goal)
        return jax.lax.scan(step, (state, jnp.bool_(True)), None, 60)[1]

    return tuple(np.asarray(x) for x in jax.jit(jax.vmap(episode))(jnp.float32(GOALS)))


def _episode(xy, goal, acts):
    """The observations and rewards of a fixed action sequence from a layout and goal."""
    obs, state = ENV.reset_at(GP, jnp.float32(xy), jnp.float32(goal))

    def step(state, a):
        o, s, r, term, trunc, _ = ENV.step(None, state, a, GP)
        return s, (o, r, term)

    _, (o, r, term) = jax.jit(lambda s, a: jax.lax.scan(step, s, a))(
        state, jnp.asarray(acts, jnp.int32))
    return np.concatenate([np.asarray(obs)[None], np.asarray(o)]), np.asarray(r), np.asarray(term)


@pytest.mark.parametrize("k", [0, 1])
def test_the_mirrored_episode_is_the_episode_turned_over(teacher_episodes, k):
    # the skill teacher's episode, then the same actions mirrored from the mirrored layout
    # towards the mirrored goal: the observations turned over and the same rewards, the strike
    # included
    acts = teacher_episodes[1][k]
    goal = GOALS[k]
    obs, rew, term = _episode(XY, goal, acts)
    m_obs, m_rew, m_term = _episode((XY[0], -XY[1]), (-goal[0], -goal[1]),
                                    skills.ACTION_MIRROR[acts])
    np.testing.assert_allclose(m_obs, obs * skills.OBS_MIRROR, atol=1e-4)
    np.testing.assert_allclose(m_rew, rew, rtol=1e-5, atol=1e-4)
    np.testing.assert_array_equal(m_term, term)
    assert term.any() and rew.max() > 50.0  # the episode strikes the puck


def test_the_skill_teachers_label_turns_over_with_the_table(teacher_episodes):
    # its searched aim is symmetric to 0.05 degrees, so its grid label at a mirrored state is the
    # mirror of its label, here at the states of its own episodes towards three goals
    obs, labels, live = (x.reshape(-1, *x.shape[2:]) for x in teacher_episodes)
    obs, labels = obs[live], labels[live]
    assert len(labels) > 40
    mirrored = np.asarray(jax.jit(jax.vmap(_teacher))(jnp.asarray(obs) * skills.OBS_MIRROR))
    assert len(set(labels.tolist())) > 3  # the episodes move: not one action throughout
    np.testing.assert_array_equal(mirrored, skills.ACTION_MIRROR[labels])


def test_mirror_rows_turns_the_chosen_rows_over_and_leaves_the_rest():
    rng = np.random.default_rng(1)
    batch = replay.Transition(
        obs=jnp.float32(rng.normal(size=(6, 10))), action=jnp.int32(rng.integers(0, 25, 6)),
        reward=jnp.float32(rng.normal(size=6)), next_obs=jnp.float32(rng.normal(size=(6, 10))),
        terminated=jnp.asarray([True, False] * 3), teacher=jnp.int32(rng.integers(0, 25, 6)))
    chosen = jnp.asarray([True, False, True, True, False, False])
    out = skills.mirror_rows(batch, chosen)
    c = np.asarray(chosen)
    for name in ("obs", "next_obs"):
        got, was = np.asarray(getattr(out, name)), np.asarray(getattr(batch, name))
        np.testing.assert_array_equal(got[c], was[c] * skills.OBS_MIRROR)
        np.testing.assert_array_equal(got[~c], was[~c])
    for name in ("action", "teacher"):
        got, was = np.asarray(getattr(out, name)), np.asarray(getattr(batch, name))
        np.testing.assert_array_equal(got, np.where(c, skills.ACTION_MIRROR[was], was))
    np.testing.assert_array_equal(out.reward, batch.reward)
    np.testing.assert_array_equal(out.terminated, batch.terminated)
    twice = skills.mirror_rows(out, chosen)  # the mirror is its own inverse
    for a, b in zip(jax.tree.leaves(twice), jax.tree.leaves(batch), strict=True):
        np.testing.assert_array_equal(a, b)
    assert skills.mirror_rows(batch.replace(teacher=None), chosen).teacher is None


@pytest.mark.parametrize("kwargs, match", [
    ({"mirror_prob": 1.5, "goals": "uniform"}, "a fraction must lie in"),
    ({"mirror_prob": True, "goals": "uniform"}, "a fraction must lie in"),
    ({"mirror_prob": 0.5}, "needs a goal-conditioned run"),
])
def test_a_bad_mirror_setting_is_refused_naming_it(kwargs, match):
    with pytest.raises(ValueError, match=f"mirror_prob.*{match}|{match}"):
        TrainConfig.from_settings(**kwargs).validate()
