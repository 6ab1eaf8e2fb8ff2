"""The intercepting teacher and the oracle of the task family: hand-placed moving pucks, the
teacher's equivalence with the aimed teacher at rest, and the planner over episodes."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gdqn_jax.env.rollout import rollout
from gdqn_jax.env.state import sample_state, state_at, state_from_obs
from gdqn_jax.env.strike import StrikeEnv
from gdqn_jax.env.tasks import task_params
from gdqn_jax.oracle import episodes
from gdqn_jax.oracle.planner import OracleConfig, make_planner
from gdqn_jax.teachers.aimed import aim, aimed_teacher_action, coarse_aim, time_to_go
from gdqn_jax.teachers.intercept import SLACK, intercept, intercept_teacher_action
from gdqn_jax.teachers.privileged import privileged_action

MOVING = task_params("moving")
ENV = StrikeEnv("paper", "moving")


def _episode(policy, xy, vel, params=MOVING):
    run = jax.jit(lambda: rollout(ENV, params, jnp.asarray(xy, jnp.float32), policy,
                                  puck_vel=jnp.asarray(vel, jnp.float32)))
    return run()


def test_at_rest_the_intercepting_teacher_is_the_aimed_teacher():
    starts = jax.vmap(sample_state, in_axes=(0, None))(jax.random.split(jax.random.key(0), 16),
                                                       task_params("strike"))
    k1, k2 = jax.random.split(jax.random.key(1))
    starts = starts.replace(
        mallet_pos=jax.random.uniform(k1, (16, 2), minval=jnp.array([-18.0, -8.0]),
                                      maxval=jnp.array([-12.0, 8.0])),
        mallet_vel=jax.random.uniform(k2, (16, 2), minval=-5.0, maxval=5.0))
    params = task_params("strike")
    a = jax.jit(jax.vmap(lambda s: intercept_teacher_action(s, params, 100.0)))(starts)
    b = jax.jit(jax.vmap(lambda s: aimed_teacher_action(s, params, 100.0)))(starts)
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.integration  # two teachers' whole episodes: ~30 s of compile
def test_the_intercepting_teacher_scores_from_hand_placed_moving_pucks():
    # A puck crossing the table at 1.5 per s: the aimed teacher, planning for where the puck
    # is, misses the goal; the intercepting one strikes where it will be and scores. A puck
    # heading for the centre line at 1 per s is met before it gets away, and scores too.
    xy = jnp.asarray([[-5.0, 0.0], [-5.0, 0.0]])
    vel = jnp.asarray([[0.0, 1.5], [1.0, 0.0]])
    ours = jax.jit(jax.vmap(lambda x, v: rollout(
        ENV, MOVING, x, lambda o: intercept_teacher_action(state_from_obs(o), MOVING, 100.0),
        puck_vel=v)))(xy, vel)
    aimed = _episode(lambda o: aimed_teacher_action(state_from_obs(o), MOVING, 100.0),
                     xy[0], vel[0])
    assert bool(ours.strike[0]) and bool(ours.goal[0])
    assert not bool(aimed.goal) and float(ours.ret[0]) > float(aimed.ret) + 100.0
    assert bool(ours.strike[1]) and bool(ours.goal[1])


def test_the_predicted_strike_is_the_earliest_the_plan_can_make():
    # The chosen T: the plan flown at p(T), aimed (coarsely) with the puck's velocity there,
    # takes no more than T plus the slack; a step earlier it cannot be made. The angle flown is
    # the whole search's there.
    state = state_at(MOVING, jnp.asarray([-6.0, 2.0]), jnp.asarray([0.5, -1.0]))
    p, theta, t = jax.jit(lambda s: intercept(s, MOVING, 100.0))(state)
    fly_p = state.puck_pos + state.puck_vel * t  # no bounce in this flight
    np.testing.assert_allclose(np.asarray(p), np.asarray(fly_p), atol=1e-4)
    vel = state.puck_vel
    np.testing.assert_allclose(float(theta), float(aim(p, MOVING, 100.0, puck_vel=vel)),
                               atol=1e-6)

    @jax.jit
    def time_at(t):
        q = state.puck_pos + state.puck_vel * t
        return time_to_go(state.replace(puck_pos=q), MOVING,
                          coarse_aim(q, MOVING, 100.0, puck_vel=vel))

    to_go = lambda t: float(time_at(jnp.float32(t)))

    dt = float(MOVING.dt)
    assert float(t) > 0.0
    assert to_go(float(t)) <= float(t) + SLACK * dt + 1e-6
    assert to_go(float(t) - dt) > float(t) - dt + SLACK * dt


def test_the_moving_aim_adds_the_pucks_velocity_to_the_impact():
    # A puck moving across the shot (+y) leaves with that velocity added: the moving aim turns
    # the normal against it (towards -y), the aim at rest does not know to.
    p = jnp.asarray([-5.0, 0.0])
    at_rest = float(aim(p, MOVING, 100.0))
    moving = float(aim(p, MOVING, 100.0, puck_vel=jnp.asarray([0.0, 3.0])))
    assert moving < at_rest - np.deg2rad(2.0)
    # None and a zero velocity are the same aim
    np.testing.assert_allclose(float(aim(p, MOVING, 100.0, puck_vel=jnp.zeros(2))), at_rest,
                               atol=1e-6)


@pytest.mark.integration  # a (small) search over two episodes: ~60 s of compile
def test_the_episode_planner_beats_its_teachers_and_its_plans_replay():
    params = task_params("randomized")
    names, starts = episodes.task_episodes("randomized", "paper", "validation", 2)
    config = OracleConfig(samples=32, elites=8, restarts=1, profile_iterations=2, polish=2)
    planner = make_planner(StrikeEnv("paper", "randomized"), params, config)
    out = planner.plan_episodes(jax.random.split(jax.random.key(0), 2), params,
                                starts.puck_pos, starts.puck_vel, starts.world)
    # the privileged teacher's plan is a fixed candidate (its mean: a closed loop's discrete
    # choices may flip with the last bits of another program)
    told = jax.vmap(lambda x, v, w: rollout(
        ENV, params, x, lambda s: privileged_action(s, params, 100.0), puck_vel=v, world=w,
        on_state=True).ret)(starts.puck_pos, starts.puck_vel, starts.world)
    best = np.asarray(out.best_return)
    assert np.all(best >= np.asarray(out.teacher_return) - 1e-4)
    assert best.mean() >= float(np.mean(told)) - 1e-3
    data = {"task": "randomized", "preset": "paper", "split": "validation", "episodes": [
        episodes.episode_entry(names[i], episodes.take_rows(starts, i),
                        {k: getattr(out, k)[i] for k in ("best_return", "actions", "steps",
                                                        "goal", "strike", "teacher_return")})
        for i in range(2)]}
    np.testing.assert_allclose(episodes.replay(data), best, rtol=1e-5)
    assert episodes.check_draws(data) == []
    data["episodes"][1]["world"]["delay"] = 1 - data["episodes"][1]["world"]["delay"]
    assert episodes.check_draws(data) == [names[1]]


def test_task_episodes_start_from_the_stationary_sets_layouts():
    from gdqn_jax.oracle.results import validation_layouts

    names, starts = episodes.task_episodes("moving", "paper", "validation", 8)
    layouts = validation_layouts(task_params("strike"), 8)
    np.testing.assert_allclose(np.asarray(starts.puck_pos), np.array(list(layouts.values())),
                               rtol=1e-6)
    with pytest.raises(ValueError, match="split 'test'"):
        episodes.task_episodes("moving", "paper", "test", 8)
