"""The DDPG baseline: hand-computed soft update and critic target, actions within the limits and
off the grid, one trace per run and deterministic chunks, vmapped seeds equal solo runs."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gdqn_jax
from gdqn_jax import runner
from gdqn_jax.agents import ddpg, replay
from gdqn_jax.agents.gdqn import TrainConfig

TINY = TrainConfig.from_settings(algo="ddpg", total_steps=120, chunk_steps=60, buffer_size=500,
                                 batch_size=16, hidden=(16,
                                                        16), learning_starts=32, num_eval_layouts=8)


@pytest.fixture(scope="module")
def env_and_params():
    return gdqn_jax.make()


@pytest.fixture(scope="module")
def trainer(env_and_params):
    env, params = env_and_params
    return ddpg.make_train(TINY, env, params)


@pytest.fixture(scope="module")
def compiled(trainer):
    """init and run_chunk jitted once for the module; the chunk may be traced only once."""
    chex.clear_trace_counter()
    return jax.jit(trainer.init), jax.jit(chex.assert_max_traces(trainer.run_chunk, n=1))


def test_soft_update_by_hand():
    target = {"a": jnp.float32(1.0), "b": jnp.array([2.0, 4.0])}
    online = {"a": jnp.float32(3.0), "b": jnp.array([0.0, 8.0])}
    out = ddpg.soft_update(target, online, jnp.float32(0.25))
    # 0.25 * online + 0.75 * target
    np.testing.assert_allclose(out["a"], 1.5)
    np.testing.assert_allclose(out["b"], [1.5, 5.0])
    # tau = 1 is a hard copy
    chex.assert_trees_all_close(ddpg.soft_update(target, online, 1.0), online)


def _constant_critic(critic_params, value):
    """Critic parameters whose output is `value` everywhere: all zero but the last bias."""
    zeros = jax.tree.map(jnp.zeros_like, critic_params)
    last = sorted(zeros["params"]["torso"])[-1]
    zeros["params"]["torso"][last]["bias"] = jnp.full((1,), value, jnp.float32)
    return zeros


def test_critic_target_uses_the_target_nets_and_cuts_only_at_terminals(env_and_params,
                                                                        compiled):
    """y = r + gamma (1 - terminated) Q'(s', mu'(s')): with Q' = 10 and Q = 2 everywhere,
    r = (1, -0.5, 3), terminated = (0, 1, 0) and gamma = 0.9, y = (10, -0.5, 12) and the
    loss is mean 0.5 (y - 2)^2 = 0.5 (64 + 6.25 + 100) / 3 = 28.375."""
    env, env_params = env_and_params
    ts = compiled[0](jax.random.key(0), ddpg.make_hparams())
    online = _constant_critic(ts.params["critic"], 2.0)
    target = {"actor": ts.params["actor"],
              "critic": _constant_critic(ts.params["critic"], 10.0)}
    obs = jax.random.normal(jax.random.key(1), (3, 8))
    batch = replay.Transition(
        obs=obs, action=jnp.ones((3, 2)), reward=jnp.array([1.0, -0.5, 3.0]),
        next_obs=obs[::-1], terminated=jnp.array([False, True, False]),
    )
    critic_loss, _ = ddpg.make_losses(*ddpg.make_networks(TINY, env_params)[2:])
    loss, grads = jax.jit(jax.value_and_grad(critic_loss))(online, target, batch,
                                                           jnp.float32(0.9))
    np.testing.assert_allclose(loss, 28.375, rtol=1e-6)
    # the gradient reaches the online critic's output bias: d/db mean 0.5 (y - b)^2 = -(td mean)
    last = sorted(grads["params"]["torso"])[-1]
    np.testing.assert_allclose(grads["params"]["torso"][last]["bias"], [-(8 - 2.5 + 10) / 3],
                               rtol=1e-6)


def test_actor_ascends_the_critic(env_and_params, compiled):
    """With a critic that rewards a positive x-acceleration, one actor gradient step raises the
    mean x-acceleration of the policy."""
    env, env_params = env_and_params
    _, _, mu, q = ddpg.make_networks(TINY, env_params)
    _, actor_loss = ddpg.make_losses(mu, q)
    params = compiled[0](jax.random.key(2), ddpg.make_hparams()).params
    # Q(s, a) = a_x / max_accel: the critic's input after the 8 observations is a / max_accel
    critic = jax.tree.map(jnp.zeros_like, params["critic"])
    layers = sorted(critic["params"]["torso"])
    w0 = critic["params"]["torso"][layers[0]]["kernel"].at[8, 0].set(1.0)
    critic["params"]["torso"][layers[0]]["kernel"] = w0
    for name in layers[1:]:
        critic["params"]["torso"][name]["kernel"] = (
            critic["params"]["torso"][name]["kernel"].at[0, 0].set(1.0))
    obs = jax.random.normal(jax.random.key(3), (32, 8))
    a = jnp.ones((32, 2))
    np.testing.assert_allclose(q(critic, obs, a), 0.1, rtol=1e-6)  # relu(1 / 10) passed on
    grads = jax.grad(actor_loss)(params["actor"], critic, obs)
    stepped = jax.tree.map(lambda p, g: p - 0.5 * g, params["actor"], grads)
    before, after = mu(params["actor"], obs)[:, 0], mu(stepped, obs)[:, 0]
    assert float(after.mean()) > float(before.mean()) + 1e-3


def test_actions_stay_within_the_limits_and_off_the_grid(env_and_params, trainer, compiled):
    env, env_params = env_and_params
    tr = trainer
    init, run_chunk = compiled
    # a saturating actor: every weight large, so tanh sits at +-1
    params = init(jax.random.key(4), ddpg.make_hparams()).params
    big = jax.tree.map(lambda x: 100.0 * jnp.sign(x) + 1.0, params)
    obs = 50.0 * jax.random.normal(jax.random.key(5), (256, 8))
    a = tr.policy(big, obs)
    chex.assert_shape(a, (256, 2))
    assert float(jnp.max(jnp.abs(a))) <= float(env_params.max_accel)
    # behaviour actions with a large OU noise (stationary std ~15): clipped to the box, never
    # projected onto the grid
    hp = ddpg.make_hparams(ou_sigma=15.0)
    ts, _ = run_chunk(init(jax.random.key(6), hp), hp)
    stored = np.asarray(ts.buffer.data.action[: int(ts.buffer.size)])
    amax = float(env_params.max_accel)
    assert stored.shape == (60, 2) and np.all(np.abs(stored) <= amax)
    assert np.any(np.abs(stored) == amax)  # the clip was hit...
    grid = np.asarray(env.action_grid(env_params))
    off = [not np.any(np.all(np.isclose(grid, s), axis=1)) for s in stored]
    assert np.mean(off) > 0.5  # ...and most actions lie between the grid's levels
    # a small noise leaves the actions strictly inside the box
    hp = ddpg.make_hparams(ou_sigma=0.5)
    ts, _ = run_chunk(init(jax.random.key(6), hp), hp)
    assert np.all(np.abs(np.asarray(ts.buffer.data.action[:60])) < amax)


def test_chunk_is_deterministic_and_compiles_once(compiled):
    hp = ddpg.make_hparams()
    init, counted = compiled  # shared by the module's tests: one trace for all of them
    ts0 = init(jax.random.key(0), hp)
    a, ma = counted(ts0, hp)
    b, mb = counted(ts0, hp)
    chex.assert_trees_all_equal(a.params, b.params)
    chex.assert_trees_all_equal(ma, mb)
    c, _ = counted(a, hp.replace(critic_lr=jnp.float32(3e-4)))  # new values, no retrace
    assert int(c.env_steps) == 2 * TINY.loop.chunk_steps
    assert int(c.updates) == 2 * TINY.loop.chunk_steps - TINY.loop.learning_starts + 1
    assert int(ma.first_bad_step) == -1 and np.isfinite(float(ma.loss))
    # the targets moved (soft updates) but lag the online networks
    assert not np.allclose(jax.tree.leaves(a.target_params)[0], jax.tree.leaves(ts0.params)[0])
    assert not np.allclose(jax.tree.leaves(a.target_params)[0], jax.tree.leaves(a.params)[0])


def test_vmapped_seed_starts_like_a_solo_run(trainer, compiled):
    tr = trainer
    init, run_chunk = compiled
    hp = ddpg.make_hparams()
    seeds = [5, 6, 7]
    keys = jnp.stack([jax.random.key(s) for s in seeds])
    hps = jax.tree.map(lambda x: jnp.stack([x] * 3), hp)
    batched = runner.batched_init(tr)(keys, hps)
    for i, s in enumerate(seeds):
        solo = init(jax.random.key(s), hp)
        chex.assert_trees_all_close(jax.tree.map(lambda x, i=i: x[i], batched.params),
                                    solo.params)
        np.testing.assert_allclose(batched.obs[i], solo.obs, rtol=1e-6, atol=1e-6)
    assert not np.allclose(batched.obs[0], batched.obs[1])
    vb, _ = jax.jit(jax.vmap(tr.run_chunk))(batched, hps)
    solo, _ = run_chunk(init(jax.random.key(6), hp), hp)
    # the transitions agree too, past learning_starts (so through the updates)
    n = TINY.loop.chunk_steps
    np.testing.assert_allclose(vb.buffer.data.action[1][:n], solo.buffer.data.action[:n],
                               rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(vb.buffer.data.obs[1][:n], solo.buffer.data.obs[:n],
                               rtol=1e-4, atol=1e-4)


def test_invalid_hparams_name_the_field():
    with pytest.raises(ValueError, match="tau"):
        ddpg.make_hparams(tau=0.0)
    with pytest.raises(ValueError, match="critic_lr"):
        ddpg.make_hparams(critic_lr=-1.0)
    with pytest.raises(ValueError, match="ou_sigma"):
        ddpg.make_hparams(ou_sigma=-1.0)
    with pytest.raises(ValueError, match="unknown hyper-parameter"):
        ddpg.make_hparams(learning_rate=1e-3)
    with pytest.raises(ValueError, match="unknown algo"):
        ddpg.make_hparams("gdqn")



@pytest.mark.integration
@pytest.mark.same_bits
@pytest.mark.parametrize("batched", [False, True])
def test_the_ladder_is_the_frozen_closure_program_bit_for_bit(env_and_params, batched):
    """`ddpg.make_train`'s ladder of top-level functions against the frozen copy of the
    closure-style trainer it replaced (tests/reference/ddpg_closure.py), compiled in this
    process: every leaf of the state and of the chunk metrics, bit for bit, after each of two
    chunks; one seed's own program, and two seeds of two hyper-parameter points under vmap."""
    from agents.test_tables import _assert_same_bits
    from reference.ddpg_closure import make_reference

    env, params = env_and_params
    trainer = ddpg.make_train(TINY, env, params)
    ref_init, ref_chunk = make_reference(TINY, env, params)
    if batched:
        hps = [ddpg.make_hparams(), ddpg.make_hparams(tau=0.05, ou_sigma=2.0)]
        hp = jax.tree.map(lambda *x: jnp.stack(x), *hps)
        key, wrap = jax.random.split(jax.random.key(0), 2), jax.vmap
    else:
        hp, key, wrap = ddpg.make_hparams(), jax.random.key(3), (lambda f: f)
    out = {}
    for what, init, chunk in (("ref", ref_init, ref_chunk),
                              ("new", trainer.init, trainer.run_chunk)):
        init, chunk = jax.jit(wrap(init)), jax.jit(wrap(chunk))
        ts = init(key, hp)
        ts, m1 = chunk(ts, hp)
        ts, m2 = chunk(ts, hp)
        out[what] = ts, tuple(m1) + tuple(m2)
    (ts_r, m_r), (ts_n, m_n) = out["ref"], out["new"]
    assert np.all(np.asarray(ts_r.updates) > 0) and np.all(np.asarray(ts_r.episodes) >= 0)
    _assert_same_bits(m_r, m_n, "metrics")
    _assert_same_bits(ts_r, ts_n, "state")
