"""4. peers, same network, batch, buffer and update ratio (train_freq = gradient_steps = 1):
Stable-Baselines3 DQN (PyTorch, CPU, torch threads = cores) on the Gymnasium face, and the loop
most users write (a Python loop over the Gymnasium env calling one jitted update per step,
CleanRL style), each in env steps/s over a fixed number of steps after a warm-up."""

from __future__ import annotations

import importlib.util

import jax
import jax.numpy as jnp
import numpy as np

import gdqn_jax
from gdqn_jax.agents import replay
from gdqn_jax.bench.ceiling import make_update
from gdqn_jax.bench.common import (
    INSTALL_HINT,
    BenchConfig,
    clock_now,
    elapsed_since,
    is_ok,
    rate_of,
    usable_cores,
)
from gdqn_jax.bench.workers import run_worker
from gdqn_jax.env import step_autoreset
from gdqn_jax.wrappers.gym import ENV_ID


def bench_python_loop(cfg: BenchConfig, face: str = "gym") -> dict:
    """The loop most users write (CleanRL's dqn_jax style): a Python loop over the env, a numpy
    replay buffer, a jitted greedy action and one jitted double-DQN update per env step, the
    target copied every `target_period` updates. face: "gym" (the Gymnasium env) or "pure"
    (the pure env's jitted step_autoreset, called one step at a time)."""
    init, update, q_values = make_update(cfg)
    update = jax.jit(update, donate_argnums=(0, 2))
    greedy = jax.jit(lambda params, obs: jnp.argmax(q_values(params, obs)))
    params, target, opt_state = init(jax.random.key(0))
    rng = np.random.default_rng(0)
    cap, n_batch = cfg.buffer_size, cfg.batch_size
    buf_obs = np.zeros((cap, 8), np.float32)
    buf_next = np.zeros((cap, 8), np.float32)
    buf_act = np.zeros(cap, np.int32)
    buf_rew = np.zeros(cap, np.float32)
    buf_term = np.zeros(cap, np.bool_)
    epsilon = 0.1

    if face == "gym":
        import gymnasium as gym

        env = gym.make(ENV_ID, preset=cfg.preset)
        obs, _ = env.reset(seed=0)

        def env_step(a):
            nonlocal obs
            next_obs, r, term, trunc, _ = env.step(a)
            out = (obs, next_obs, r, term)
            obs = next_obs if not (term or trunc) else env.reset()[0]
            return out
    elif face == "pure":
        pure, env_params = gdqn_jax.make(preset=cfg.preset)
        step_jit = jax.jit(lambda k, s, a: step_autoreset(pure, k, s, a, env_params))
        obs_j, state = pure.reset(jax.random.key(0), env_params)
        obs = np.asarray(obs_j)
        key = jax.random.key(1)

        def env_step(a):
            nonlocal obs, state, key
            key, k = jax.random.split(key)
            obs_j, state, r, term, _, info = step_jit(k, state, a)
            next_obs, r, term, new_obs = jax.device_get((info["final_obs"], r, term, obs_j))
            out = (obs, next_obs, float(r), bool(term))
            obs = np.asarray(new_obs)
            return out
    else:
        raise ValueError(f"face = {face!r}: choose 'gym' or 'pure'")

    t = 0
    updates = 0

    def run(n):
        nonlocal params, target, opt_state, t, updates
        for _ in range(n):
            if rng.random() < epsilon:
                a = int(rng.integers(25))
            else:
                a = int(greedy(params, obs))
            o, o2, r, term = env_step(a)
            i = t % cap
            buf_obs[i], buf_next[i], buf_act[i], buf_rew[i], buf_term[i] = o, o2, a, r, term
            t += 1
            if t >= cfg.peer_learning_starts:
                idx = rng.integers(0, min(t, cap), n_batch)
                batch = replay.Transition(obs=buf_obs[idx], action=buf_act[idx],
                                          reward=buf_rew[idx], next_obs=buf_next[idx],
                                          terminated=buf_term[idx])
                params, opt_state, loss = update(params, target, opt_state, batch)
                updates += 1
                if updates % cfg.target_period == 0:
                    target = jax.tree.map(jnp.copy, params)
        jax.block_until_ready(params)

    start = clock_now()
    run(max(cfg.peer_warmup, cfg.peer_learning_starts + 10))  # compiles, fills learning_starts
    warm_s, _ = elapsed_since(start)
    start = clock_now()
    run(cfg.peer_steps)
    wall, cpu = elapsed_since(start)
    return {"status": "ok", "face": face, "steps": cfg.peer_steps, "warmup_seconds": warm_s,
            "seconds": wall, "cpu_seconds": cpu,
            "env_steps_per_second": rate_of(cfg.peer_steps, wall)}


def sb3_available() -> bool:
    return all(importlib.util.find_spec(m) is not None for m in ("stable_baselines3", "torch"))


def run_sb3(cfg: BenchConfig, threads: int) -> dict:
    """SB3 DQN on the Gymnasium face (in a worker process): the same network and activations,
    RMSProp, batch, buffer, train_freq = gradient_steps = 1 and a small learning_starts."""
    import gymnasium as gym
    import stable_baselines3
    import torch
    from stable_baselines3 import DQN
    from stable_baselines3.common.callbacks import BaseCallback

    torch.set_num_threads(threads)
    env = gym.make(ENV_ID, preset=cfg.preset)
    model = DQN(
        "MlpPolicy", env, learning_rate=2.5e-4, buffer_size=cfg.buffer_size,
        learning_starts=cfg.peer_learning_starts, batch_size=cfg.batch_size, gamma=0.99,
        train_freq=1, gradient_steps=1, target_update_interval=cfg.target_period,
        exploration_fraction=0.1, exploration_final_eps=0.1,
        policy_kwargs=dict(net_arch=list(cfg.hidden), activation_fn=torch.nn.ReLU,
                           optimizer_class=torch.optim.RMSprop),
        device="cpu", seed=0, verbose=0,
    )
    warmup = max(cfg.peer_warmup, cfg.peer_learning_starts + 10)
    marks = {}

    class Clock(BaseCallback):
        """Times the window [warmup, warmup + peer_steps) inside one learn() call."""

        def _on_step(self) -> bool:
            if self.num_timesteps in (warmup, warmup + cfg.peer_steps):
                marks[self.num_timesteps] = clock_now()
            return True

    start = clock_now()
    model.learn(total_timesteps=warmup + cfg.peer_steps, callback=Clock())
    warm_s = marks[warmup][0] - start[0]
    wall = marks[warmup + cfg.peer_steps][0] - marks[warmup][0]
    cpu = marks[warmup + cfg.peer_steps][1] - marks[warmup][1]
    return {"status": "ok", "steps": cfg.peer_steps, "warmup_seconds": warm_s, "seconds": wall,
            "cpu_seconds": cpu, "env_steps_per_second": rate_of(cfg.peer_steps, wall),
            "torch_threads": torch.get_num_threads(), "torch": torch.__version__,
            "stable_baselines3": stable_baselines3.__version__,
            "optimizer": "RMSprop", "net_arch": list(cfg.hidden)}


def bench_sb3(cfg: BenchConfig, available: bool | None = None) -> dict:
    """SB3 DQN in a worker process, with torch threads = the usable cores and, where that is
    more than one, with one thread too (OpenMP threads spin, and on a busy machine one thread
    can be the faster): the figure is the better of the two, the most favourable to the peer."""
    if not (sb3_available() if available is None else available):
        return {"status": "not installed",
                "message": f"stable-baselines3 and torch are not importable: {INSTALL_HINT}"}
    threads = sorted({len(usable_cores()), 1}, reverse=True)
    runs = run_worker({"kind": "sb3", "cfg": cfg.to_json(), "threads": threads}, cfg,
                      expect=len(threads))
    ok = [r for r in runs if is_ok(r)]
    if not ok:
        return runs[0]
    best = max(ok, key=lambda r: r["env_steps_per_second"])
    return {**best, "by_threads": runs}


def bench_peers(cfg: BenchConfig, sb3: bool | None = None, log=print) -> dict:
    out = {}
    out["sb3"] = bench_sb3(cfg, sb3)
    _log_peer(log, "SB3 DQN (torch)", out["sb3"])
    out["python_loop"] = bench_python_loop(cfg, "gym")
    _log_peer(log, "Python loop, gym env", out["python_loop"])
    if cfg.extras:
        out["python_loop_pure_env"] = bench_python_loop(cfg, "pure")
        _log_peer(log, "Python loop, pure env", out["python_loop_pure_env"])
    return out


def _log_peer(log, name, r):
    if r.get("status") == "ok":
        log(f"  {name}: {r['env_steps_per_second']:,.0f} env steps/s")
    else:
        log(f"  {name}: {r.get('status')}: {r.get('message', r.get('error', ''))}")
