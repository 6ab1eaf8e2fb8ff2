"""The one rollout: its recorded episode on the host is its outcome, a recorded rollout's actions
replay it as a plan, and a limit or a short plan ends the episode early."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gdqn_jax
from gdqn_jax.env.rollout import (
    NO_OP,
    OnState,
    live_actions,
    record_episode,
    record_plan,
    rollout,
)
from gdqn_jax.teachers import teacher_action

ENV, PARAMS = gdqn_jax.make()
LAYOUTS = gdqn_jax.fixed_layouts("paper")
TEACHER = OnState(lambda s: teacher_action(s, PARAMS))


@pytest.fixture(scope="module")
def scanned():
    xy = jnp.asarray(list(LAYOUTS.values()), jnp.float32)
    out = jax.jit(jax.vmap(lambda p: rollout(ENV, PARAMS, p, TEACHER, record=True)))(xy)
    return jax.device_get(out)


def test_the_recorded_episode_is_the_rollouts_outcome(scanned):
    for i, (name, xy) in enumerate(LAYOUTS.items()):
        ep = record_episode(PARAMS, xy, TEACHER)
        # two programs (one vmapped over layouts): the same episode, its return to rounding
        assert ep.ret == pytest.approx(float(scanned.ret[i]), rel=1e-6), name
        assert ep.steps == int(scanned.steps[i]) == len(ep.rewards) == len(ep.states) - 1, name
        assert ep.strike == bool(scanned.strike[i]) and ep.goal == bool(scanned.goal[i]), name
        assert ep.terminated and not ep.truncated, name  # the teacher strikes from each
        np.testing.assert_array_equal(ep.states[0].puck_pos, np.float32(xy))
        np.testing.assert_array_equal(ep.strike_pos, ep.states[-2].puck_pos)  # struck at rest
        # the live steps are the episode's, in order; the record holds the whole horizon
        live = scanned.trajectory.live[i]
        assert live.shape == (int(PARAMS.max_steps_in_episode),)
        assert live[: ep.steps].all() and not live[ep.steps:].any()
        np.testing.assert_array_equal(ep.actions, scanned.trajectory.action[i][: ep.steps])
        assert np.float32(np.sum(ep.rewards, dtype=np.float64)) == pytest.approx(ep.ret)


def test_a_recorded_rollouts_actions_replay_it_as_a_plan(scanned):
    middle = list(LAYOUTS).index("middle")
    out = jax.tree.map(lambda a: a[middle], scanned)
    plan = np.asarray(live_actions(out, NO_OP))
    steps = int(out.steps)
    assert np.all(plan[steps:] == NO_OP)
    ep = record_plan(PARAMS, LAYOUTS["middle"], plan[:steps])
    assert (ep.steps, ep.goal) == (steps, True) and ep.ret == pytest.approx(float(out.ret))
    # a plan that runs out before the episode ends stops there, neither end flag set
    short = record_plan(PARAMS, LAYOUTS["middle"], plan[:10])
    assert short.steps == 10 and not (short.terminated or short.truncated or short.strike)
    np.testing.assert_array_equal(short.rewards, ep.rewards[:10])


def test_max_steps_ends_the_recorded_episode_early():
    full = record_episode(PARAMS, LAYOUTS["left"], TEACHER)
    five = record_episode(PARAMS, LAYOUTS["left"], TEACHER, max_steps=5)
    assert five.steps == 5 and not five.terminated
    np.testing.assert_array_equal(five.rewards, full.rewards[:5])
    for a, b in zip(five.states, full.states[:6], strict=True):
        np.testing.assert_array_equal(a.mallet_pos, b.mallet_pos)


def test_record_plan_refuses_actions_of_another_shape():
    with pytest.raises(ValueError, match=r"\[n, 2\]"):
        record_plan(PARAMS, LAYOUTS["left"], np.zeros((4, 3), np.float32))
    with pytest.raises(ValueError, match="grid indices"):
        record_plan(PARAMS, LAYOUTS["left"], np.zeros((2, 2, 2), np.float32))
