"""The trainer's evaluation of a task that draws: its random and validation episodes are the
task's (the puck moving, the world drawn), from the same layouts as the stationary sets."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from gdqn_jax.env.params import make_params
from gdqn_jax.env.strike import StrikeEnv
from gdqn_jax.env.tasks import is_stationary, task_params
from gdqn_jax.evaluate import make_eval_set, make_evaluate
from gdqn_jax.oracle import episodes


def test_which_params_are_the_stationary_task():
    assert is_stationary(make_params("paper")) and is_stationary(make_params("si"))
    assert is_stationary(make_params("paper", restitution=0.8))  # the world follows the model
    assert not is_stationary(task_params("moving")) and not is_stationary(task_params("randomized"))
    assert not is_stationary(make_params("paper", restitution_lo=0.8, restitution_hi=0.8))
    assert not is_stationary(make_params("paper", delay_lo=1, delay_hi=1))


def test_a_moving_tasks_evaluation_plays_its_episodes():
    noop = lambda net_params, obs: jnp.int32(12)  # the mallet stays home
    value = lambda net_params, obs: jnp.zeros(obs.shape[0])
    out = {}
    for task in ("strike", "moving"):
        params = task_params(task)
        env = StrikeEnv("paper", task)
        ev = make_eval_set(env, params, "paper", 8, 2024, num_validation=4)
        assert (ev.random_starts is None) == (task == "strike")
        out[task] = jax.jit(make_evaluate(env, params, ev, noop, value))(None), ev
    (still, ev_still), (moving, ev_moving) = out["strike"], out["moving"]
    np.testing.assert_array_equal(np.asarray(ev_still.random_layouts),
                                  np.asarray(ev_moving.random_layouts))
    # at rest the no-op pays the time penalty for all 150 steps; a moving puck that gets away
    # ends its episode sooner
    assert float(still["eval_random_return"]) == -75.0
    assert float(still["eval_validation_return"]) == -75.0
    assert float(moving["eval_random_return"]) > -75.0
    assert float(moving["eval_left_return"]) == -75.0  # the fixed layouts stay at rest
    # the validation episodes are the task file's
    _, starts = episodes.task_episodes("moving", "paper", "validation", 4)
    np.testing.assert_array_equal(np.asarray(ev_moving.validation_starts.puck_vel),
                                  np.asarray(starts.puck_vel))


def test_the_intercepting_guide_plans_from_what_the_learner_sees():
    from gdqn_jax.agents.config import TrainConfig
    from gdqn_jax.agents.gdqn import make_guide
    from gdqn_jax.env.state import observation, state_from_obs
    from gdqn_jax.teachers.intercept import intercept_teacher_action

    params = task_params("randomized")
    env = StrikeEnv("paper", "randomized")
    config = TrainConfig.from_settings(teacher="intercept", aim_goal_bonus=100.0).validate()
    guide = make_guide(config, env, params)
    _, states = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(jax.random.key(3), 16),
                                                       params)
    states = states.replace(world=states.world.replace(pos_noise=jnp.full(16, 1.0)))
    seen = jax.vmap(lambda s: state_from_obs(observation(s)))(states)
    teacher = jax.vmap(lambda s: intercept_teacher_action(s, params, 100.0))
    act = jax.jit(jax.vmap(lambda s: guide.action(s, None)))(states)
    np.testing.assert_array_equal(np.asarray(act), np.asarray(jax.jit(teacher)(seen)))
    # the true state would have given other actions: the guide does not see it
    assert np.any(np.asarray(act) != np.asarray(jax.jit(teacher)(states)))


def test_a_task_runs_teacher_line_is_measured_on_the_tasks_episodes():
    from gdqn_jax.agents.config import TrainConfig
    from gdqn_jax.baselines import teacher_scores
    from gdqn_jax.env.rollout import rollout
    from gdqn_jax.env.state import state_from_obs
    from gdqn_jax.teachers import teacher_action

    params = task_params("moving")
    env = StrikeEnv("paper", "moving")
    ev = make_eval_set(env, params, "paper", 8, 2024)
    config = TrainConfig.from_settings(num_eval_layouts=8,
                                       env_overrides=tuple(sorted(
                                           {"puck_speed_hi": 3.0}.items())))
    line = teacher_scores(config, env, params, ev)
    s = ev.random_starts
    direct = jax.jit(jax.vmap(lambda x, v, w: rollout(
        env, params, x, lambda o: teacher_action(state_from_obs(o), params), puck_vel=v,
        world=w).ret))(s.puck_pos, s.puck_vel, s.world)
    np.testing.assert_allclose(line["eval_random_return"], float(np.mean(direct)), rtol=1e-5)
