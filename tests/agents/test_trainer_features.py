"""The trainer's own features, each checked against something the trainer does not compute:

- guided episodes: a guided step takes the teacher's action, the guided flag is redrawn at each
  episode start and only then, and about eps_p of the episodes are guided;
- the local exploration: the greedy action plus the OU noise, projected onto the grid, with the
  noise reset at each episode start (a reference written out step by step);
- truncation end to end: with a 3-step cap every episode is truncated; a truncated step stores
  the true final observation, is not terminal, and the env starts a fresh layout;
- the first two updates by hand in float64: the network, the double-DQN target (bootstrapping
  from the truncated steps), the gradient and RMSProp written out without the package;
- the target period counted in episodes;
- evaluation: a policy that is the paper's teacher scores its hand-derived 531.51 in 29 steps
  on the middle layout;
- the host side: the non-finite-loss stop, --preset si with --oracle FILE, and an interrupted
  sweep part resumed.

Everything runs tiny programs (hidden sizes 4-8, 2 evaluation layouts) on a 3-step episode cap,
so every episode ends inside a short chunk.
"""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gdqn_jax
from gdqn_jax import cli, runner, runs, sweep
from gdqn_jax.agents import replay
from gdqn_jax.agents.gdqn import TrainConfig, make_hparams, make_train, obs_scale
from gdqn_jax.env.actions import action_grid, project
from gdqn_jax.evaluate import FIXED_NAMES, make_eval_set, make_evaluate
from gdqn_jax.teachers.paper import teacher_grid_action

CAP = 3  # the episode cap of these tests: from home no strike or wall is possible in 3 steps
HOME = (-17.0, 0.0)
SCALE = 20.0  # the paper preset's input scale: the half-length 20, twice the top speed 10
OFF = 100_000  # learning_starts that is never reached: acting only, the network stays put


@pytest.fixture(scope="module")
def short_env():
    return gdqn_jax.make(max_steps_in_episode=CAP)


def _teacher_from_obs(obs, params):
    """The paper's teacher from an observation (mallet x, vx, y, vy, puck x, vx, y, vy)."""
    obs = jnp.asarray(obs)
    return teacher_grid_action(obs[..., jnp.array([0, 2])], obs[..., jnp.array([1, 3])],
                               obs[..., jnp.array([4, 6])], params)


def _episodes(done):
    """Episode index of each stored step, from the done flags."""
    done = np.asarray(done, bool)
    return np.concatenate([[0], np.cumsum(done[:-1])])


# ----------------------------------------------------------------------------- acting


ACT_STEPS = 900  # 300 episodes of 3 steps


@pytest.fixture(scope="module")
def acting(short_env):
    """One chunk of acting only (no update), storing the guided and done flags of every step."""
    env, params = short_env
    cfg = TrainConfig.from_settings(total_steps=ACT_STEPS, chunk_steps=ACT_STEPS,
                                    buffer_size=ACT_STEPS,
                      batch_size=8, hidden=(8,), learning_starts=OFF, n_step=2, imitation=True,
                      num_eval_layouts=2)
    trainer = make_train(cfg, env, params)
    # epsilon 0, so an unguided step is the greedy action plus the OU noise
    hp = make_hparams("gdqn", eps_p=0.3, epsilon_start=0.0, epsilon_end=0.0, epsilon_warmup=0,
                      ou_sigma=15.0)
    ts0 = trainer.init(jax.random.key(11), hp)
    ts, m = jax.jit(trainer.run_chunk)(ts0, hp)
    data = jax.device_get(ts.buffer.data)
    return dict(env=env, params=params, trainer=trainer, hp=hp, ts0=ts0, ts=ts, m=m, data=data)


def test_a_guided_step_takes_the_teachers_action(acting):
    d, params = acting["data"], acting["params"]
    guided = np.asarray(d.guided, bool)
    teacher = np.asarray(jax.jit(jax.vmap(_teacher_from_obs, in_axes=(0, None)))(d.obs, params))
    assert guided.sum() > 100 and (~guided).sum() > 100
    np.testing.assert_array_equal(np.asarray(d.action)[guided], teacher[guided])
    # the unguided steps act otherwise, so the check above tells the two kinds apart
    assert np.mean(np.asarray(d.action)[~guided] != teacher[~guided]) > 0.5


def test_the_guided_flag_is_drawn_at_each_episode_start_and_only_then(acting):
    d, hp = acting["data"], acting["hp"]
    done = np.asarray(d.done, bool)
    guided = np.asarray(d.guided, bool)
    assert np.all(done[CAP - 1::CAP]) and done.sum() == ACT_STEPS // CAP  # 3-step episodes
    ep = _episodes(done)
    # constant inside an episode
    for k in range(ep[-1] + 1):
        flags = guided[ep == k]
        assert np.all(flags == flags[0]), k
    per_episode = guided[done]
    # redrawn at every start: both kinds, in runs, about eps_p of the 300 episodes (sd 0.026)
    assert abs(per_episode.mean() - float(hp.eps_p)) < 0.08
    changes = np.sum(per_episode[1:] != per_episode[:-1])
    # independent draws with p = 0.3 change 2 p (1 - p) = 42% of the time: ~125 of 299
    assert 90 < changes < 160
    assert int(acting["m"].episodes) == ACT_STEPS // CAP


def test_unguided_steps_are_greedy_plus_ou_noise_projected_and_reset_each_episode(acting):
    """The behaviour of Algorithm 1 written out step by step from the trainer's keys: at each
    step key -> (next key, act, sample, reset, guide) and act -> (ou, epsilon). With epsilon 0 an
    unguided step is P_A{A[argmax Q] + x_t}, x_t the OU process from 0 at every episode start."""
    d, hp, params = acting["data"], acting["hp"], acting["params"]
    trainer, ts0 = acting["trainer"], acting["ts0"]
    grid = action_grid(params)
    theta, sigma, dt = float(hp.ou_theta), float(hp.ou_sigma), float(hp.ou_dt)

    @jax.jit
    def reference(obs, done, guided, reset):
        def body(carry, xs):
            key, x = carry
            o, dn, g = xs
            key, act_key, _, _, _ = jax.random.split(key, 5)
            ou_key, _ = jax.random.split(act_key)
            x = x - theta * x * dt + sigma * jnp.sqrt(dt) * jax.random.normal(ou_key, (2,))
            greedy = jnp.argmax(trainer.q_values(ts0.params, o))
            noisy = project(grid[greedy] + x, params)
            action = jnp.where(g, _teacher_from_obs(o, params), noisy)
            x = jnp.where(dn & reset, 0.0, x)
            return (key, x), (action, greedy)

        _, out = jax.lax.scan(body, (ts0.key, jnp.zeros(2)), (obs, done, guided))
        return out

    args = (jnp.asarray(d.obs), jnp.asarray(d.done), jnp.asarray(d.guided))
    action, greedy = (np.asarray(a) for a in reference(*args, True))
    stored = np.asarray(d.action)
    np.testing.assert_array_equal(stored, action)
    unguided = ~np.asarray(d.guided, bool)
    # the noise matters: many unguided steps leave the greedy action
    assert np.mean(stored[unguided] != greedy[unguided]) > 0.3
    # without the reset the actions differ, so the match above checks the reset
    no_reset, _ = reference(*args, False)
    assert np.sum(np.asarray(no_reset)[unguided] != stored[unguided]) > 10


# ----------------------------------------------------------------------------- learning


LEARN_AT = 24  # the first update is made at env step 24


@pytest.fixture(scope="module")
def first_updates(short_env):
    """A run stepped one env step at a time up to two updates past learning_starts."""
    env, params = short_env
    cfg = TrainConfig.from_settings(total_steps=1, chunk_steps=1, buffer_size=64, batch_size=8,
                                    hidden=(4,),
                      learning_starts=LEARN_AT, num_eval_layouts=2)
    trainer = make_train(cfg, env, params)
    # random actions (epsilon 1), no teacher, no OU; a large learning rate so that the first
    # update moves the greedy choice of the second
    hp = make_hparams("gdqn", eps_p=0.0, ou_sigma=0.0, epsilon_start=1.0, epsilon_end=1.0,
                      epsilon_warmup=0, learning_rate=0.05, rms_decay=0.9)
    step = jax.jit(trainer.run_chunk)
    states = [trainer.init(jax.random.key(5), hp)]
    for _ in range(LEARN_AT + 1):
        states.append(step(states[-1], hp)[0])
    return dict(cfg=cfg, params=params, hp=hp, states=jax.device_get(states))


def test_a_truncated_step_is_stored_with_its_final_obs_and_the_env_resets(first_updates):
    ts = first_updates["states"][-1]
    n = LEARN_AT + 1
    d = jax.tree.map(lambda a: np.asarray(a)[:n], ts.buffer.data)
    assert int(ts.episodes) == n // CAP
    assert not d.terminated.any()  # nothing ends but the cap
    ends = np.zeros(n, bool)
    ends[CAP - 1::CAP] = True
    for t in range(n - 1):
        if ends[t]:
            # the true final observation: the same puck at rest, the mallet where it got to
            np.testing.assert_array_equal(d.next_obs[t, 4:], d.obs[t, 4:])
            # the next step starts a fresh episode: the mallet at home at rest, a new layout
            np.testing.assert_array_equal(d.obs[t + 1, :4], [HOME[0], 0.0, HOME[1], 0.0])
            assert not np.array_equal(d.obs[t + 1, 4:], d.obs[t, 4:])
            assert not np.array_equal(d.next_obs[t], d.obs[t + 1])
        else:
            np.testing.assert_array_equal(d.next_obs[t], d.obs[t + 1])
    # a truncated step is not a home reset: its mallet has moved off home (random thrust)
    assert np.any(d.next_obs[ends][:, :4] != [HOME[0], 0.0, HOME[1], 0.0])


def _q(p, obs):
    """The Q-network by hand in float64: inputs over 20, Dense + ReLU, then a linear layer."""
    t = p["params"]["torso"]
    x = np.asarray(obs, np.float64) / SCALE
    z = x @ np.float64(t["Dense_0"]["kernel"]) + np.float64(t["Dense_0"]["bias"])
    h = np.maximum(z, 0.0)
    return h @ np.float64(t["Dense_1"]["kernel"]) + np.float64(t["Dense_1"]["bias"]), x, z, h


def _hand_update(p, target, nu, batch, gamma, lr, decay, eps, terminal):
    """One double-DQN step by hand: y = r + gamma (1 - terminal) Q_target(s', argmax Q(s')),
    loss mean 0.5 (y - Q(s, a))^2, its gradient by backpropagation, then RMSProp
    nu <- decay nu + (1 - decay) g^2, p <- p - lr g / sqrt(nu + eps)."""
    t = p["params"]["torso"]
    q_next_online = _q(p, batch.next_obs)[0]
    q_next_target = _q(target, batch.next_obs)[0]
    rows = np.arange(len(batch.reward))
    best = np.argmax(q_next_online, axis=1)
    y = np.float64(batch.reward) + gamma * (1.0 - terminal) * q_next_target[rows, best]
    q, x, z, h = _q(p, batch.obs)
    g_out = np.zeros_like(q)
    g_out[rows, batch.action] = -(y - q[rows, batch.action]) / len(rows)
    w2 = np.float64(t["Dense_1"]["kernel"])
    g_z = (g_out @ w2.T) * (z > 0)
    grads = {"Dense_0": {"kernel": x.T @ g_z, "bias": g_z.sum(0)},
             "Dense_1": {"kernel": h.T @ g_out, "bias": g_out.sum(0)}}
    new_p, new_nu = {}, {}
    for layer, leaves in grads.items():
        new_p[layer], new_nu[layer] = {}, {}
        for name, g in leaves.items():
            n2 = decay * nu[layer][name] + (1 - decay) * g * g
            new_nu[layer][name] = n2
            new_p[layer][name] = np.float64(t[layer][name]) - lr * g / np.sqrt(n2 + eps)
    return {"params": {"torso": new_p}}, new_nu, best


def test_the_first_updates_by_hand_bootstrap_from_truncated_steps(first_updates):
    """The first two gradient steps against `_hand_update`, on the minibatch the trainer drew
    (the sample key is the third of the step key's five). The second uses a target network
    (the initial one) that differs from the online one, so the double-DQN choice is checked."""
    states, hp, cfg = first_updates["states"], first_updates["hp"], first_updates["cfg"]
    buf = replay.make_replay(cfg.replay.buffer_size, cfg.replay.batch_size)
    np.testing.assert_allclose(np.asarray(obs_scale(first_updates["params"])), SCALE)
    gamma, lr, decay, eps = (float(hp.discount), float(hp.learning_rate),
                             float(hp.rms_decay), float(hp.rms_eps))
    before = states[LEARN_AT - 1]
    assert int(before.updates) == 0
    p0 = before.params
    nu = jax.tree.map(lambda a: np.zeros(a.shape), p0["params"]["torso"])
    truncated_rows = 0
    p, moved_choice = p0, False
    for k, t in enumerate((LEARN_AT, LEARN_AT + 1)):
        prev, now = states[t - 1], states[t]
        assert int(now.updates) == k + 1 and int(now.target.copies) == 0
        sample_key = jax.random.split(prev.key, 5)[2]
        batch = jax.device_get(buf.sample(now.buffer, sample_key))
        assert not np.asarray(batch.terminated).any()
        # which drawn rows are truncations: the stored row index of each is t % 3 == 2
        stored = np.asarray(now.buffer.data.obs)[:t]
        idx = [int(np.flatnonzero(np.all(stored == o, axis=1))[0]) for o in batch.obs]
        truncated = np.array([i % CAP == CAP - 1 for i in idx])
        truncated_rows += truncated.sum()
        want, nu, best = _hand_update(p, p0, nu, batch, gamma, lr, decay, eps, 0.0)
        got = now.params
        for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
            np.testing.assert_allclose(np.asarray(a, np.float64), b, rtol=2e-4, atol=2e-6)
        # a truncated step treated as terminal would give other parameters
        if truncated.any():
            wrong, _, _ = _hand_update(p, p0, jax.tree.map(np.zeros_like, nu), batch, gamma,
                                       lr, decay, eps, truncated.astype(np.float64))
            wrong_leaf = jax.tree.leaves(wrong)[0]
            assert not np.allclose(np.asarray(jax.tree.leaves(got)[0]), wrong_leaf,
                                   rtol=1e-3, atol=1e-5)
        if k == 1:  # online and target differ now: the double-DQN choice is the online one
            target_best = np.argmax(_q(p0, batch.next_obs)[0], axis=1)
            moved_choice = bool(np.any(target_best != best))
        p = got
    assert truncated_rows >= 1
    assert moved_choice  # the online and target argmax differ for some drawn row


def test_the_target_period_counts_episodes(short_env):
    """target_unit=episodes with C = 2, fixed: the schedule is checked at each update (from step
    24) against the finished episodes, 8 at step 24 (3-step episodes): copies at 8, then at
    10, 12, ..., 20 (step 60): 7 copies, where counting 37 updates would give 18."""
    env, params = short_env
    cfg = TrainConfig.from_settings(total_steps=30, chunk_steps=30, buffer_size=64, batch_size=8,
                                    hidden=(4,), learning_starts=LEARN_AT, target_unit="episodes",
                                    num_eval_layouts=2)
    trainer = make_train(cfg, env, params)
    hp = make_hparams("gdqn", target_first=2, target_growth=1.0, learning_rate=1e-2)
    run = jax.jit(trainer.run_chunk)
    ts = trainer.init(jax.random.key(2), hp)
    ts, _ = run(ts, hp)
    ts, _ = run(ts, hp)
    assert int(ts.episodes) == 20 and int(ts.updates) == 60 - LEARN_AT + 1
    assert int(ts.target.copies) == 7 and int(ts.target.next_copy) == 22
    # the 7th copy fell on the last step: the target is the online network
    for a, b in zip(jax.tree.leaves(ts.params), jax.tree.leaves(ts.target_params), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


# ----------------------------------------------------------------------------- evaluation


def test_evaluating_the_teacher_gives_its_hand_derived_returns():
    """A 'network' whose greedy action is the paper's teacher: from the middle layout it strikes
    on step 29 for 545.51 - 28 * 0.5 = 531.51 (tests/env/test_strike.py derives it), a goal;
    the side layouts are mirror images. mean_q is the mean of the value over the sample."""
    env, params = gdqn_jax.make()
    eval_set = make_eval_set(env, params, "paper", 2, 2024)
    policy = lambda net, obs: _teacher_from_obs(obs, params)
    value = lambda net, obs: net * jnp.ones(obs.shape[0])
    out = jax.device_get(jax.jit(make_evaluate(env, params, eval_set, policy, value))(
        jnp.float32(3.5)))
    assert float(out["eval_middle_return"]) == pytest.approx(531.51, rel=1e-5)
    assert float(out["eval_middle_steps"]) == 29.0
    assert float(out["eval_middle_goal"]) == 1.0 and float(out["eval_middle_strike"]) == 1.0
    assert float(out["eval_left_return"]) == pytest.approx(float(out["eval_right_return"]),
                                                           rel=1e-5)
    assert float(out["eval_left_strike"]) == 1.0 and float(out["eval_left_goal"]) == 0.0
    assert float(out["mean_q"]) == 3.5
    # the random layouts: the mean of the same rollouts played step by step, frozen at the end
    step = jax.jit(lambda s, a: env.step(None, s, a, params))
    rets, steps = [], []
    for xy in np.asarray(eval_set.random_layouts):
        _, s = env.reset_at(params, jnp.asarray(xy))
        ret, n = 0.0, 0
        for _ in range(int(params.max_steps_in_episode)):
            obs, s, r, term, trunc, _ = step(s, _teacher_from_obs(env.observation(s), params))
            ret, n = ret + float(r), n + 1
            if bool(term) or bool(trunc):
                break
        rets.append(ret)
        steps.append(n)
    assert float(out["eval_random_return"]) == pytest.approx(np.mean(rets), rel=1e-5)
    assert float(out["eval_random_steps"]) == pytest.approx(np.mean(steps))
    assert max(steps) < 150  # both strikes end their episodes, so the freezing was exercised
    assert set(FIXED_NAMES) == {"left", "middle", "right"}


# ----------------------------------------------------------------------------- host side


TINY = ["--set", "chunk_steps=50", "--set", "buffer_size=100", "--set", "batch_size=8",
        "--set", "hidden=8", "--set", "learning_starts=60", "--set", "num_eval_layouts=2",
        "--no-progress", "--no-gif", "--no-plot"]


def test_a_non_finite_loss_stops_with_status_1_and_keeps_the_last_good_checkpoint(
        tmp_path, capsys):
    out = tmp_path / "run"
    # RMSProp moves every weight by ~lr / sqrt(1 - decay): lr = 1e30 overflows float32 at once
    code = cli.main(["train", "--total-steps", "100", "--out", str(out), *TINY,
                     "--set", "learning_rate=1e30"])
    err = capsys.readouterr().err
    assert code == 1, err
    assert "stopped: non-finite loss at env step" in err
    assert "the last good checkpoint (step 50) is kept" in err
    bad_step = int(err.split("non-finite loss at env step ")[1].split()[0])
    assert 60 < bad_step <= 100  # in the second chunk, after the first update
    assert _checkpoint_meta(out)["env_steps"] == 50
    assert [int(r["env_steps"]) for r in runs.read_csv(out / "metrics.csv")] == [0, 50]


def _checkpoint_meta(folder):
    import msgpack

    blob = (folder / runs.CHECKPOINT).read_bytes()
    return json.loads(msgpack.unpackb(blob[len(runs.MAGIC):], raw=False)["meta"])


def test_preset_si_and_an_oracle_file_through_the_command_line(tmp_path, capsys):
    oracle = tmp_path / "oracle.json"
    oracle.write_text(json.dumps({"layouts": [
        {"name": "left", "best_return": 4.0}, {"name": "middle", "best_return": 8.0},
        {"name": "right", "best_return": -2.0}]}))
    out = tmp_path / "run"
    assert cli.main(["train", "--preset", "si", "--oracle", str(oracle), "--total-steps", "50",
                     "--out", str(out), *TINY]) == 0
    cfg = runs.read_json(out / "config.json")
    assert cfg["config"]["preset"] == "si"
    si = gdqn_jax.make(preset="si")[1]
    assert cfg["env_params"]["x_max"] == pytest.approx(float(si.x_max))
    assert float(si.x_max) < 2.0  # metres, not the paper's units
    assert cfg["oracle"] == {"left": 4.0, "middle": 8.0, "right": -2.0}
    for r in runs.read_csv(out / "metrics.csv"):
        left, middle, right = (float(r[f"eval_{n}_return"]) for n in FIXED_NAMES)
        assert float(r["optimality_left"]) == pytest.approx(left / 4.0, rel=1e-6)
        assert float(r["optimality_middle"]) == pytest.approx(middle / 8.0, rel=1e-6)
        assert float(r["optimality_right"]) == pytest.approx(right / -2.0, rel=1e-6)
        assert float(r["optimality_mean"]) == pytest.approx(
            (left / 4.0 + middle / 8.0 + right / -2.0) / 3, rel=1e-6)
    capsys.readouterr()
    # a file without the fixed layouts is refused, naming it, before anything is written
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"layouts": [{"name": "left", "best_return": 1.0}]}))
    assert cli.main(["train", "--oracle", str(bad), "--out", str(tmp_path / "no"), *TINY]) == 2
    assert f"--oracle {bad}: no fixed-layout oracle" in capsys.readouterr().err
    assert not (tmp_path / "no").exists()


class Interrupted(Exception):
    pass


def test_an_interrupted_sweep_part_resumes_to_the_bytes_of_an_uninterrupted_one(
        tmp_path, monkeypatch):
    """Part 0 of a 2-process sweep, run in this process (the runtime's start is skipped): killed
    after its first checkpoint and run again, it ends as the part run straight through."""
    monkeypatch.setattr(sweep, "distributed_init", lambda *a: None)
    flags = ["--num-processes", "2", "--process-id", "0", "--coordinator", "127.0.0.1:1",
             "--num-seeds", "2", "--total-steps", "100", *TINY]
    straight = tmp_path / "straight"
    assert cli.main(["sweep", "--out", str(straight), *flags]) == 0
    real_save = runs.save_checkpoint

    def save_then_die(folder, state, meta):
        real_save(folder, state, meta)
        raise Interrupted

    broken = tmp_path / "broken"
    with monkeypatch.context() as mp:
        mp.setattr(runner.runs, "save_checkpoint", save_then_die)
        with pytest.raises(Interrupted):
            cli.main(["sweep", "--out", str(broken), *flags])
    part = sweep.part_dir(broken, 0, 2)
    assert [int(r["env_steps"]) for r in runs.read_csv(part / "metrics.csv")] == [0, 50]
    assert cli.main(["sweep", "--out", str(broken), *flags]) == 0
    done = sweep.part_dir(straight, 0, 2)
    assert (part / "metrics.csv").read_bytes() == (done / "metrics.csv").read_bytes()
    assert [int(r["env_steps"]) for r in runs.read_csv(part / "timings.csv")] == [50, 100]
    spec = runner.RunSpec.from_json(runs.read_json(part / "config.json"))
    assert (spec.part_index, spec.part_count, spec.batch) == (0, 2, [(0, 0)])


def test_runs_built_in_one_process_share_their_evaluation_set():
    """runner.build makes a run's evaluation set once per process for each preset, env, size
    and seed: the same config gets the same set, any of the four changed gets its own, and a
    shared set is the one make_eval_set makes."""
    cfg = TrainConfig.from_settings(total_steps=30, chunk_steps=30, buffer_size=64, batch_size=8,
                                    hidden=(4,),
                      num_eval_layouts=2, env_overrides=(("max_steps_in_episode", CAP),))
    sets = {}
    for name, c in {"a": cfg, "again": cfg,
                    "seed": cfg.with_settings(eval_seed=7),
                    "size": cfg.with_settings(num_eval_layouts=3),
                    "env": cfg.with_settings(env_overrides=()),
                    "preset": cfg.with_settings(preset="si")}.items():
        sets[name] = runner.build(runner.RunSpec(c, [{}], [0]))["eval_set"]
    assert sets["again"] is sets["a"]
    assert all(sets[k] is not sets["a"] for k in ("seed", "size", "env", "preset"))
    assert not np.array_equal(sets["seed"].random_layouts, sets["a"].random_layouts)
    assert sets["size"].random_layouts.shape == (3, 2)
    env, params = gdqn_jax.make(max_steps_in_episode=CAP)
    fresh = make_eval_set(env, params, "paper", 2, cfg.evaluation.eval_seed)
    for got, want in zip(sets["a"], fresh, strict=True):
        np.testing.assert_array_equal(got, want)
