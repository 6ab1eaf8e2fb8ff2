"""The task family: a moving puck, a drawn world (gain, restitution, delay, noise), named tasks.

Hand-computed flights, bounces, strikes and delays; the draws' ranges and keys; the defaults
bit for bit today's stationary env; the puck's unstruck ends; bad ranges refused by name.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gdqn_jax
from gdqn_jax.env import physics
from gdqn_jax.env.params import MAX_DELAY, make_params
from gdqn_jax.env.state import (
    EnvState,
    nominal_world,
    sample_state,
    state_at,
)
from gdqn_jax.env.strike import StrikeEnv, transition
from gdqn_jax.env.tasks import TASK_IDS, TASKS, task_of_id, task_params

F32 = jnp.float32
PAPER = make_params("paper")
ENV = StrikeEnv("paper", draws=True)  # its resets draw the task family's episodes
ZERO = 12  # the grid's (0, 0)
MAX = 24  # the grid's (+a, +a)
STEP = jax.jit(ENV.step)
DT = 0.05


def _run(state, actions, params=PAPER):
    """Step a list of grid actions; the states after each and the last step's outputs."""
    states, out = [], None
    for a in actions:
        out = STEP(None, state, a, params)
        state = out[1]
        states.append(state)
    return states, out


def _hand(mallet, mallet_vel, puck, puck_vel, params=PAPER, **world):
    f = lambda v: jnp.asarray(v, F32)
    return EnvState(mallet_pos=f(mallet), mallet_vel=f(mallet_vel), puck_pos=f(puck),
                    puck_vel=f(puck_vel), time=jnp.int32(0),
                    world=nominal_world(params).replace(**world))


# ------------------------------------------------------------------------ the moving puck


def test_a_moving_puck_glides_and_bounces_off_a_side_wall_by_hand():
    # From (-5, 8) at (-1, 2): the wall y = 9 (y_max - r) at t = 0.5 s, then e_wall = 0.99.
    _, state = ENV.reset_at(PAPER, (-5.0, 8.0), puck_vel=(-1.0, 2.0))
    states, out = _run(state, [ZERO] * 12)
    # step 10 ends at t = 0.5, on the wall; step 12 at t = 0.6: 0.1 s back at 1.98
    np.testing.assert_allclose(np.asarray(states[4].puck_pos), [-5.25, 8.5], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(states[11].puck_pos), [-5.6, 9.0 - 0.198], rtol=1e-5)
    np.testing.assert_allclose(np.asarray(states[11].puck_vel), [-1.0, -1.98], rtol=1e-6)
    assert not any(bool(s.time == 0) for s in states)
    assert not bool(out[3]) and not bool(out[4])  # neither terminated nor truncated
    # the observation shows the puck's true velocity (no noise in the nominal world)
    np.testing.assert_allclose(np.asarray(out[0])[[5, 7]], [-1.0, -1.98], rtol=1e-6)


def test_a_moving_puck_struck_head_on_gets_the_impulse_law_with_relative_velocity():
    # Mallet at -10 moving +5, puck at -6.9 moving -2: the 0.1 gap closes at 7 in 1/70 s.
    # v' = v_p + (1 + e) (v_m - v_p) = -2 + 1.99 * 7 = 11.93.
    state = _hand((-10.0, 0.0), (5.0, 0.0), (-6.9, 0.0), (-2.0, 0.0))
    _, _, reward, terminated, _, info = STEP(None, state, ZERO, PAPER)
    assert bool(info["strike"]) and bool(terminated)
    np.testing.assert_allclose(np.asarray(info["puck_vel_after"]), [11.93, 0.0], rtol=1e-5,
                               atol=1e-6)
    # a goal through the centre: r_c + V^2 + c (V along the line to (20, 0))
    assert bool(info["goal"])
    np.testing.assert_allclose(float(reward), 50.0 + 11.93**2 + 100.0 - 0.5, rtol=1e-5)


def test_a_puck_that_bounces_within_the_step_is_struck_where_it_is():
    # The puck at y = 8.95 moving +2 meets the wall y = 9 at t = 0.025 and comes back at 1.98;
    # the mallet below it at 5.5 moves +10. Contact (distance 3) at t = 3.5495 / 11.98 - ...:
    # gap(t) = 9 - 1.98 (t - 0.025) - 5.5 - 10 t = 3 -> t = 0.5495 / 11.98 = 0.045868 < dt.
    # A straight-line puck would still be 0.0833 s away: no strike this step.
    state = _hand((-5.0, 5.5), (0.0, 10.0), (-5.0, 8.95), (0.0, 2.0))
    _, _, _, terminated, _, info = STEP(None, state, ZERO, PAPER)
    assert bool(info["strike"]) and bool(terminated)
    np.testing.assert_allclose(np.asarray(info["puck_vel_after"])[1], -1.98 + 1.99 * 11.98,
                               rtol=1e-5)
    hit, tau, p_at, v_at = physics.first_contact(
        state.mallet_pos, state.mallet_vel, state.puck_pos, state.puck_vel, 3.0, DT, PAPER)
    assert bool(hit)
    np.testing.assert_allclose(float(tau), 0.5495 / 11.98, rtol=1e-5)
    np.testing.assert_allclose(np.asarray(p_at)[1], 9.0 - 1.98 * (float(tau) - 0.025),
                               rtol=1e-5)
    np.testing.assert_allclose(np.asarray(v_at), [0.0, -1.98], rtol=1e-6)


def test_a_puck_that_crosses_the_centre_line_ends_the_episode_unstruck():
    # From x = -1.5 at +3 per s: past x = r_p = 1 after 2.5 / 0.15 = 16.7 steps, so at step 17.
    _, state = ENV.reset_at(PAPER, (-1.5, 0.0), puck_vel=(3.0, 0.0))
    for t in range(1, 18):
        _, state, reward, terminated, truncated, info = STEP(None, state, ZERO, PAPER)
        assert bool(terminated) == (t == 17) and not bool(truncated)
    assert bool(info["escaped"]) and not bool(info["strike"]) and not bool(info["own_goal"])
    assert float(reward) == pytest.approx(-0.5)


def test_a_puck_that_enters_the_agents_own_goal_ends_the_episode():
    # From (-15, 0.5) at -3 per s, the line x = -19 in 4/3 s: during step 27. The mallet is out
    # of the way at (-10, 8).
    state = _hand((-10.0, 8.0), (0.0, 0.0), (-15.0, 0.5), (-3.0, 0.0))
    for t in range(1, 28):
        _, state, reward, terminated, _, info = STEP(None, state, ZERO, PAPER)
        assert bool(terminated) == (t == 27), t
    assert bool(info["own_goal"]) and not bool(info["escaped"])
    assert float(reward) == pytest.approx(-0.5)
    # outside the mouth (|y| > goal_half_width - r_p) the end wall bounces it back
    state = _hand((-10.0, 8.0), (0.0, 0.0), (-15.0, 5.0), (-3.0, 0.0))
    states, out = _run(state, [ZERO] * 30)
    assert not bool(out[3])
    assert float(states[-1].puck_vel[0]) == pytest.approx(3.0 * 0.99, rel=1e-6)


# ------------------------------------------------------------------------ the drawn world


def test_the_command_applied_at_step_t_is_the_one_chosen_at_t_minus_k():
    grid = np.asarray(ENV.action_grid(PAPER))
    chosen = [MAX, 0, 4, 20, ZERO]
    for k in range(MAX_DELAY + 1):
        _, state = ENV.reset_at(PAPER, (-5.0, 0.0), world=nominal_world(PAPER).replace(
            delay=jnp.int32(k)))
        vel = np.zeros(2)
        for t, a in enumerate(chosen):
            _, state, *_ = STEP(None, state, a, PAPER)
            applied = grid[chosen[t - k]] if t >= k else np.zeros(2)  # nothing before t = k
            vel = np.clip(vel + DT * applied, -10.0, 10.0)
            np.testing.assert_allclose(np.asarray(state.mallet_vel), vel, atol=1e-6,
                                       err_msg=f"delay {k}, step {t}")


def test_the_motor_gain_scales_the_clipped_command():
    for gain in (0.8, 1.2):
        state = _hand((-17.0, 0.0), (0.0, 0.0), (-5.0, 4.0), (0.0, 0.0), gain=F32(gain))
        _, state, *_ = STEP(None, state, MAX, PAPER)
        np.testing.assert_allclose(np.asarray(state.mallet_vel), [0.5 * gain] * 2, rtol=1e-6)
        # a command beyond the limit is clipped to max_accel first, then scaled
        state = _hand((-17.0, 0.0), (0.0, 0.0), (-5.0, 4.0), (0.0, 0.0), gain=F32(gain))
        _, state, *_ = ENV.step_accel(None, state, jnp.asarray([1e3, -1e3], F32), PAPER)
        np.testing.assert_allclose(np.asarray(state.mallet_vel), [0.5 * gain, -0.5 * gain],
                                   rtol=1e-6)


def test_the_worlds_restitution_strikes_and_the_models_does_not():
    params = make_params("paper", restitution=0.99, restitution_lo=0.5, restitution_hi=0.5)
    state = _hand((-8.25, 0.0), (10.0, 0.0), (-5.0, 0.0), (0.0, 0.0), params,
                  restitution=F32(0.5))
    info = STEP(None, state, ZERO, params)[5]
    np.testing.assert_allclose(np.asarray(info["puck_vel_after"])[0], 15.0, rtol=1e-6)


RANDOMIZED = task_params("randomized")
RESETS = jax.jit(jax.vmap(ENV.reset, in_axes=(0, None)))


def test_the_draws_lie_in_their_ranges_and_are_reproducible_from_the_key():
    keys = jax.random.split(jax.random.key(3), 512)
    obs, states = RESETS(keys, RANDOMIZED)
    w = states.world
    speed = np.linalg.norm(np.asarray(states.puck_vel), axis=-1)
    for name, x, lo, hi in [("speed", speed, 0.0, 3.0), ("gain", w.gain, 0.8, 1.2),
                            ("restitution", w.restitution, 0.8, 0.99),
                            ("pos_noise", w.pos_noise, 0.0, 0.1)]:
        x = np.asarray(x)
        assert x.min() >= lo - 1e-6 and x.max() <= hi + 1e-6, name
        assert x.max() - x.min() > 0.8 * (hi - lo), name  # the whole range is drawn
    assert set(np.asarray(w.delay).tolist()) == {0, 1}
    np.testing.assert_array_equal(np.asarray(w.vel_noise), 0.0)
    headings = np.arctan2(np.asarray(states.puck_vel)[:, 1], np.asarray(states.puck_vel)[:, 0])
    assert np.histogram(headings, bins=4, range=(-np.pi, np.pi))[0].min() > 80  # any heading
    # the same keys give the same episodes, bit for bit; other keys others
    again = RESETS(keys, RANDOMIZED)
    for a, b in zip(jax.tree.leaves((obs, states)), jax.tree.leaves(again), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    other = RESETS(jax.random.split(jax.random.key(4), 512), RANDOMIZED)[1]
    assert not np.array_equal(np.asarray(other.world.gain), np.asarray(w.gain))


def test_the_observation_noise_has_the_drawn_sd_on_the_puck_terms_alone():
    params = make_params("paper", pos_noise_lo=0.1, pos_noise_hi=0.1, vel_noise_lo=0.3,
                         vel_noise_hi=0.3)
    _, state = ENV.reset(jax.random.key(0), params)

    def body(state, _):
        obs, state, *_ = ENV.step(None, state, ZERO, params)
        return state, (obs, jnp.stack([state.mallet_pos[0], state.mallet_vel[0],
                                       state.mallet_pos[1], state.mallet_vel[1],
                                       state.puck_pos[0], state.puck_vel[0],
                                       state.puck_pos[1], state.puck_vel[1]]))

    _, (obs, true) = jax.lax.scan(body, state, None, length=140)
    err = np.asarray(obs) - np.asarray(true)
    np.testing.assert_array_equal(err[:, :4], 0.0)
    np.testing.assert_allclose(err[:, [4, 6]].std(), 0.1, rtol=0.15)
    np.testing.assert_allclose(err[:, [5, 7]].std(), 0.3, rtol=0.15)
    assert abs(err[:, 4:].mean()) < 0.05


# ------------------------------------------------------------------------ today's bits


def test_the_default_reset_is_todays_layout_with_the_puck_at_rest_in_the_nominal_world():
    for seed in range(8):
        key = jax.random.key(seed)
        state = sample_state(key, PAPER)
        u = jax.random.uniform(key, (2,))
        lo = jnp.stack([PAPER.spawn_x_lo, PAPER.spawn_y_lo])
        hi = jnp.stack([PAPER.spawn_x_hi, PAPER.spawn_y_hi])
        np.testing.assert_array_equal(np.asarray(state.puck_pos), np.asarray(lo + u * (hi - lo)))
        vel = np.asarray(state.puck_vel)
        assert vel.tobytes() == np.zeros(2, np.float32).tobytes()  # +0.0, not -0.0
        w = state.world
        assert float(w.gain) == 1.0 and int(w.delay) == 0 and float(w.pos_noise) == 0.0
        assert np.asarray(w.restitution) == np.asarray(PAPER.restitution)


def test_the_general_program_steps_a_puck_at_rest_as_the_stationary_one():
    # A state with no world is stepped by today's program (today's bits: the golden tests);
    # the task family's program, in the nominal world, must give the same steps. XLA fuses the
    # two programs differently, so they agree to float32 rounding, not bit for bit.
    keys = jax.random.split(jax.random.key(9), 64)
    k1, k2, k3 = jax.random.split(jax.random.key(10), 3)
    _, states = RESETS(keys, PAPER)
    m = jax.random.uniform(k1, (64, 2), minval=jnp.array([-18.0, -8.0]),
                           maxval=jnp.array([-2.0, 8.0]))
    v = jax.random.uniform(k2, (64, 2), minval=-10.0, maxval=10.0)
    acts = jax.random.randint(k3, (64,), 0, 25)
    states = states.replace(mallet_pos=m, mallet_vel=v)
    grid = ENV.action_grid(PAPER)
    step = jax.jit(jax.vmap(lambda s, a: transition(s, grid[a], PAPER)))
    general = step(states, acts)
    stationary = step(states.replace(world=None), acts)
    assert bool(general[4]["strike"].any()) and bool(general[4]["wall"].any())
    for a, b in zip(jax.tree.leaves(general[1:]), jax.tree.leaves(stationary[1:]), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-5)
    for name in ("mallet_pos", "mallet_vel", "puck_pos", "puck_vel", "time"):
        np.testing.assert_allclose(np.asarray(getattr(general[0], name)),
                                   np.asarray(getattr(stationary[0], name)), rtol=1e-5,
                                   atol=1e-5)


# ------------------------------------------------------------------------ named tasks


def test_named_tasks_and_their_ids():
    assert set(TASKS) == {"strike", "moving", "randomized"} == set(TASK_IDS)
    assert task_params("strike") == make_params("paper")
    moving = task_params("moving")
    assert float(moving.puck_speed_hi) == 3.0 and float(moving.gain_hi) == 1.0
    assert float(task_params("moving", "si").puck_speed_hi) == pytest.approx(0.5)
    # a user's override applies on top of the task's
    assert float(task_params("randomized", gain_hi=1.1).gain_hi) == pytest.approx(1.1)
    for task, env_id in TASK_IDS.items():
        assert task_of_id(env_id) == task == task_of_id(f"gdqn_jax/{env_id}")
        _, params = gdqn_jax.make(env_id)
        assert params == task_params(task)


def test_a_restitution_given_alone_is_the_world_too():
    params = make_params("paper", restitution=0.8)
    assert float(params.restitution_lo) == float(params.restitution_hi) == pytest.approx(0.8)


@pytest.mark.parametrize("overrides, name", [
    (dict(gain_lo=1.3, gain_hi=1.2), "gain_lo"),
    (dict(puck_speed_lo=2.0, puck_speed_hi=1.0), "puck_speed_lo"),
    (dict(delay_lo=-1), "delay_lo"),
    (dict(delay_hi=MAX_DELAY + 1), "delay_hi"),
    (dict(pos_noise_lo=-0.1), "pos_noise_lo"),
    (dict(vel_noise_lo=-1.0, vel_noise_hi=0.0), "vel_noise_lo"),
    (dict(restitution_lo=0.5, restitution_hi=1.2), "restitution_hi"),
    (dict(gain_lo=0.0), "gain_lo"),
    (dict(delay_hi=0.5), "delay_hi"),
])
def test_bad_ranges_are_refused_by_name(overrides, name):
    with pytest.raises(ValueError, match=rf"EnvParams\.{name}"):
        make_params("paper", **overrides)


def test_an_unknown_task_is_refused_by_name():
    with pytest.raises(ValueError, match=r"unknown task 'spinning'.*moving"):
        task_params("spinning")
    with pytest.raises(ValueError, match=r"unknown env 'AirHockeyStrikeFast-v0'"):
        gdqn_jax.make("AirHockeyStrikeFast-v0")


def test_state_at_is_todays_state_at_rest_and_in_the_nominal_world_when_moving():
    assert state_at(PAPER, (-5.0, 0.0)).world is None  # the stationary program steps it
    state = state_at(PAPER, (-5.0, 0.0), puck_vel=(1.0, 0.0))
    assert float(state.world.restitution) == pytest.approx(0.99)
    np.testing.assert_array_equal(np.asarray(state.world.queue), np.zeros((MAX_DELAY, 2)))
    # a stationary env refuses params that draw, rather than leave the draws out
    with pytest.raises(ValueError, match="the env was made without draws"):
        StrikeEnv("paper").reset(jax.random.key(0), task_params("moving"))
