"""The GDQN trainer: the ablation equals plain double DQN, seeds under vmap equal solo runs,
one trace per run, and the schedule of copies inside the real loop."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

import gdqn_jax
from gdqn_jax import runner
from gdqn_jax.agents import exploration, replay, schedules
from gdqn_jax.agents.gdqn import TrainConfig, make_hparams, make_train
from gdqn_jax.env import step_autoreset

TINY = TrainConfig.from_settings(total_steps=200, chunk_steps=100, buffer_size=500, batch_size=16,
                                 hidden=(16, 16), learning_starts=32, num_eval_layouts=8)


@pytest.fixture(scope="module")
def env_and_params():
    return gdqn_jax.make()


@pytest.fixture(scope="module")
def trainer(env_and_params):
    env, params = env_and_params
    return make_train(TINY, env, params)


def _bits(x):
    """A leaf as a numpy array; a key array as its key data."""
    return np.asarray(jax.random.key_data(x) if jnp.issubdtype(x.dtype, jax.dtypes.prng_key)
                      else x)


def _tree_equal(a, b):
    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    return len(la) == len(lb) and all(np.array_equal(_bits(x), _bits(y))
                                      for x, y in zip(la, lb, strict=True))


def reference_ddqn(env, env_params, config, hp, key, num_steps):
    """Plain double DQN written out step by step, with no teacher, no OU noise and a fixed
    target period, consuming the keys in the trainer's order, with its own double-DQN target and
    loss. Returns the online parameters. (tests/agents/test_trainer_features.py also checks the
    first updates with the network, the gradient and RMSProp written out in float64.)"""
    from gdqn_jax.agents.gdqn import make_optimizer, make_q_network

    net, q_values = make_q_network(config, env_params)
    buf = replay.make_replay(config.replay.buffer_size, config.replay.batch_size)
    opt = make_optimizer()
    key, net_key, env_key = jax.random.split(key, 3)
    params = net.init(net_key, jnp.zeros(8))
    target = params
    opt_state = opt.init(params)
    opt_state.hyperparams.update(learning_rate=hp.learning_rate, decay=hp.rms_decay,
                                 eps=hp.rms_eps)
    obs, state = env.reset(env_key, env_params)
    key, _ = jax.random.split(key)  # the trainer's draw of the first episode's guidance
    b = buf.init(replay.Transition(obs=obs, action=jnp.int32(0), reward=jnp.float32(0),
                                   next_obs=obs, terminated=jnp.bool_(False)))
    period = int(hp.target_first)

    @jax.jit
    def one(params, target, opt_state, b, state, obs, key, t, updates):
        key, act_key, sample_key, reset_key, _ = jax.random.split(key, 5)
        _, eps_key = jax.random.split(act_key)
        eps = schedules.linear_epsilon(t, hp.epsilon_start, hp.epsilon_end, hp.epsilon_warmup)
        a = exploration.epsilon_greedy(eps_key, q_values(params, obs), eps)
        obs2, state2, r, term, _, info = step_autoreset(env, reset_key, state, a, env_params)
        b = buf.add(b, replay.Transition(obs=obs, action=a, reward=r,
                                         next_obs=info["final_obs"], terminated=term))
        batch = buf.sample(b, sample_key)

        def loss(p):
            # the double-DQN target written out, not the package's loss: the online network
            # picks the next action, the target network values it; a terminal does not bootstrap
            rows = jnp.arange(batch.reward.shape[0])
            pick = jnp.argmax(q_values(p, batch.next_obs), axis=1)
            boot = q_values(target, batch.next_obs)[rows, pick]
            live = jnp.where(batch.terminated, 0.0, 1.0)
            y = jax.lax.stop_gradient(batch.reward + hp.discount * live * boot)
            return jnp.mean(0.5 * (y - q_values(p, batch.obs)[rows, batch.action]) ** 2)

        grads = jax.grad(loss)(params)
        upd, new_opt = opt.update(grads, opt_state, params)
        return optax.apply_updates(params, upd), new_opt, b, state2, obs2, key

    updates = 0
    for t in range(num_steps):
        new = one(params, target, opt_state, b, state, obs, key, t, updates)
        p2, o2, b, state, obs, key = new
        if t + 1 >= config.loop.learning_starts:
            params, opt_state = p2, o2
            updates += 1
            if updates % period == 0:
                target = params
    return params


def test_ablation_is_double_dqn_step_for_step(env_and_params, trainer):
    """GDQN with eps_p = 0, C_r = 1 and no OU noise gives the numbers of plain double DQN."""
    env, env_params = env_and_params
    config = TINY  # the module's trainer: one chunk of 100 steps, 69 updates, 2 target copies
    hp = make_hparams("gdqn", eps_p=0.0, ou_sigma=0.0, target_growth=1.0, target_first=25,
                      epsilon_warmup=50)
    ts = jax.jit(trainer.init)(jax.random.key(3), hp)
    ts, _ = jax.jit(trainer.run_chunk)(ts, hp)
    ref = reference_ddqn(env, env_params, config, hp, jax.random.key(3), config.loop.chunk_steps)
    chex.assert_trees_all_close(ts.params, ref, rtol=1e-5, atol=1e-6)
    loop = config.loop
    assert int(ts.target.copies) == (loop.chunk_steps - loop.learning_starts + 1) // 25 == 2
    # ...and the switches matter: with the teacher on, the same seed learns something else.
    hp_guided = hp.replace(eps_p=jnp.float32(1.0))
    ts_g, _ = jax.jit(trainer.run_chunk)(jax.jit(trainer.init)(jax.random.key(3), hp_guided),
                                         hp_guided)
    assert not _tree_equal(ts_g.params, ts.params)


def test_ddqn_defaults_switch_the_guidance_off():
    hp = make_hparams("ddqn")
    assert float(hp.eps_p) == 0.0 and float(hp.ou_sigma) == 0.0
    assert float(hp.target_growth) == 1.0 and float(hp.target_first) == 1000.0


@pytest.mark.integration
@pytest.mark.same_bits
def test_vmapped_seeds_equal_solo_runs(trainer):
    """Seed k of a batch (the runner's batched init) starts from the solo run's state bit for
    bit (its network, layout and draws), and a vmapped chunk past learning_starts (69 updates)
    ends where the solo run ends: the same actions, and parameters and metrics within float32
    rounding (a vmapped matmul may round differently, so not bit for bit; docs/training.md:
    Reproducibility)."""
    hp = make_hparams("gdqn")
    seeds = [5, 6, 7]
    keys = jnp.stack([jax.random.key(s) for s in seeds])
    hps = jax.tree.map(lambda x: jnp.stack([x] * 3), hp)
    batched = runner.batched_init(trainer)(keys, hps)
    init, run = jax.jit(trainer.init), jax.jit(trainer.run_chunk)
    solos = [init(jax.random.key(s), hp) for s in seeds]
    for i, solo in enumerate(solos):
        # the whole state, bit for bit: network, optimiser, layout, OU state, guided draw, keys
        assert _tree_equal(jax.tree.map(lambda x, i=i: x[i], batched), solo), i
    # different seeds start differently: networks and layouts
    assert not np.allclose(batched.obs[0], batched.obs[1])
    w = [leaf for leaf in jax.tree.leaves(batched.params) if leaf.ndim == 3][0]  # a kernel
    assert not np.allclose(w[0], w[1])
    vb, vm = jax.jit(jax.vmap(trainer.run_chunk))(batched, hps)
    assert int(vb.updates[0]) == TINY.loop.chunk_steps - TINY.loop.learning_starts + 1
    for i, solo in enumerate(solos):
        solo, m = run(solo, hp)
        pick = lambda x, i=i: x[i]
        n = int(solo.buffer.size)
        np.testing.assert_array_equal(vb.buffer.data.action[i][:n], solo.buffer.data.action[:n])
        np.testing.assert_allclose(vb.buffer.data.obs[i][:n], solo.buffer.data.obs[:n],
                                   rtol=1e-5, atol=1e-5)
        chex.assert_trees_all_close(jax.tree.map(pick, vb.params), solo.params, rtol=1e-5,
                                    atol=1e-6)
        chex.assert_trees_all_close(jax.tree.map(pick, vb.target_params), solo.target_params,
                                    rtol=1e-5, atol=1e-6)
        chex.assert_trees_all_close(jax.tree.map(pick, vm), m, rtol=1e-5, atol=1e-6)
        assert int(vb.episodes[i]) == int(solo.episodes)


def test_chunk_compiles_once(trainer):
    hp = make_hparams("gdqn")
    counted = jax.jit(chex.assert_max_traces(trainer.run_chunk, n=1))
    ts = trainer.init(jax.random.key(0), hp)
    ts, _ = counted(ts, hp)
    ts, _ = counted(ts, hp.replace(learning_rate=jnp.float32(1e-3)))  # new values, no retrace
    assert int(ts.env_steps) == 2 * TINY.loop.chunk_steps
    chex.clear_trace_counter()


def test_chunk_bookkeeping(trainer):
    """Counters: one update per env step after learning_starts; copies follow the schedule."""
    hp = make_hparams("gdqn", target_first=10, target_growth=1.5)
    ts = trainer.init(jax.random.key(1), hp)
    ts, m = jax.jit(trainer.run_chunk)(ts, hp)
    assert int(ts.env_steps) == 100
    assert int(ts.updates) == 100 - TINY.loop.learning_starts + 1
    # 69 updates; copies at updates 10, 25 (10 + 15) and 48 (25 + 22.5 rounded half up); the
    # next would be at 82 (48 + 33.75 rounded).
    assert int(ts.target.copies) == 3
    assert int(ts.target.next_copy) == 82
    assert int(ts.buffer.size) == 100
    assert int(m.first_bad_step) == -1
    assert int(ts.episodes) == int(m.episodes)


def test_invalid_hparams_and_config_name_the_field():
    with pytest.raises(ValueError, match=r"^HParams\.learning_rate = -1\.0: must be positive"):
        make_hparams("gdqn", learning_rate=-1.0)
    with pytest.raises(ValueError, match=r"^HParams\.eps_p = 1\.5: a probability"):
        make_hparams("gdqn", eps_p=1.5)
    with pytest.raises(ValueError, match=r"^HParams\.target_growth = 0\.5: C_r must be >= 1"):
        make_hparams("gdqn", target_growth=0.5)
    with pytest.raises(ValueError, match=r"^unknown hyper-parameter\(s\) \['lr'\]"):
        make_hparams("gdqn", lr=0.1)
    # the batch check itself, not the learning_starts one (whose message names batch_size too)
    with pytest.raises(ValueError,
                       match=r"^TrainConfig\.replay\.batch_size = 1000: larger than the buffer"):
        TINY.with_settings(batch_size=1000, learning_starts=2000).validate()
    with pytest.raises(ValueError,
                       match=r"^TrainConfig\.loop\.learning_starts = 8: must be an integer "
                                         r">= batch_size \(16\)"):
        TINY.with_settings(learning_starts=8).validate()
    with pytest.raises(ValueError,
                       match=r"^TrainConfig\.loop\.total_steps = 150: must be a multiple "
                                         r"of chunk_steps \(100\)"):
        TINY.with_settings(total_steps=150).validate()
