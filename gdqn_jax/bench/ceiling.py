"""2. ceiling: gradient updates/s of the bare double-DQN update alone (the paper's network, batch
64, RMSProp) in a lax.scan, each on a minibatch drawn from a buffer of random transitions with
the trainer's own O(batch) sampling: the limit the full trainer can approach."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax

import gdqn_jax
from gdqn_jax.agents import gdqn, losses, replay
from gdqn_jax.bench.common import BenchConfig, compile_aot, rate_of, timed_calls, train_config


def random_transitions(key, n: int, num_actions: int = 25) -> replay.Transition:
    k = jax.random.split(key, 5)
    return replay.Transition(
        obs=jax.random.normal(k[0], (n, 8)),
        action=jax.random.randint(k[1], (n,), 0, num_actions, dtype=jnp.int32),
        reward=jax.random.normal(k[2], (n,)),
        next_obs=jax.random.normal(k[3], (n, 8)),
        terminated=jax.random.bernoulli(k[4], 0.05, (n,)),
    )


def make_update(cfg: BenchConfig):
    """The bare double-DQN update of the trainer: loss, gradient, RMSProp. Returns
    (init(key) -> (params, target_params, opt_state), update(params, target, opt, batch))."""
    tc = train_config(cfg, 100)
    _, env_params = gdqn_jax.make(preset=cfg.preset)
    net, q_values = gdqn.make_q_network(tc, env_params)
    optimizer = gdqn.make_optimizer()
    hp = gdqn.make_hparams("gdqn")

    def init(key):
        params = net.init(key, jnp.zeros(8, jnp.float32))
        opt_state = gdqn.set_opt_hparams(optimizer.init(params), hp)
        # a copy, not the same buffers: callers donate the online parameters
        return params, jax.tree.map(jnp.copy, params), opt_state

    def loss_fn(params, target_params, batch):
        q_tm1 = q_values(params, batch.obs)
        q_t_online = q_values(params, batch.next_obs)
        q_t_target = q_values(target_params, batch.next_obs)
        discount_t = hp.discount * (1.0 - batch.terminated.astype(jnp.float32))
        return jnp.mean(jax.vmap(losses.double_q_loss)(
            q_tm1, batch.action, batch.reward, discount_t, q_t_target, q_t_online))

    def update(params, target_params, opt_state, batch):
        loss, grads = jax.value_and_grad(loss_fn)(params, target_params, batch)
        updates, opt_state = optimizer.update(grads, opt_state, params)
        return optax.apply_updates(params, updates), opt_state, loss

    return init, update, q_values


def bench_ceiling(cfg: BenchConfig) -> dict:
    init, update, _ = make_update(cfg)
    buffer = replay.make_replay(cfg.buffer_size, cfg.batch_size)
    example = jax.tree.map(lambda x: x[0], random_transitions(jax.random.key(0), 1))
    data = jax.jit(lambda key: buffer.add_batch(
        buffer.init(example), random_transitions(key, cfg.buffer_size)))(jax.random.key(1))
    n = cfg.update_steps

    def run(carry, data):
        def body(c, _):
            params, target, opt_state, key = c
            key, k = jax.random.split(key)
            params, opt_state, loss = update(params, target, opt_state, buffer.sample(data, k))
            return (params, target, opt_state, key), loss

        carry, loss = jax.lax.scan(body, carry, None, length=n)
        return carry

    carry = (*init(jax.random.key(2)), jax.random.key(3))
    compiled, compile_s = compile_aot(jax.jit(run, donate_argnums=0), carry, data)
    _, wall, cpu, walls = timed_calls(lambda c: compiled(c, data), carry, cfg.repeats)
    return {"updates": n, "batch_size": cfg.batch_size, "hidden": list(cfg.hidden),
            "buffer_size": cfg.buffer_size, "compile_seconds": compile_s, "seconds": wall,
            "cpu_seconds": cpu, "all_seconds": walls,
            "updates_per_second": rate_of(n, wall), "updates_per_cpu_second": rate_of(n, cpu)}
