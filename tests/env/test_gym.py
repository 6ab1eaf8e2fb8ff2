"""The Gymnasium face, the frames and GIFs, the gymnax view and the vector env."""

from __future__ import annotations

import warnings

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from PIL import Image

import gdqn_jax
from gdqn_jax.teachers import teacher_action
from gdqn_jax.teachers.paper import teacher_grid_action
from gdqn_jax.wrappers import render
from gdqn_jax.wrappers.gym import ENV_ID, AirHockeyStrikeGym
from gdqn_jax.wrappers.gym_vector import AirHockeyStrikeVectorGym
from gdqn_jax.wrappers.gymnax_view import Box, Discrete

LAYOUTS = gdqn_jax.fixed_layouts("paper")


def _teacher_from_obs(obs, params):
    obs = jnp.asarray(obs)
    return teacher_grid_action(obs[..., [0, 2]], obs[..., [1, 3]], obs[..., [4, 6]], params)


_teacher_batch = jax.jit(jax.vmap(_teacher_from_obs, in_axes=(0, None)))
_PURE = gdqn_jax.StrikeEnv()
_reset = jax.jit(_PURE.reset)
_step, _teacher = render.step_jit, render.teacher_jit  # the jitted functions the gym face uses


def _gym_warnings(record):
    return [str(w.message) for w in record if issubclass(w.category, UserWarning)]


# ----------------------------------------------------------------------------- Gymnasium face


@pytest.mark.parametrize("preset", ["paper", "si"])
def test_check_env_passes_without_warnings(preset):
    # through gymnasium.make, so that the checker has a spec to try the other render modes with
    env = gymnasium.make(ENV_ID, preset=preset, render_mode="rgb_array").unwrapped
    assert isinstance(env, AirHockeyStrikeGym)
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        check_env(env)
    assert _gym_warnings(record) == []


def test_registered_make_runs_under_the_passive_checker_without_warnings():
    assert ENV_ID in gymnasium.registry
    assert gymnasium.registry[ENV_ID].max_episode_steps is None  # the env truncates itself
    gdqn_jax.wrappers.gym.register_envs()  # idempotent
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        env = gymnasium.make(ENV_ID, render_mode="rgb_array", max_steps_in_episode=5)
        env.reset(seed=0)
        for _ in range(5):
            obs, reward, terminated, truncated, info = env.step(12)  # zero acceleration
        env.render()
    assert _gym_warnings(record) == []
    assert truncated and not terminated  # the time limit is a truncation
    assert type(reward) is float and type(terminated) is bool and type(truncated) is bool
    assert obs.dtype == np.float32 and obs.shape == (8,)
    assert {type(info[k]) for k in ("strike", "wall", "goal")} == {bool}
    assert {type(info[k]) for k in ("cross_y", "cross_dist")} == {float}


def test_observation_box_holds_the_fastest_strike():
    # A mallet at top speed on both axes, hitting at the contact angle that maximises the puck's
    # x-velocity (22.5 degrees off the x axis): v_x' = (1 + e) vmax (cos^2 + sin cos) ~ 24.
    env = AirHockeyStrikeGym()
    p = env.params
    n = np.array([np.cos(np.pi / 8), np.sin(np.pi / 8)])
    v_m = np.array([1.0, 1.0]) * float(p.max_speed)
    puck = np.array([-5.0, 0.0])
    contact = puck - float(p.puck_radius + p.mallet_radius) * n
    _, state = render.reset_at_jit(p, puck.astype(np.float32))
    state = state.replace(mallet_pos=jnp.asarray(contact - v_m * float(p.dt) / 2, jnp.float32),
                          mallet_vel=jnp.asarray(v_m, jnp.float32))
    obs, _, _, terminated, _, info = jax.device_get(_step(state, 12, p))
    assert info["strike"] and terminated
    expected = (1 + float(p.restitution)) * np.dot(v_m, n) * n
    np.testing.assert_allclose(info["puck_vel_after"], expected, rtol=1e-5)
    assert obs in env.observation_space
    assert obs[5] > 0.8 * env.observation_space.high[5]  # the bound is not loose either


def test_same_seed_same_layout_and_stream_different_seeds_differ():
    a, b = AirHockeyStrikeGym(), AirHockeyStrikeGym()
    obs_a, _ = a.reset(seed=7)
    obs_b, _ = b.reset(seed=7)
    np.testing.assert_array_equal(obs_a, obs_b)
    np.testing.assert_array_equal(a.reset()[0], b.reset()[0])  # unseeded resets continue alike
    layouts = {tuple(a.reset(seed=s)[0][[4, 6]]) for s in range(5)}
    assert len(layouts) == 5
    lo = np.array([a.params.spawn_x_lo, a.params.spawn_y_lo])
    hi = np.array([a.params.spawn_x_hi, a.params.spawn_y_hi])
    for x, y in layouts:
        assert np.all((lo <= (x, y)) & ((x, y) <= hi))


def test_options_puck_xy_places_the_puck_and_keeps_the_random_stream():
    a, b = AirHockeyStrikeGym(), AirHockeyStrikeGym()
    obs, _ = a.reset(seed=3, options={"puck_xy": (-5.0, 4.0)})
    np.testing.assert_array_equal(obs, np.array([-17, 0, 0, 0, -5, 0, 4, 0], np.float32))
    b.reset(seed=3)
    np.testing.assert_array_equal(a.reset()[0], b.reset()[0])


@pytest.mark.parametrize(
    "options, match",
    [
        ({"puck": (-5.0, 0.0)}, "unknown reset option"),
        ({"puck_xy": (-5.0,)}, "two finite numbers"),
        ({"puck_xy": (-5.0, float("nan"))}, "two finite numbers"),
        ({"puck_xy": "left"}, "two numbers"),
        ({"puck_xy": (5.0, 0.0)}, "outside the spawn box"),  # the opponent's half
        ({"puck_xy": (-5.0, 9.5)}, "outside the spawn box"),  # against the side wall
        ({"puck_xy": (-17.0, 0.0)}, "outside the spawn box"),  # on the mallet's home
        ([("puck_xy", (-5.0, 0.0))], "must be a dict"),
    ],
)
def test_malformed_options_raise_a_clear_value_error(options, match):
    with pytest.raises(ValueError, match=match):
        AirHockeyStrikeGym().reset(seed=0, options=options)


@pytest.mark.parametrize("action", [25, -1, 2.0, "3", np.array([1, 2]), True, None])
def test_actions_outside_discrete_25_raise(action):
    env = AirHockeyStrikeGym()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"not in Discrete\(25\)"):
        env.step(action)


def test_numpy_integer_actions_are_accepted_and_step_order_is_enforced():
    env = AirHockeyStrikeGym(max_steps_in_episode=2)
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(0)
    env.reset(seed=0)
    env.step(np.int64(3))
    _, _, _, truncated, _ = env.step(np.array(12, np.int32))
    assert truncated
    with pytest.raises(gymnasium.error.ResetNeeded, match="episode has ended"):
        env.step(12)


def _teacher_episode(env, layout):
    obs, _ = env.reset(seed=0, options={"puck_xy": layout})
    total = 0.0
    while True:
        obs, reward, terminated, truncated, info = env.step(env.teacher_action())
        total += reward
        if terminated or truncated:
            return obs, total, terminated, info


def test_teacher_through_gym_matches_pure_env_and_the_drawn_path_ends_at_the_crossing():
    env = AirHockeyStrikeGym()
    pure, params = gdqn_jax.make()
    teacher = jax.jit(lambda s: teacher_action(s, params))
    # Both faces step through the same jitted env step (render.step_jit), so the pure side is
    # also checked against what does not share it: the hand-derived middle strike (531.51 on
    # step 29, tests/env/test_strike.py) and a scan-compiled greedy rollout of the teacher.
    from gdqn_jax.evaluate import greedy_rollout

    scan = jax.jit(jax.vmap(lambda xy: greedy_rollout(
        pure, params, lambda o: _teacher_from_obs(o, params), 150, xy)))(
        jnp.asarray(list(LAYOUTS.values()), jnp.float32))
    for i, (name, layout) in enumerate(LAYOUTS.items()):
        _, total, terminated, info = _teacher_episode(env, layout)
        ep = render.play_episode(pure, params, layout, teacher)
        assert terminated and info["strike"] and ep.strike
        assert total == pytest.approx(ep.episode_return, rel=1e-6)
        assert total == pytest.approx(float(scan.ret[i]), rel=1e-5)
        assert len(ep.actions) == int(scan.steps[i])
        if name == "middle":
            assert total == pytest.approx(531.51, rel=1e-5) and len(ep.actions) == 29
        assert info["goal"] == (name == "middle") == ep.goal
        path = render.puck_path(params, ep.strike_pos, ep.strike_vel)
        assert path[-1, 0] == pytest.approx(float(params.x_max - params.puck_radius), abs=1e-4)
        assert path[-1, 1] == pytest.approx(info["cross_y"], abs=1e-4)
        if name != "middle":  # a bank off the near side wall: one vertex on the wall
            wall = float(params.y_max - params.puck_radius)
            assert len(path) == 3 and abs(path[1, 1]) == pytest.approx(wall, abs=1e-4)


def test_render_shape_dtype_and_content():
    env = AirHockeyStrikeGym(render_mode="rgb_array", render_width=320)
    env.reset(seed=0, options={"puck_xy": LAYOUTS["right"]})
    first = env.render()
    h, w = render.frame_size(env.params, 320)
    assert first.shape == (h, w, 3) and first.dtype == np.uint8 and w == 320
    for _ in range(10):
        env.step(24)  # full acceleration (+a, +a)
    later = env.render()
    assert later.shape == first.shape and np.abs(later.astype(int) - first).sum() > 0
    # the mallet's disc (its colour) has moved: compare where its pixels are
    blue = np.array(render._MALLET)
    def centre(img):
        ys, xs = np.nonzero(np.all(np.abs(img.astype(int) - blue) < 20, axis=-1))
        return xs.mean(), ys.mean()
    (x0, y0), (x1, y1) = centre(first), centre(later)
    assert x1 > x0 and y1 < y0  # moved right and up the image (towards +x, +y)
    quiet = AirHockeyStrikeGym()
    quiet.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert quiet.render() is None
    with pytest.raises(ValueError, match="render_mode"):
        AirHockeyStrikeGym(render_mode="human")


def test_episode_gif_is_written_atomically_and_readable(tmp_path):
    env, params = gdqn_jax.make()
    teacher = jax.jit(lambda s: teacher_action(s, params))
    frames = render.rollout_frames(env, params, LAYOUTS["middle"], teacher, size=200)
    out = render.episode_gif(env, params, LAYOUTS["middle"], teacher, tmp_path / "ep.gif",
                             size=200)
    assert [p.name for p in tmp_path.iterdir()] == ["ep.gif"]  # no temp file left behind
    with Image.open(out) as gif:
        assert gif.format == "GIF" and gif.size == (200, render.frame_size(params, 200)[0])
        assert gif.n_frames == len(frames) > 29  # the 29 steps of the strike, then the flight
        first = np.asarray(gif.convert("RGB"), np.int32)
        gif.seek(gif.n_frames - 1)
        last = np.asarray(gif.convert("RGB"), np.int32)
    # what was drawn survives the GIF's palette: first and last frames match the renders
    assert np.abs(first - frames[0]).mean() < 3 and np.abs(last - frames[-1]).mean() < 3
    assert np.abs(last - first).mean() > 0.5
    with pytest.raises(ValueError, match="no frames"):
        render.write_gif([], tmp_path / "empty.gif")


# ----------------------------------------------------------------------------- gymnax view


def test_gymnax_view_autoreset_keeps_final_obs_and_resets_state():
    env, params = gdqn_jax.make()
    view = gdqn_jax.as_gymnax(env)
    assert view.default_params.max_steps_in_episode == 150 and view.num_actions == 25
    # step the teacher to one step before the strike
    ep = render.play_episode(env, params, LAYOUTS["left"], lambda s: _teacher(s, params))
    before = jax.tree.map(jnp.asarray, ep.states[-2])
    key = jax.random.key(5)
    view_step = jax.jit(view.step)
    obs, state, reward, done, info = view_step(key, before, ep.actions[-1], params)
    p_obs, p_state, p_reward, p_term, p_trunc, _ = _step(before, ep.actions[-1], params)
    assert bool(done) and bool(p_term) and not bool(p_trunc)
    np.testing.assert_allclose(info["final_obs"], p_obs, rtol=1e-6, atol=1e-6)
    assert float(info["discount"]) == 0.0 and bool(info["terminated"])
    r_obs, r_state = _reset(key, params)
    close = lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-6)  # noqa: E731
    close(obs, r_obs)
    jax.tree.map(close, state, r_state)
    assert float(reward) == pytest.approx(float(p_reward))
    # not done: the plain step's state, discount 1
    obs, state, _, done, info = view_step(key, ep.states[0], ep.actions[0], params)
    p_obs, p_state, *_ = _step(ep.states[0], ep.actions[0], params)
    assert not bool(done) and float(info["discount"]) == 1.0
    close(obs, p_obs)
    jax.tree.map(close, state, p_state)


def test_gymnax_spaces_sample_and_contain():
    env, params = gdqn_jax.make()
    view = gdqn_jax.as_gymnax(env)
    a_space, o_space = view.action_space(params), view.observation_space(params)
    assert isinstance(a_space, Discrete) and a_space.n == 25 and a_space.shape == ()
    assert isinstance(o_space, Box) and o_space.shape == (8,) and o_space.dtype == jnp.float32
    keys = jax.random.split(jax.random.key(0), 512)
    acts = jax.vmap(a_space.sample)(keys)
    assert acts.dtype == jnp.int32 and set(np.asarray(acts).tolist()) == set(range(25))
    assert bool(jnp.all(jax.vmap(a_space.contains)(acts)))
    assert not bool(a_space.contains(25)) and not bool(a_space.contains(-1))
    assert not bool(a_space.contains(1.0))
    obs = jax.vmap(o_space.sample)(keys)
    assert obs.shape == (512, 8) and bool(jnp.all(jax.vmap(o_space.contains)(obs)))
    assert not bool(o_space.contains(jnp.zeros(7)))
    assert not bool(o_space.contains(jnp.full(8, 1e6)))
    # the same bounds as the Gymnasium Box
    gym_box = AirHockeyStrikeGym().observation_space
    np.testing.assert_array_equal(np.asarray(o_space.low), gym_box.low)
    np.testing.assert_array_equal(np.asarray(o_space.high), gym_box.high)


def test_gymnax_random_rollout_under_scan_matches_plain_stepping():
    env, params = gdqn_jax.make(max_steps_in_episode=10)
    view = gdqn_jax.as_gymnax(env)
    steps = 48

    @jax.jit
    def rollout(key):
        key, key_reset = jax.random.split(key)
        obs, state = view.reset(key_reset, params)

        def body(carry, key):
            obs, state = carry
            key_act, key_step = jax.random.split(key)
            action = view.action_space(params).sample(key_act)
            next_obs, state, reward, done, info = view.step(key_step, state, action, params)
            out = dict(obs=obs, action=action, reward=reward, done=done,
                       final_obs=info["final_obs"], discount=info["discount"])
            return (next_obs, state), out

        _, traj = jax.lax.scan(body, (obs, state), jax.random.split(key, steps))
        return traj

    traj = jax.device_get(rollout(jax.random.key(1)))
    # the same keys, stepped one at a time through the plain env and a manual reset
    key, key_reset = jax.random.split(jax.random.key(1))
    obs, state = _reset(key_reset, params)
    for t, k in enumerate(jax.random.split(key, steps)):
        key_act, key_step = jax.random.split(k)
        action = jax.random.randint(key_act, (), 0, 25)
        np.testing.assert_allclose(traj["obs"][t], obs, atol=1e-5)
        assert traj["action"][t] == action
        obs, state, reward, terminated, truncated, _ = _step(state, action, params)
        np.testing.assert_allclose(traj["final_obs"][t], obs, atol=1e-5)
        assert traj["reward"][t] == pytest.approx(float(reward), abs=1e-5)
        assert traj["done"][t] == bool(terminated | truncated)
        assert traj["discount"][t] == 1.0 - float(terminated)
        if terminated | truncated:
            obs, state = _reset(key_step, params)
    assert traj["done"].sum() >= 3  # several episodes ended, so auto-reset was exercised


# ----------------------------------------------------------------------------- vector env


def test_vector_env_equals_sync_vector_env_of_single_envs():
    n, steps, overrides = 4, 90, dict(max_steps_in_episode=40)
    vec = AirHockeyStrikeVectorGym(n, **overrides)
    ref = gymnasium.make_vec(ENV_ID, num_envs=n, vectorization_mode="sync", **overrides)
    assert vec.metadata["autoreset_mode"] == ref.metadata["autoreset_mode"]
    assert vec.observation_space == ref.observation_space and vec.action_space == ref.action_space
    obs, _ = vec.reset(seed=11)
    ref_obs, _ = ref.reset(seed=11)
    np.testing.assert_array_equal(obs, ref_obs)
    rng = np.random.default_rng(0)
    seen = {"strike": 0, "wall": 0, "truncated": 0}
    for _ in range(steps):
        teacher = np.asarray(_teacher_batch(obs, vec.params))
        random = rng.integers(0, 25, n)
        # env 0 the teacher, env 1 mostly the teacher, env 2 random, env 3 into the corner
        actions = np.array([teacher[0], teacher[1] if rng.random() < 0.8 else random[1],
                            random[2], 0], np.int64)
        out = vec.step(actions)
        ref_out = ref.step(actions)
        obs = out[0]
        np.testing.assert_allclose(out[0], ref_out[0], rtol=1e-6, atol=1e-5)
        np.testing.assert_allclose(out[1], ref_out[1], rtol=1e-5, atol=1e-4)
        np.testing.assert_array_equal(out[2], ref_out[2])
        np.testing.assert_array_equal(out[3], ref_out[3])
        info, ref_info = out[4], ref_out[4]
        assert sorted(info) == sorted(ref_info)
        for k in info:
            assert info[k].dtype == ref_info[k].dtype, k
            np.testing.assert_allclose(info[k], ref_info[k], rtol=1e-5, atol=1e-4, err_msg=k)
        if info:
            seen["strike"] += int(info["strike"].sum())
            seen["wall"] += int(info["wall"].sum())
        seen["truncated"] += int(out[3].sum())
        assert out[0] in vec.observation_space
    assert min(seen.values()) >= 1, seen  # every kind of episode end happened


def test_vector_env_options_and_registry():
    vec = gymnasium.make_vec(ENV_ID, num_envs=3)  # the registered vector entry point
    assert isinstance(vec, AirHockeyStrikeVectorGym)
    obs, _ = vec.reset(seed=0, options={"puck_xy": [(-5, -4), (-5, 0), (-5, 4)]})
    np.testing.assert_array_equal(obs[:, [4, 6]], [[-5, -4], [-5, 0], [-5, 4]])
    vec.step(np.array([24, 24, 24]))
    mask = np.array([False, True, False])
    obs2, _ = vec.reset(options={"puck_xy": (-3.0, 1.0), "reset_mask": mask})
    np.testing.assert_array_equal(obs2[1], [-17, 0, 0, 0, -3, 0, 1, 0])
    assert np.all(obs2[[0, 2], 1] == 0.5)  # the others kept their state: moving at T a
    with pytest.raises(ValueError, match="outside the spawn box"):
        vec.reset(options={"puck_xy": (3.0, 0.0)})
    with pytest.raises(ValueError, match="unknown reset option"):
        vec.reset(options={"layout": 1})
    with pytest.raises(ValueError, match=r"Discrete\(25\)"):
        vec.step(np.array([0, 25, 1]))
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        vec.step(np.array([0, 1]))
