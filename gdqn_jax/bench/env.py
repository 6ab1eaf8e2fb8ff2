"""1. env: env steps/s of the pure env under jit(vmap) in a lax.scan at 1 ... 65,536 layouts,
and of the Gymnasium face one step at a time."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

import gdqn_jax
from gdqn_jax.bench.common import (
    BenchConfig,
    clock_now,
    compile_aot,
    elapsed_since,
    rate_of,
    timed_calls,
)
from gdqn_jax.env import step_autoreset
from gdqn_jax.env.tasks import TASK_IDS
from gdqn_jax.wrappers.gym import ENV_ID


def env_steps_for(cfg: BenchConfig, batch: int) -> int:
    return int(np.clip(cfg.env_step_budget // batch, cfg.env_min_steps, cfg.env_max_steps))


def bench_env_vmapped(cfg: BenchConfig, batch: int) -> dict:
    """The pure env at `batch` layouts, jit(vmap(step_autoreset)) in a lax.scan; uniformly random
    grid actions, so every step is a real transition and episodes auto-reset."""
    env, params = gdqn_jax.make(TASK_IDS[cfg.task], preset=cfg.preset)
    steps = env_steps_for(cfg, batch)

    def rollout(carry):
        states, key, total = carry

        def body(c, _):
            states, key = c
            key, k_act, k_step = jax.random.split(key, 3)
            actions = jax.random.randint(k_act, (batch,), 0, env.num_actions)
            step = lambda k, s, a: step_autoreset(env, k, s, a, params)
            _, states, reward, *_ = jax.vmap(step)(jax.random.split(k_step, batch), states,
                                                   actions)
            return (states, key), jnp.sum(reward)

        (states, key), rewards = jax.lax.scan(body, (states, key), None, length=steps)
        return states, key, total + jnp.sum(rewards)

    keys = jax.random.split(jax.random.key(0), batch)
    _, states = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    carry = (states, jax.random.key(1), jnp.float32(0))
    compiled, compile_s = compile_aot(jax.jit(rollout, donate_argnums=0), carry)
    _, wall, cpu, walls = timed_calls(compiled, carry, cfg.repeats)
    return {"layouts": batch, "steps": steps, "compile_seconds": compile_s, "seconds": wall,
            "cpu_seconds": cpu, "all_seconds": walls,
            "env_steps_per_second": rate_of(batch * steps, wall)}


def bench_gym(cfg: BenchConfig) -> dict:
    """The Gymnasium face, one `env.step` at a time (random actions, reset on episode end)."""
    import gymnasium as gym

    env = gym.make(ENV_ID, preset=cfg.preset)
    rng = np.random.default_rng(0)
    env.reset(seed=0)

    def run(n):
        for _ in range(n):
            _, _, term, trunc, _ = env.step(int(rng.integers(25)))
            if term or trunc:
                env.reset()

    run(200)  # compiles the jitted step and reset
    start = clock_now()
    run(cfg.gym_steps)
    wall, cpu = elapsed_since(start)
    env.close()
    return {"steps": cfg.gym_steps, "seconds": wall, "cpu_seconds": cpu,
            "env_steps_per_second": rate_of(cfg.gym_steps, wall)}


def bench_env(cfg: BenchConfig, log=print) -> dict:
    out = {"gym": bench_gym(cfg), "vmapped": []}
    log(f"  gymnasium face: {out['gym']['env_steps_per_second']:,.0f} env steps/s")
    for b in cfg.env_batches:
        r = bench_env_vmapped(cfg, b)
        out["vmapped"].append(r)
        log(f"  jit(vmap) x {b}: {r['env_steps_per_second']:,.0f} env steps/s "
            f"(compile {r['compile_seconds']:.1f} s)")
    return out
