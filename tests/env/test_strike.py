"""The striking env: termination, truncation, the time penalty, reset, auto-reset, equivalences
(jit = no-jit, vmap = loop, scan, same key = same rollout), the teacher's goal, bodies on the
table, and no NaN in degenerate cases."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import gdqn_jax
from gdqn_jax import EnvState, step_autoreset
from gdqn_jax.teachers import teacher_action

ENV, PAPER = gdqn_jax.make(preset="paper")
_, SI = gdqn_jax.make(preset="si")
PRESETS = {"paper": PAPER, "si": SI}
F32 = jnp.float32
KEY = jax.random.key(0)

STEP = jax.jit(ENV.step)
STEP_ACCEL = jax.jit(ENV.step_accel)
RESET = jax.jit(ENV.reset)
RESET_AT = jax.jit(ENV.reset_at)
AUTORESET = jax.jit(lambda key, state, action, params: step_autoreset(
    ENV, key, state, action, params))
ZERO = 12  # the (0, 0) action
RIGHT = 22  # (+10, 0)


def _state(mallet, mallet_vel, puck, puck_vel=(0.0, 0.0), time=0):
    f = lambda v: jnp.asarray(v, F32)
    return EnvState(mallet_pos=f(mallet), mallet_vel=f(mallet_vel), puck_pos=f(puck),
                    puck_vel=f(puck_vel), time=jnp.asarray(time, jnp.int32))


def _tree_allclose(a, b, **kw):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), **kw)


def _teacher_rollout(params, state, steps=150):
    """The teacher's episode inside one lax.scan; the steps after the end are masked out."""

    def body(carry, _):
        state, done, ret = carry
        action = teacher_action(state, params)
        _, nxt, reward, terminated, truncated, info = ENV.step(KEY, state, action, params)
        live = ~done
        state = jax.tree.map(lambda n, o: jnp.where(live, n, o), nxt, state)
        out = dict(reward=jnp.where(live, reward, 0.0), live=live, action=action,
                   strike=info["strike"] & live, goal=info["goal"] & live,
                   wall=info["wall"] & live, terminated=terminated & live)
        return (state, done | terminated | truncated, ret + out["reward"]), out

    (final, _, ret), trace = jax.lax.scan(body, (state, jnp.asarray(False), F32(0.0)), None,
                                          length=steps)
    return final, ret, trace


TEACHER_ROLLOUT = jax.jit(_teacher_rollout, static_argnames="steps")


# ----------------------------------------------------------------------------- termination


@pytest.mark.parametrize(
    "name, mallet, vel",
    [
        ("agent's goal line x < -20 + 2", (-17.9, 0.0), (-10.0, 0.0)),
        ("centre line x > -2", (-2.1, 0.0), (10.0, 0.0)),
        ("side wall y > 10 - 2", (-10.0, 7.9), (0.0, 10.0)),
        ("side wall y < -10 + 2", (-10.0, -7.9), (0.0, -10.0)),
        ("corner", (-2.1, 7.9), (10.0, 10.0)),
    ],
)
def test_termination_on_each_wall_pays_only_the_time_penalty(name, mallet, vel):
    state = _state(mallet, vel, (-10.0, 0.0) if mallet[0] > -5 else (-5.0, 4.0))
    obs, nxt, reward, terminated, truncated, info = STEP(KEY, state, ZERO, PAPER)
    assert bool(terminated) and not bool(truncated), name
    assert bool(info["wall"]) and not bool(info["strike"]) and not bool(info["goal"])
    assert float(reward) == pytest.approx(-0.5)
    # the mallet is stopped on the boundary of its box, at rest along the wall's normal
    lo, hi = (np.asarray(b) for b in PAPER.mallet_box)
    m = np.asarray(nxt.mallet_pos)
    assert np.all(m >= lo - 1e-6) and np.all(m <= hi + 1e-6)
    np.testing.assert_array_equal(np.asarray(nxt.puck_vel), [0.0, 0.0])
    on_wall = (np.abs(m - lo) < 1e-6) | (np.abs(m - hi) < 1e-6)
    assert on_wall.any()
    np.testing.assert_array_equal(np.asarray(nxt.mallet_vel)[on_wall], 0.0)


def test_a_wall_contact_stops_the_mallet_on_the_wall_by_hand():
    # from (-2.1, 3) at (10, -4): x' = -1.6 > -2 is clipped to -2 and v_x to 0; y' = 2.8, v_y = -4
    *_, nxt, _, terminated, _, _ = STEP(KEY, _state((-2.1, 3.0), (10.0, -4.0), (-10.0, 0.0)),
                                        ZERO, PAPER)
    assert bool(terminated)
    np.testing.assert_allclose(np.asarray(nxt.mallet_pos), [-2.0, 2.8], atol=1e-6)
    np.testing.assert_allclose(np.asarray(nxt.mallet_vel), [0.0, -4.0], atol=1e-6)


def test_the_walls_are_strict_bounds():
    # -2.5 + 0.05 * 10 = -2.0 exactly: on the bound, not past it
    *_, terminated, _, info = STEP(KEY, _state((-2.5, 0.0), (10.0, 0.0), (-10.0, 0.0)), ZERO,
                                   PAPER)
    assert not bool(terminated) and not bool(info["wall"])
    *_, terminated, _, info = STEP(KEY, _state((-2.49, 0.0), (10.0, 0.0), (-10.0, 0.0)), ZERO,
                                   PAPER)
    assert bool(terminated) and bool(info["wall"])


def test_si_centre_line_is_a_wall():
    # si: the mallet centre may not pass x = -0.04815; from -0.1 at 2 m/s it reaches -0.0
    *_, terminated, _, info = STEP(KEY, _state((-0.1, 0.0), (2.0, 0.0), (-0.5, 0.2)), ZERO, SI)
    assert bool(terminated) and bool(info["wall"])


def test_termination_on_strike():
    obs, nxt, reward, terminated, truncated, info = STEP(
        KEY, _state((-8.25, 0.0), (10.0, 0.0), (-5.0, 0.0)), ZERO, PAPER)
    assert bool(terminated) and not bool(truncated) and bool(info["strike"])
    assert not bool(info["wall"])
    assert float(reward) == pytest.approx(545.51, rel=1e-6)  # 50 + 19.9^2 + 100 - 0.5
    # after the impact at tau = 0.025 the puck flies at 19.9 for 0.025: x = -5 + 0.4975
    np.testing.assert_allclose(np.asarray(nxt.puck_pos), [-4.5025, 0.0], atol=1e-5)
    np.testing.assert_allclose(np.asarray(nxt.puck_vel), [19.9, 0.0], rtol=1e-6)
    # the driven mallet goes on: x' = -8.25 + 0.5 (x + T v, unaffected by the impact)
    np.testing.assert_allclose(np.asarray(nxt.mallet_pos), [-7.75, 0.0], atol=1e-6)
    np.testing.assert_allclose(np.asarray(obs), [-7.75, 10.0, 0.0, 0.0, -4.5025, 19.9, 0.0, 0.0],
                               atol=1e-5)


def test_a_puck_struck_next_to_a_wall_bounces_within_the_same_step():
    """Puck at (-5, 8.6) (its centre's wall is y = 9), mallet 0.25 below contact moving at
    (0, 10): tau = 0.025, v' = (0, 19.9). In the remaining 0.025 the puck travels 0.4975: 0.4 to
    the wall, then 0.0975 at e = 0.99 back: y = 9 - 0.99 * 0.0975 = 8.903475, v_y = -19.701."""
    *_, nxt, reward, terminated, _, info = STEP(KEY, _state((-5.0, 5.35), (0.0, 10.0),
                                                            (-5.0, 8.6)), ZERO, PAPER)
    assert bool(info["strike"]) and bool(terminated)
    np.testing.assert_allclose(np.asarray(nxt.puck_pos), [-5.0, 8.903475], atol=1e-5)
    np.testing.assert_allclose(np.asarray(nxt.puck_vel), [0.0, -19.701], rtol=1e-5, atol=1e-5)
    # the target (20, 0) lies at (25, -8.6) from the puck: V = 19.9 * -8.6 / sqrt(698.96),
    # sign(V) V^2 = -396.01 * 73.96 / 698.96 = -41.903542; v_x = 0: no crossing, r_d = 0.
    # R = 50 - 41.903542 - 0.5 = 7.596458
    assert float(reward) == pytest.approx(7.596458, rel=1e-5)


def test_truncation_at_the_step_cap_is_not_termination():
    params = PAPER.replace(max_steps_in_episode=jnp.asarray(3, jnp.int32))
    _, state = RESET_AT(params, jnp.asarray([-5.0, 0.0], F32))
    flags = []
    for _ in range(3):
        _, state, reward, terminated, truncated, _ = STEP(KEY, state, ZERO, params)
        flags.append((bool(terminated), bool(truncated), float(reward)))
    assert flags == [(False, False, -0.5), (False, False, -0.5), (False, True, -0.5)]
    assert int(state.time) == 3


def test_a_terminal_last_step_is_terminated_not_truncated():
    params = PAPER.replace(max_steps_in_episode=jnp.asarray(1, jnp.int32))
    *_, terminated, truncated, _ = STEP(KEY, _state((-2.1, 0.0), (10.0, 0.0), (-10.0, 0.0)),
                                        ZERO, params)
    assert bool(terminated) and not bool(truncated)
    *_, terminated, truncated, _ = STEP(KEY, _state((-8.25, 0.0), (10.0, 0.0), (-5.0, 0.0)),
                                        ZERO, params)
    assert bool(terminated) and not bool(truncated)


def test_the_time_penalty_is_paid_on_every_step_including_the_terminal_one():
    params = PAPER.replace(time_penalty=F32(2.0))
    _, state = RESET_AT(params, jnp.asarray([-5.0, 0.0], F32))
    *_, reward, _, _, _ = STEP(KEY, state, RIGHT, params)
    assert float(reward) == -2.0
    *_, reward, terminated, _, _ = STEP(KEY, _state((-2.1, 0.0), (10.0, 0.0), (-10.0, 0.0)), ZERO,
                                        params)
    assert bool(terminated) and float(reward) == -2.0
    *_, reward, _, _, _ = STEP(KEY, _state((-8.25, 0.0), (10.0, 0.0), (-5.0, 0.0)), ZERO, params)
    assert float(reward) == pytest.approx(50 + 396.01 + 100 - 2.0, rel=1e-6)


# ----------------------------------------------------------------------------- reset


@pytest.mark.parametrize("preset", ["paper", "si"])
def test_reset_samples_the_spawn_box_uniformly_with_the_mallet_home_at_rest(preset):
    params = PRESETS[preset]
    keys = jax.random.split(jax.random.key(1), 2000)
    obs, state = jax.vmap(ENV.reset, in_axes=(0, None))(keys, params)
    p = np.asarray(state.puck_pos)
    lo = np.array([float(params.spawn_x_lo), float(params.spawn_y_lo)])
    hi = np.array([float(params.spawn_x_hi), float(params.spawn_y_hi)])
    assert np.all(p >= lo) and np.all(p <= hi)
    # it fills the box: within 1% of each edge (P(miss) = 0.99^2000 per edge), mean at the middle
    assert np.all(p.min(0) < lo + 0.01 * (hi - lo)) and np.all(p.max(0) > hi - 0.01 * (hi - lo))
    np.testing.assert_allclose(p.mean(0), (lo + hi) / 2, atol=0.03 * np.max(hi - lo))
    assert len(np.unique(p[:, 0])) > 1990
    home = [float(params.home_x), float(params.home_y)]
    np.testing.assert_array_equal(np.asarray(state.mallet_pos), np.tile(home, (2000, 1)))
    assert not np.any(np.asarray(state.mallet_vel)) and not np.any(np.asarray(state.puck_vel))
    assert not np.any(np.asarray(state.time))
    # obs is [m_x, m_vx, m_y, m_vy, p_x, p_vx, p_y, p_vy]
    o = np.asarray(obs)
    np.testing.assert_array_equal(o[:, [0, 2]], np.tile(home, (2000, 1)))
    np.testing.assert_array_equal(o[:, [4, 6]], p)
    assert not np.any(o[:, [1, 3, 5, 7]])


def test_reset_is_deterministic_in_the_key():
    o1, s1 = RESET(jax.random.key(5), PAPER)
    o2, s2 = RESET(jax.random.key(5), PAPER)
    o3, _ = RESET(jax.random.key(6), PAPER)
    np.testing.assert_array_equal(np.asarray(o1), np.asarray(o2))
    _tree_allclose(s1, s2, rtol=0, atol=0)
    assert not np.array_equal(np.asarray(o1), np.asarray(o3))


def test_reset_at_puts_the_puck_there_and_the_mallet_home_at_rest():
    obs, state = RESET_AT(PAPER, jnp.asarray([-5.0, -4.0], F32))
    np.testing.assert_array_equal(np.asarray(obs), [-17.0, 0.0, 0.0, 0.0, -5.0, 0.0, -4.0, 0.0])
    assert int(state.time) == 0
    obs, _ = RESET_AT(SI, jnp.asarray([-0.2435, 0.2076], F32))
    np.testing.assert_allclose(np.asarray(obs), [-0.8, 0.0, 0.0, 0.0, -0.2435, 0.0, 0.2076, 0.0])


def test_observation_order_is_the_papers():
    state = _state((1.0, 3.0), (2.0, 4.0), (5.0, 7.0), (6.0, 8.0))
    np.testing.assert_array_equal(np.asarray(ENV.observation(state)),
                                  [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0])


def test_fixed_layouts():
    assert gdqn_jax.fixed_layouts("paper") == {"left": (-5.0, -4.0), "middle": (-5.0, 0.0),
                                               "right": (-5.0, 4.0)}
    with pytest.raises(ValueError, match="nope"):
        gdqn_jax.fixed_layouts("nope")


# ----------------------------------------------------------------------------- the teacher


def test_teacher_from_the_middle_layout_scores_a_goal_at_a_hand_computed_step():
    """Action (10, 0) from rest: v_k = 0.5 k up to 10 at k = 20 (then a = 0 keeps it there),
    x_k = -17 + 0.05 sum_{j<k} v_j: x_21 = -17 + 0.05 * 105 = -11.75, then +0.5 a step, so
    x_28 = -8.25 and the 29th step reaches contact (x = -5 - 3 = -8) at tau = 0.025.
    v' = (19.9, 0): R = 50 + 396.01 + 100 - 0.5 = 545.51 on step 29, -0.5 on the 28 before it.
    Return = 545.51 - 14 = 531.51."""
    _, state = RESET_AT(PAPER, jnp.asarray([-5.0, 0.0], F32))
    final, ret, trace = TEACHER_ROLLOUT(PAPER, state)
    live = np.asarray(trace["live"])
    assert live.sum() == 29
    assert np.asarray(trace["strike"])[28] and np.asarray(trace["goal"])[28]
    assert not np.asarray(trace["wall"]).any()
    actions = np.asarray(trace["action"])[:29]
    assert np.all(actions[:20] == RIGHT) and np.all(actions[20:] == ZERO)
    np.testing.assert_allclose(np.asarray(trace["reward"])[:28], -0.5)
    assert float(trace["reward"][28]) == pytest.approx(545.51, rel=1e-5)
    assert float(ret) == pytest.approx(531.51, rel=1e-5)
    assert int(final.time) == 29


@pytest.mark.parametrize("layout", ["left", "right"])
def test_teacher_strikes_from_the_side_layouts(layout):
    _, state = RESET_AT(PAPER, jnp.asarray(gdqn_jax.fixed_layouts()[layout], F32))
    _, ret, trace = TEACHER_ROLLOUT(PAPER, state)
    assert np.asarray(trace["strike"]).any() and not np.asarray(trace["wall"]).any()
    assert float(ret) > 0.0


def test_teacher_si_middle_scores_a_goal():
    _, state = RESET_AT(SI, jnp.asarray(gdqn_jax.fixed_layouts("si")["middle"], F32))
    _, ret, trace = TEACHER_ROLLOUT(SI, state)
    assert np.asarray(trace["goal"]).any()


# ----------------------------------------------------------------------------- equivalences


@jax.jit
def _random_states(key):
    """24 states with moving mallets anywhere in their box and pucks in the spawn box."""
    n = 24
    k1, k2, k3 = jax.random.split(key, 3)
    _, states = jax.vmap(ENV.reset, in_axes=(0, None))(jax.random.split(k1, n), PAPER)
    m = jax.random.uniform(k2, (n, 2), minval=jnp.array([-18.0, -8.0]),
                           maxval=jnp.array([-2.0, 8.0]))
    v = jax.random.uniform(k3, (n, 2), minval=-10.0, maxval=10.0)
    # a few hand-placed strikes among them
    m = m.at[:3].set(states.puck_pos[:3] - jnp.array([3.2, 0.0]))
    v = v.at[:3].set(jnp.array([10.0, 0.0]))
    return states.replace(mallet_pos=m, mallet_vel=v)


def _numpy_tree(tree):
    return jax.tree.map(np.asarray, tree)


def _index(tree, i):
    return jax.tree.map(lambda x: x[i], tree)


def test_jit_equals_no_jit():
    """The teacher's episode towards the left layout (an oblique strike), step by step, from a
    mallet already on its way."""
    state = _state((-8.8, -2.0), (8.0, -3.0), (-5.0, -4.0))
    jitted, eager = state, state
    for t in range(12):  # noqa: B007
        action = int(teacher_action(jitted, PAPER))
        out_j = STEP(KEY, jitted, action, PAPER)
        with jax.disable_jit():
            out_e = ENV.step(KEY, eager, action, PAPER)
        _tree_allclose(out_j, out_e, rtol=1e-5, atol=1e-5)
        jitted, eager = out_j[1], out_e[1]
        if bool(out_j[3]):
            break
    assert bool(out_j[5]["strike"]), "the episode should end in a strike"
    assert t >= 2 and abs(float(out_j[5]["puck_vel_after"][1])) > 1.0  # oblique


def test_vmap_step_equals_a_loop_over_layouts_and_actions():
    n = 24
    states = _random_states(jax.random.key(3))
    acts = np.asarray(jax.random.randint(jax.random.key(4), (n,), 0, 25))
    batched = _numpy_tree(
        jax.jit(jax.vmap(ENV.step, in_axes=(None, 0, 0, None)))(KEY, states, acts, PAPER))
    states = _numpy_tree(states)
    for i in range(n):
        single = STEP(KEY, _index(states, i), int(acts[i]), PAPER)
        _tree_allclose(_index(batched, i), single, rtol=1e-6, atol=1e-6)
    # the batch holds all kinds of steps
    info = batched[5]
    assert info["wall"].any() and info["strike"].any() and not batched[3].all()


def test_vmap_over_keys_states_actions_and_params_at_once():
    n = 8
    states = _index(_random_states(jax.random.key(8)), slice(0, n))
    acts = jnp.arange(n) * 3
    params = jax.tree.map(lambda x: jnp.stack([x] * n), PAPER)
    params = params.replace(restitution=jnp.linspace(0.0, 1.0, n, dtype=F32))
    keys = jax.random.split(KEY, n)
    batched = _numpy_tree(jax.jit(jax.vmap(ENV.step))(keys, states, acts, params))
    states, params_np = _numpy_tree(states), _numpy_tree(params)
    for i in range(n):
        single = STEP(KEY, _index(states, i), int(acts[i]), _index(params_np, i))
        _tree_allclose(_index(batched, i), single, rtol=1e-6, atol=1e-6)
    # the three strikes saw three restitutions: v' = (1 + e) 10
    np.testing.assert_allclose(batched[5]["puck_vel_after"][:3, 0],
                               10 * (1 + np.linspace(0, 1, n)[:3]), rtol=1e-5)


def _random_rollout(params, key, steps):
    k_reset, k_act = jax.random.split(key)
    _, state = ENV.reset(k_reset, params)
    acts = jax.random.randint(k_act, (steps,), 0, 25)

    def body(state, inp):
        key, action = inp
        obs, state, reward, terminated, truncated, info = step_autoreset(
            ENV, key, state, action, params)
        return state, (obs, reward, terminated, truncated, info["final_obs"])

    return jax.lax.scan(body, state, (jax.random.split(key, steps), acts))


RANDOM_ROLLOUT = jax.jit(_random_rollout, static_argnames="steps")


def test_the_same_key_gives_the_same_rollout():
    a = RANDOM_ROLLOUT(PAPER, jax.random.key(11), 200)
    b = RANDOM_ROLLOUT(PAPER, jax.random.key(11), 200)
    c = RANDOM_ROLLOUT(PAPER, jax.random.key(12), 200)
    _tree_allclose(a, b, rtol=0, atol=0)
    assert not np.array_equal(np.asarray(a[1][0]), np.asarray(c[1][0]))
    # the scan ran whole episodes: at least one ended and restarted
    assert np.asarray(a[1][2] | a[1][3]).any()


# ----------------------------------------------------------------------------- auto-reset


def test_step_autoreset_keeps_the_true_final_obs_and_resets_when_done():
    key = jax.random.key(21)
    strike = _state((-8.25, 0.0), (10.0, 0.0), (-5.0, 0.0), time=7)
    obs, state, reward, terminated, truncated, info = AUTORESET(key, strike, ZERO, PAPER)
    true_obs, *_ = STEP(key, strike, ZERO, PAPER)
    reset_obs, reset_state = RESET(key, PAPER)
    assert bool(terminated) and float(reward) == pytest.approx(545.51, rel=1e-6)
    np.testing.assert_array_equal(np.asarray(info["final_obs"]), np.asarray(true_obs))
    np.testing.assert_array_equal(np.asarray(obs), np.asarray(reset_obs))
    _tree_allclose(state, reset_state, rtol=0, atol=0)
    assert int(state.time) == 0
    # not done: the plain step
    moving = _state((-15.0, 0.0), (1.0, 0.0), (-5.0, 0.0), time=7)
    obs, state, reward, terminated, truncated, info = AUTORESET(key, moving, RIGHT, PAPER)
    step_out = STEP(key, moving, RIGHT, PAPER)
    assert not bool(terminated | truncated)
    np.testing.assert_array_equal(np.asarray(obs), np.asarray(step_out[0]))
    np.testing.assert_array_equal(np.asarray(info["final_obs"]), np.asarray(step_out[0]))
    _tree_allclose(state, step_out[1], rtol=0, atol=0)
    assert int(state.time) == 8


def test_step_autoreset_on_truncation():
    params = PAPER.replace(max_steps_in_episode=jnp.asarray(2, jnp.int32))
    key = jax.random.key(2)
    state = _state((-15.0, 0.0), (1.0, 0.0), (-5.0, 0.0), time=1)
    obs, state, _, terminated, truncated, info = AUTORESET(key, state, ZERO, params)
    assert bool(truncated) and not bool(terminated)
    np.testing.assert_allclose(np.asarray(info["final_obs"])[:2], [-14.95, 1.0], rtol=1e-6)
    np.testing.assert_array_equal(np.asarray(obs), np.asarray(RESET(key, params)[0]))
    assert int(state.time) == 0


# ----------------------------------------------------------------------------- on the table


def _in_box(x, box, tol):
    lo, hi = (np.asarray(b) for b in box)
    return np.all(x >= lo - tol, axis=-1) & np.all(x <= hi + tol, axis=-1)


def _mixed_rollout(params, key, teacher_mask, acts, autoreset):
    """Random actions mixed with the teacher's (so that strikes happen), from a random layout."""
    _, state = ENV.reset(key, params)

    def body(state, inp):
        k, use_teacher, action = inp
        action = jnp.where(use_teacher, teacher_action(state, params), action)
        if autoreset:
            _, nxt, *_, info = step_autoreset(ENV, k, state, action, params)
        else:
            _, nxt, *_, info = ENV.step(k, state, action, params)
        return nxt, (nxt.mallet_pos, nxt.puck_pos, info["strike"])

    keys = jax.random.split(key, acts.shape[0])
    return jax.lax.scan(body, state, (keys, teacher_mask, acts))[1]


MIXED_ROLLOUT = jax.jit(_mixed_rollout, static_argnames="autoreset")
ROLLOUT_STEPS = 120


@settings(deadline=None, max_examples=15)
@given(preset=st.sampled_from(["paper", "si"]), seed=st.integers(0, 2**31 - 1),
       p_teacher=st.sampled_from([0.0, 0.5, 0.9]))
def test_bodies_stay_on_the_table_over_random_action_sequences(preset, seed, p_teacher):
    params = PRESETS[preset]
    k1, k2, k3 = jax.random.split(jax.random.key(seed), 3)
    mask = jax.random.uniform(k1, (ROLLOUT_STEPS,)) < p_teacher
    acts = jax.random.randint(k2, (ROLLOUT_STEPS,), 0, 25)
    mallet, puck, _ = MIXED_ROLLOUT(params, k3, mask, acts, True)
    tol = 1e-5 * float(params.y_max)
    assert _in_box(np.asarray(mallet), params.mallet_box, tol).all()
    assert _in_box(np.asarray(puck), params.puck_box, tol).all()


@pytest.mark.parametrize("preset", ["paper", "si"])
def test_puck_stays_on_the_table_when_stepping_on_after_a_strike(preset):
    """Stepping on past the terminal strike (no reset), the free puck bounces off the walls."""
    params = PRESETS[preset]
    k1, k2, k3 = jax.random.split(jax.random.key(0), 3)
    mask = jnp.ones(ROLLOUT_STEPS, bool)  # the teacher strikes, then the puck flies on
    acts = jnp.zeros(ROLLOUT_STEPS, jnp.int32)
    mallet, puck, strike = MIXED_ROLLOUT(params, k3, mask, acts, False)
    assert np.asarray(strike).any()
    tol = 1e-5 * float(params.y_max)
    assert _in_box(np.asarray(mallet), params.mallet_box, tol).all()
    assert _in_box(np.asarray(puck), params.puck_box, tol).all()


# ----------------------------------------------------------------------------- no NaN


@pytest.mark.parametrize("e", [0.0, 1.0, 0.99])
@pytest.mark.parametrize(
    "mallet, vel, puck",
    [
        ((-5.0, 0.0), (0.0, 0.0), (-5.0, 0.0)),  # concentric, at rest
        ((-5.0, 0.0), (10.0, -10.0), (-5.0, 0.0)),  # concentric, moving
        ((-7.0, 0.0), (10.0, 0.0), (-5.0, 0.0)),  # overlapping, approaching
        ((-8.0, 0.0), (0.0, 0.0), (-5.0, 0.0)),  # touching, at rest
        ((-17.0, 0.0), (0.0, 0.0), (-5.0, 0.0)),  # home, at rest
        ((-2.1, 7.9), (10.0, 10.0), (-5.0, 7.5)),  # a strike and a corner at once
        ((-12.0, -6.0), (0.0, -10.0), (-12.0, -9.0)),  # the puck against the side wall
    ],
)
def test_no_nan_in_degenerate_cases(e, mallet, vel, puck):
    params = PAPER.replace(restitution=F32(e), wall_restitution=F32(e))
    for action in (ZERO, 0, 24):
        out = STEP(KEY, _state(mallet, vel, puck), action, params)
        for leaf in jax.tree.leaves(out):
            assert np.all(np.isfinite(np.asarray(leaf, np.float64))), (action, leaf)
        out = STEP_ACCEL(None, _state(mallet, vel, puck), jnp.asarray([1e9, -1e9], F32), params)
        for leaf in jax.tree.leaves(out):
            assert np.all(np.isfinite(np.asarray(leaf, np.float64)))
