"""The privileged teacher (`teachers.privileged`): the intercepting teacher told the episode's
world. Its gain and restitution are the params it plans with, its delay a prediction through
the queued commands, checked by hand; the trainer's guide of that name reads the true state."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gdqn_jax.env import physics
from gdqn_jax.env.params import MAX_DELAY
from gdqn_jax.env.state import nominal_world, state_at
from gdqn_jax.env.strike import StrikeEnv
from gdqn_jax.env.tasks import task_params
from gdqn_jax.teachers.intercept import intercept_teacher_action
from gdqn_jax.teachers.privileged import predicted_state, privileged_action, told_params

PARAMS = task_params("randomized")


def _state(delay=0, gain=1.0, e=0.9, queue=None):
    world = nominal_world(PARAMS).replace(
        gain=jnp.float32(gain), restitution=jnp.float32(e), delay=jnp.int32(delay),
        queue=jnp.zeros((MAX_DELAY, 2), jnp.float32) if queue is None else jnp.asarray(
            queue, jnp.float32))
    return state_at(PARAMS, jnp.asarray([-6.0, 1.5]), jnp.asarray([0.8, -0.6]), world).replace(
        mallet_vel=jnp.asarray([2.0, -1.0], jnp.float32))


def test_the_told_params_hold_the_worlds_gain_and_restitution():
    told = told_params(_state(gain=0.8, e=0.85), PARAMS)
    np.testing.assert_allclose(float(told.max_accel), 0.8 * float(PARAMS.max_accel), rtol=1e-6)
    np.testing.assert_allclose(float(told.restitution), 0.85, rtol=1e-6)
    s = _state(gain=0.8, e=0.85)
    want = intercept_teacher_action(s.replace(world=None), told, 100.0)
    assert int(jax.jit(privileged_action)(s, PARAMS, 100.0)) == int(want)


def test_the_delay_is_met_by_flying_the_queued_commands_first():
    # delay 2: the next two steps apply queue[1] (chosen two steps ago), then queue[0]
    queue = [[3.0, -2.0], [-5.0, 4.0], [9.0, 9.0]]
    s = _state(delay=2, gain=1.0, queue=queue)
    got = jax.jit(predicted_state)(s, PARAMS)
    pos, vel = s.mallet_pos, s.mallet_vel
    for cmd in (queue[1], queue[0]):  # by hand: the mallet's double integrator, twice
        pos, vel = physics.integrate(pos, vel, jnp.asarray(cmd), PARAMS, jnp.float32(1.0))
    np.testing.assert_allclose(np.asarray(got.mallet_pos), np.asarray(pos), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(got.mallet_vel), np.asarray(vel), rtol=1e-6)
    fly_p, _ = physics.fly(s.puck_pos, s.puck_vel, 2 * PARAMS.dt, PARAMS)
    np.testing.assert_allclose(np.asarray(got.puck_pos), np.asarray(fly_p), rtol=1e-5)
    assert got.world is None and int(got.time) == 2
    # no delay: the state itself
    now = jax.jit(predicted_state)(_state(delay=0, queue=queue), PARAMS)
    np.testing.assert_array_equal(np.asarray(now.mallet_pos), np.asarray(s.mallet_pos))


def test_with_no_world_it_is_the_intercepting_teacher():
    s = _state().replace(world=None)
    assert int(privileged_action(s, PARAMS, 100.0)) == int(
        intercept_teacher_action(s, PARAMS, 100.0))


def test_the_privileged_guide_reads_the_true_state():
    from gdqn_jax.agents.config import TrainConfig
    from gdqn_jax.agents.gdqn import make_guide

    env = StrikeEnv("paper", "randomized")
    config = TrainConfig.from_settings(teacher="privileged", aim_goal_bonus=100.0).validate()
    guide = make_guide(config, env, PARAMS)
    _, states = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(jax.random.key(3), 8),
                                                       PARAMS)
    act = jax.jit(jax.vmap(lambda s: guide.action(s, None)))(states)
    want = jax.jit(jax.vmap(lambda s: privileged_action(s, PARAMS, 100.0)))(states)
    np.testing.assert_array_equal(np.asarray(act), np.asarray(want))


@pytest.mark.integration  # two teachers' whole episodes
def test_told_the_weak_motor_and_the_delay_it_still_scores():
    # A puck at rest, a motor 20% weak and one step of delay: the nominal-model teacher's plan
    # falls short, the told one scores.
    from gdqn_jax.env.rollout import rollout
    from gdqn_jax.env.state import state_from_obs

    env = StrikeEnv("paper", "randomized")
    world = nominal_world(PARAMS).replace(gain=jnp.float32(0.8), delay=jnp.int32(1))
    xy, vel = jnp.asarray([-6.0, 2.0]), jnp.zeros(2)
    told = jax.jit(lambda: rollout(env, PARAMS, xy, lambda s: privileged_action(s, PARAMS, 100.0),
                                   puck_vel=vel, world=world, on_state=True))()
    nominal = jax.jit(lambda: rollout(
        env, PARAMS, xy, lambda o: intercept_teacher_action(state_from_obs(o), PARAMS, 100.0),
        puck_vel=vel, world=world))()
    assert bool(told.goal) and float(told.ret) > float(nominal.ret) + 100.0
