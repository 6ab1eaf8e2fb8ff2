"""Env stepping speed: the JAX env under jit(vmap) in a scan against the Gymnasium face.

    python experiments/bench_env.py [--batches 1,64,1024,16384] [--steps 200] [--out FILE.json]

Both are measured in this one run, on this machine. The batched env auto-resets (random layouts,
a uniformly random grid action each step) so every step is a real transition. Compile time is
reported apart from run time (the best of three timed calls).
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np

import gdqn_jax
from gdqn_jax.env import step_autoreset


def bench_vmapped(batch: int, steps: int, preset: str = "paper") -> dict:
    env, params = gdqn_jax.make(preset=preset)

    def rollout(key):
        keys = jax.random.split(key, batch)
        _, states = jax.vmap(env.reset, in_axes=(0, None))(keys, params)

        def body(carry, _):
            states, key = carry
            key, k_act, k_step = jax.random.split(key, 3)
            actions = jax.random.randint(k_act, (batch,), 0, env.num_actions)
            step = lambda k, s, a: step_autoreset(env, k, s, a, params)
            _, states, reward, *_ = jax.vmap(step)(jax.random.split(k_step, batch), states,
                                                   actions)
            return (states, key), jnp.sum(reward)

        _, rewards = jax.lax.scan(body, (states, key), None, length=steps)
        return jnp.sum(rewards)

    fn = jax.jit(rollout)
    t0 = time.perf_counter()
    jax.block_until_ready(fn(jax.random.key(0)))
    compile_s = time.perf_counter() - t0
    times = []
    for i in range(3):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(jax.random.key(i + 1)))
        times.append(time.perf_counter() - t0)
    best = min(times)
    return {"batch": batch, "steps": steps, "compile_seconds": compile_s, "seconds": best,
            "env_steps_per_second": batch * steps / best}


def bench_gym(steps: int, preset: str = "paper") -> dict:
    import gymnasium as gym

    env = gym.make("gdqn_jax/AirHockeyStrike-v0", preset=preset)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    for _ in range(50):  # warm the jit caches before timing
        _, _, term, trunc, _ = env.step(int(rng.integers(25)))
        if term or trunc:
            env.reset()
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(int(rng.integers(25)))
        if term or trunc:
            env.reset()
    dt = time.perf_counter() - t0
    return {"steps": steps, "seconds": dt, "env_steps_per_second": steps / dt}


def machine() -> dict:
    cpu = platform.processor()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if "model name" in line)
    except (OSError, StopIteration):
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "jax": jax.__version__,
            "backend": jax.default_backend()}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--batches", default="1,64,1024,16384")
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--gym-steps", type=int, default=3000)
    parser.add_argument("--preset", default="paper")
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    batches = [int(b) for b in args.batches.split(",")]
    results = {"machine": machine(), "gym": bench_gym(args.gym_steps, args.preset),
               "vmapped": [bench_vmapped(b, args.steps, args.preset) for b in batches]}
    gym_sps = results["gym"]["env_steps_per_second"]
    best = max(results["vmapped"], key=lambda r: r["env_steps_per_second"])
    results["ratio_best_vmapped_over_gym"] = best["env_steps_per_second"] / gym_sps
    print(f"machine: {results['machine']['cpu']} ({results['machine']['cores']} cores)")
    print(f"{'path':>24} {'env steps/s':>14} {'compile s':>10}")
    print(f"{'gymnasium, one step':>24} {gym_sps:14,.0f} {'-':>10}")
    for r in results["vmapped"]:
        print(f"{'jit(vmap) x ' + str(r['batch']):>24} {r['env_steps_per_second']:14,.0f} "
              f"{r['compile_seconds']:10.2f}")
    print(f"best vmapped / gymnasium: {results['ratio_best_vmapped_over_gym']:,.0f}x")
    if args.out:
        from gdqn_jax.io import write_json

        write_json(args.out, results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
