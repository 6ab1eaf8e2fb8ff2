"""Speed benchmarks, measured side by side in one run on this machine.

    gdqn-jax bench --out results/bench.json [--quick] [--only env,ceiling,trainer,peers,sweep]

1. env: env steps/s of the pure env under jit(vmap) in a lax.scan at 1 ... 65,536 layouts, and
   of the Gymnasium face one step at a time.
2. ceiling: gradient updates/s of the bare double-DQN update alone (the paper's network, batch
   64, RMSProp) in a lax.scan, each on a minibatch drawn from a buffer of random transitions with
   the trainer's own O(batch) sampling: the limit the full trainer can approach.
3. trainer: env steps/s of the full GDQN trainer for one seed (one update per env step), run as
   the CLI runs it (jit(vmap(run_chunk)) over a batch of one).
4. peers, same network, batch, buffer and update ratio (train_freq = gradient_steps = 1):
   Stable-Baselines3 DQN (PyTorch, CPU, torch threads = cores) on the Gymnasium face, and the
   loop most users write (a Python loop over the Gymnasium env calling one jitted update per
   step, CleanRL style), each in env steps/s over a fixed number of steps after a warm-up.
5. sweep: total env steps/s of many seeds on `sweep_cores` cores laid out as one vmapped
   program, the same sharded over forced host devices (shard_map), and one process per core
   (pinned with sched_setaffinity) each vmapping its share; against one seed on one core.
   Every layout runs in its own pinned subprocess, so XLA_FLAGS apply before jax is imported.

Compile time (lower + compile) is reported apart from run time; each run figure is the best of
`repeats` timed calls after a warm-up call. The JSON holds the CPU model, core count, load
average and package versions, the figures, and a `ratios` object computed from those figures
by `compute_ratios`. A benchmark, never a test: nothing here asserts on wall time.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.metadata
import importlib.util
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax

import gdqn_jax
from gdqn_jax.agents import gdqn, losses, replay
from gdqn_jax.agents.registry import algo_module
from gdqn_jax.env import step_autoreset
from gdqn_jax.env.gym import ENV_ID

PARTS = ("env", "ceiling", "trainer", "peers", "sweep")
TARGETS = {  # issue 6, on the 2-core CPU
    "train_over_ceiling": 0.85,
    "train_over_sb3": 10.0,
    "train_over_python_loop": 2.5,
    "sweep_2core_over_1core": 1.8,
    "env_vmapped_over_gym": 1000.0,
}
PACKAGES = ("jax", "jaxlib", "flax", "optax", "chex", "gymnasium", "numpy", "torch",
            "stable-baselines3")
INSTALL_HINT = "pip install -e .[bench]"
_RESULT = "BENCH_RESULT "
_READY = "BENCH_READY"


@dataclasses.dataclass(frozen=True)
class BenchConfig:
    """Sizes of every measurement. The defaults are the paper's network and batch."""

    hidden: tuple[int, ...] = (100, 100, 40)
    batch_size: int = 64
    buffer_size: int = 200_000
    preset: str = "paper"
    repeats: int = 3
    env_batches: tuple[int, ...] = (1, 64, 1_024, 16_384, 65_536)
    env_step_budget: int = 2_000_000  # env steps per timed call; steps = budget / layouts
    env_max_steps: int = 2_000
    env_min_steps: int = 20
    gym_steps: int = 2_000
    update_steps: int = 3_000  # updates per timed call of the ceiling
    train_steps: int = 3_000  # env steps per timed call (one chunk) of the trainer
    learning_starts: int = 1_000  # the trainer's; the peers use peer_learning_starts
    peer_learning_starts: int = 100
    peer_warmup: int = 300  # env steps before the timed window (past learning_starts)
    peer_steps: int = 1_500
    target_period: int = 1_000  # the peers' fixed target period (updates)
    sweep_seeds: tuple[int, ...] = (1, 2, 4, 8, 16, 32)
    sweep_seed_steps: int = 3_000  # seed-steps per timed call; chunk = this / seeds
    sweep_min_chunk: int = 100
    process_seeds: tuple[int, ...] = (1, 4)  # seeds per pinned process
    sweep_cores: int = 2
    worker_timeout: float = 900.0
    extras: bool = True  # also the trainer without vmap and the Python loop over the pure env

    def to_json(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v
                for k, v in dataclasses.asdict(self).items()}

    @staticmethod
    def from_json(obj: dict) -> BenchConfig:
        fields = {f.name for f in dataclasses.fields(BenchConfig)}
        return BenchConfig(**{k: tuple(v) if isinstance(v, list) else v
                              for k, v in obj.items() if k in fields})


QUICK = dict(
    repeats=2, env_step_budget=500_000, env_max_steps=1_000, gym_steps=1_000,
    update_steps=1_500, train_steps=1_500, peer_steps=600, peer_warmup=200,
    sweep_seeds=(1, 2, 8), sweep_seed_steps=2_000, process_seeds=(1,),
)


def train_config(cfg: BenchConfig, chunk_steps: int, learning_starts: int | None = None):
    """The trainer's static config for a benchmark chunk of `chunk_steps` env steps."""
    return gdqn.TrainConfig(
        algo="gdqn", preset=cfg.preset, total_steps=chunk_steps * 1_000, chunk_steps=chunk_steps,
        buffer_size=cfg.buffer_size, batch_size=cfg.batch_size, hidden=tuple(cfg.hidden),
        learning_starts=cfg.learning_starts if learning_starts is None else learning_starts,
        num_eval_layouts=8,
    ).validate()


# ----------------------------------------------------------------------------- machine, timing


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            return next(line.split(":", 1)[1].strip() for line in f if "model name" in line)
    except (OSError, StopIteration):
        return platform.processor() or platform.machine()


def usable_cores() -> list[int]:
    if hasattr(os, "sched_getaffinity"):
        return sorted(os.sched_getaffinity(0))
    return list(range(os.cpu_count() or 1))


def load_average() -> list[float] | None:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


def package_versions() -> dict[str, str]:
    from gdqn_jax.runner import package_versions as core_versions

    out = core_versions()
    for name in PACKAGES:
        if name not in out:
            try:
                out[name] = importlib.metadata.version(name)
            except importlib.metadata.PackageNotFoundError:
                out[name] = "missing"
    return out


def machine() -> dict:
    return {
        "cpu": cpu_model(), "cores": os.cpu_count(), "usable_cores": len(usable_cores()),
        "platform": platform.platform(), "backend": jax.default_backend(),
        "devices": [str(d) for d in jax.devices()],
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "gdqn_jax_source": str(Path(gdqn_jax.__file__).resolve().parent),
    }


def _clock():
    return time.perf_counter(), time.process_time()


def _since(start) -> tuple[float, float]:
    wall, cpu = _clock()
    return wall - start[0], cpu - start[1]


def compile_aot(fn, *args):
    """(compiled, seconds): lower and compile `fn` (a jax.jit) for `args`."""
    start = time.perf_counter()
    compiled = fn.lower(*args).compile()
    return compiled, time.perf_counter() - start


def timed_calls(call, state, repeats: int):
    """Run `state = call(state)` once to warm up, then `repeats` timed times.

    Returns (state, best wall seconds, the CPU seconds of that call, all wall seconds). CPU time
    is this process's (all threads): on a shared machine it shows how much of the wall time the
    process actually ran."""
    state = jax.block_until_ready(call(state))
    walls, cpus = [], []
    for _ in range(repeats):
        start = _clock()
        state = jax.block_until_ready(call(state))
        wall, cpu = _since(start)
        walls.append(wall)
        cpus.append(cpu)
    best = int(np.argmin(walls))
    return state, walls[best], cpus[best], walls


def _rate(n: float, seconds: float) -> float | None:
    return n / seconds if seconds and seconds > 0 else None


# ------------------------------------------------------------------------- 1. env stepping


def env_steps_for(cfg: BenchConfig, batch: int) -> int:
    return int(np.clip(cfg.env_step_budget // batch, cfg.env_min_steps, cfg.env_max_steps))


def bench_env_vmapped(cfg: BenchConfig, batch: int) -> dict:
    """The pure env at `batch` layouts, jit(vmap(step_autoreset)) in a lax.scan; uniformly random
    grid actions, so every step is a real transition and episodes auto-reset."""
    env, params = gdqn_jax.make(preset=cfg.preset)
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
            "env_steps_per_second": _rate(batch * steps, wall)}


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
    start = _clock()
    run(cfg.gym_steps)
    wall, cpu = _since(start)
    env.close()
    return {"steps": cfg.gym_steps, "seconds": wall, "cpu_seconds": cpu,
            "env_steps_per_second": _rate(cfg.gym_steps, wall)}


def bench_env(cfg: BenchConfig, log=print) -> dict:
    out = {"gym": bench_gym(cfg), "vmapped": []}
    log(f"  gymnasium face: {out['gym']['env_steps_per_second']:,.0f} env steps/s")
    for b in cfg.env_batches:
        r = bench_env_vmapped(cfg, b)
        out["vmapped"].append(r)
        log(f"  jit(vmap) x {b}: {r['env_steps_per_second']:,.0f} env steps/s "
            f"(compile {r['compile_seconds']:.1f} s)")
    return out


# ------------------------------------------------------------------------ 2. update ceiling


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
        opt_state = gdqn._set_opt_hparams(optimizer.init(params), hp)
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
            "updates_per_second": _rate(n, wall), "updates_per_cpu_second": _rate(n, cpu)}


# ------------------------------------------------------------------------------ 3. trainer


def make_batched(cfg: BenchConfig, seeds: int, chunk_steps: int, devices: int = 1,
                 vmapped: bool = True):
    """(jitted run_chunk over a batch of `seeds`, initial state, hparams): jit(vmap(run_chunk))
    as the CLI runs it, or with devices > 1 the same vmapped chunk under shard_map, each device
    running seeds / devices of the batch. vmapped=False: one seed, jit(run_chunk) alone."""
    tc = train_config(cfg, chunk_steps)
    env, env_params = gdqn_jax.make(preset=cfg.preset)
    algo = algo_module(tc.algo)
    trainer = algo.make_train(tc, env, env_params)
    hp_one = algo.make_hparams(tc.algo)
    hp = jax.tree.map(lambda x: jnp.stack([x] * seeds), hp_one)
    keys = jnp.stack([jax.random.key(s) for s in range(seeds)])
    if not vmapped:
        if seeds != 1 or devices != 1:
            raise ValueError("vmapped=False runs one seed on one device")
        ts = jax.jit(trainer.init)(keys[0], hp_one)
        return jax.jit(trainer.run_chunk, donate_argnums=0), ts, hp_one
    run_chunk = jax.vmap(trainer.run_chunk)
    init = jax.vmap(trainer.init)
    if devices > 1:
        from jax.sharding import NamedSharding
        from jax.sharding import PartitionSpec as P

        if seeds % devices:
            raise ValueError(f"seeds = {seeds} is not a multiple of devices = {devices}")
        mesh = jax.make_mesh((devices,), ("batch",), devices=jax.devices()[:devices])
        run_chunk = jax.shard_map(run_chunk, mesh=mesh, in_specs=P("batch"),
                                  out_specs=P("batch"))
        init = jax.shard_map(init, mesh=mesh, in_specs=P("batch"), out_specs=P("batch"))
        sharding = NamedSharding(mesh, P("batch"))
        hp, keys = jax.device_put((hp, keys), sharding)
    ts = jax.jit(init)(keys, hp)
    return jax.jit(run_chunk, donate_argnums=0), ts, hp


def bench_trainer(cfg: BenchConfig, seeds: int = 1, chunk_steps: int | None = None,
                  devices: int = 1, vmapped: bool = True) -> dict:
    chunk = cfg.train_steps if chunk_steps is None else chunk_steps
    fn, ts, hp = make_batched(cfg, seeds, chunk, devices, vmapped)
    compiled, compile_s = compile_aot(fn, ts, hp)
    ts, wall, cpu, walls = timed_calls(lambda s: compiled(s, hp)[0], ts, cfg.repeats)
    steps = int(np.asarray(jax.device_get(ts.env_steps)).reshape(-1)[0])
    return {"seeds": seeds, "devices": devices, "vmapped": vmapped, "chunk_steps": chunk,
            "compile_seconds": compile_s, "seconds": wall, "cpu_seconds": cpu,
            "all_seconds": walls, "env_steps_after": steps,
            "env_steps_per_second": _rate(seeds * chunk, wall),
            "env_steps_per_cpu_second": _rate(seeds * chunk, cpu)}


# -------------------------------------------------------------------------------- 4. peers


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

    start = _clock()
    run(max(cfg.peer_warmup, cfg.peer_learning_starts + 10))  # compiles, fills learning_starts
    warm_s, _ = _since(start)
    start = _clock()
    run(cfg.peer_steps)
    wall, cpu = _since(start)
    return {"status": "ok", "face": face, "steps": cfg.peer_steps, "warmup_seconds": warm_s,
            "seconds": wall, "cpu_seconds": cpu,
            "env_steps_per_second": _rate(cfg.peer_steps, wall)}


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
                marks[self.num_timesteps] = _clock()
            return True

    start = _clock()
    model.learn(total_timesteps=warmup + cfg.peer_steps, callback=Clock())
    warm_s = marks[warmup][0] - start[0]
    wall = marks[warmup + cfg.peer_steps][0] - marks[warmup][0]
    cpu = marks[warmup + cfg.peer_steps][1] - marks[warmup][1]
    return {"status": "ok", "steps": cfg.peer_steps, "warmup_seconds": warm_s, "seconds": wall,
            "cpu_seconds": cpu, "env_steps_per_second": _rate(cfg.peer_steps, wall),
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
    ok = [r for r in runs if _ok(r)]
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


# -------------------------------------------------------------------------------- 5. sweep


def sweep_chunk(cfg: BenchConfig, seeds: int) -> int:
    return max(cfg.sweep_min_chunk, cfg.sweep_seed_steps // seeds)


def _worker_sweep(cfg: BenchConfig, seeds_list, devices: int, sync: bool, emit) -> None:
    """Run the trainer for each seed count in turn and emit one result each. With `sync`, wait
    for a line on stdin before each timed call, so pinned processes time each call together."""
    for seeds in seeds_list:
        chunk = sweep_chunk(cfg, seeds)
        fn, ts, hp = make_batched(cfg, seeds, chunk, devices)
        compiled, compile_s = compile_aot(fn, ts, hp)
        ts = jax.block_until_ready(compiled(ts, hp)[0])
        walls, cpus, windows = [], [], []
        for _ in range(cfg.repeats):
            if sync:
                print(_READY, flush=True)
                sys.stdin.readline()
            t_start = time.time()
            start = _clock()
            ts = jax.block_until_ready(compiled(ts, hp)[0])
            wall, cpu = _since(start)
            windows.append([t_start, time.time()])
            walls.append(wall)
            cpus.append(cpu)
        best = int(np.argmin(walls))
        emit({"seeds": seeds, "devices": devices, "chunk_steps": chunk,
              "compile_seconds": compile_s, "seconds": walls[best], "all_seconds": walls,
              "cpu_seconds": cpus[best], "windows": windows, "call_steps": seeds * chunk,
              "env_steps_per_second": _rate(seeds * chunk, walls[best])})


def _pinned_command(cores: list[int] | None, job: dict) -> list[str]:
    """A command that pins itself to `cores` before jax is imported, then runs the worker."""
    code = (
        "import os, sys, runpy\n"
        "cores = [int(c) for c in sys.argv[1].split(',') if c]\n"
        "if cores and hasattr(os, 'sched_setaffinity'):\n"
        "    os.sched_setaffinity(0, cores)\n"
        "sys.argv = ['gdqn_jax.bench', '--worker', sys.argv[2]]\n"
        "runpy.run_module('gdqn_jax.bench', run_name='__main__', alter_sys=True)\n"
    )
    cores_arg = ",".join(map(str, cores or []))
    return [sys.executable, "-c", code, cores_arg, json.dumps(job)]


def _worker_env(devices: int) -> dict:
    env = dict(os.environ)
    flags = [f for f in env.get("XLA_FLAGS", "").split()
             if not f.startswith("--xla_force_host_platform_device_count")]
    if devices > 1:
        flags.append(f"--xla_force_host_platform_device_count={devices}")
    env["XLA_FLAGS"] = " ".join(flags)
    env.setdefault("JAX_PLATFORMS", "cpu")
    # the worker must import this checkout's gdqn_jax, also when run from a source tree
    root = str(Path(__file__).resolve().parent.parent)
    env["PYTHONPATH"] = os.pathsep.join([root, *filter(None, [env.get("PYTHONPATH")])])
    return env


class _Worker:
    def __init__(self, job: dict, cores: list[int] | None, devices: int = 1):
        self.stderr = tempfile.TemporaryFile(mode="w+")
        self.proc = subprocess.Popen(
            _pinned_command(cores, job), stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            stderr=self.stderr, text=True, env=_worker_env(devices))

    def read_until(self, marker: str, deadline: float) -> str | None:
        """The next stdout line starting with `marker`, None if the worker ended first."""
        while time.time() < deadline:
            line = self.proc.stdout.readline()
            if not line:
                return None
            if line.startswith(marker):
                return line[len(marker):].strip()
        return None

    def send(self, text: str) -> None:
        self.proc.stdin.write(text + "\n")
        self.proc.stdin.flush()

    def error(self) -> str:
        self.stderr.seek(0)
        return self.stderr.read()[-2000:]

    def close(self, timeout: float = 30.0) -> None:
        try:
            self.proc.stdin.close()
            self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.stderr.close()


def run_worker(job: dict, cfg: BenchConfig, cores: list[int] | None = None, devices: int = 1,
               expect: int = 1) -> list[dict]:
    """Run one worker to completion: its `expect` results, a {"status": "failed"} record with
    the tail of its stderr in place of each one it did not deliver."""
    w = _Worker(job, cores, devices)
    deadline = time.time() + cfg.worker_timeout
    results = []
    for _ in range(expect):
        line = w.read_until(_RESULT, deadline)
        if line is None:
            break
        results.append(json.loads(line))
    err = w.error() if len(results) < expect else ""
    w.close()
    return results + [{"status": "failed", "error": err}] * (expect - len(results))


def run_pinned_processes(cfg: BenchConfig, cores: list[int], job: dict, rounds) -> list[dict]:
    """One worker per core running `job`, every timed call started in all of them at once, for
    each round in turn (a worker runs `repeats` synchronised calls per round and then emits its
    result). See `combine_processes` for the total rate."""
    workers = [_Worker(job, [c]) for c in cores]
    deadline = time.time() + cfg.worker_timeout
    out = []

    def failed(k):
        return {"seeds_per_process": k, "status": "failed",
                "error": " | ".join(w.error() for w in workers)}

    try:
        for k in rounds:
            ready = True
            for _ in range(cfg.repeats):
                if not all(w.read_until(_READY, deadline) is not None for w in workers):
                    ready = False
                    break
                for w in workers:
                    w.send("go")
            rs = [w.read_until(_RESULT, deadline) for w in workers] if ready else [None]
            if any(r is None for r in rs):
                out.append(failed(k))
                break
            out.append(combine_processes(k, [json.loads(r) for r in rs]))
    finally:
        for w in workers:
            w.close()
    return out


def _worker_spin(cfg: BenchConfig, iterations: int, emit) -> None:
    """A fixed pure-Python loop (no threads, no jax), timed like the sweep workers' calls."""
    walls, windows = [], []
    for _ in range(cfg.repeats):
        print(_READY, flush=True)
        sys.stdin.readline()
        t_start, start = time.time(), time.perf_counter()
        x = 0
        for i in range(iterations):
            x += i * i
        walls.append(time.perf_counter() - start)
        windows.append([t_start, time.time()])
    emit({"windows": windows, "call_steps": iterations, "all_seconds": walls,
          "env_steps_per_second": _rate(iterations, min(walls))})


def bench_capacity(cfg: BenchConfig, cores: list[int], iterations: int = 15_000_000) -> dict:
    """How much of `cores` this run actually gets: a fixed loop on one core alone, then on every
    core at once. On an idle machine the speedup is the core count; other jobs lower it, and
    with it the ceiling of every multi-core sweep layout."""
    job = {"kind": "spin", "cfg": cfg.to_json(), "iterations": iterations}
    alone = run_pinned_processes(cfg, cores[:1], job, [1])[0]
    together = run_pinned_processes(cfg, cores, job, [1])[0]
    if not (_ok(alone) and _ok(together)):
        return {"status": "failed", "error": alone.get("error") or together.get("error")}
    return {"status": "ok", "cores": cores, "iterations": iterations,
            "one_core_rate": alone["env_steps_per_second"],
            "all_cores_rate": together["env_steps_per_second"],
            "speedup": together["env_steps_per_second"] / alone["env_steps_per_second"]}


def combine_processes(seeds_per_process: int, results: list[dict]) -> dict:
    """The total rate of processes that ran side by side: for each timed call (started in all
    of them at once), all their env steps over the span from the first start to the last end;
    the best call, as every other figure is the best of its calls. Never more than the sum of
    their own rates in that call."""
    calls = []
    for i in range(len(results[0]["windows"])):
        start = min(r["windows"][i][0] for r in results)
        end = max(r["windows"][i][1] for r in results)
        calls.append((sum(r["call_steps"] for r in results), end - start))
    rates = [_rate(n, span) for n, span in calls]
    best = int(np.argmax(rates))
    return {"status": "ok", "processes": len(results), "seeds_per_process": seeds_per_process,
            "seeds": seeds_per_process * len(results), "span_seconds": calls[best][1],
            "env_steps_per_second": rates[best], "all_env_steps_per_second": rates,
            "sum_of_process_rates": sum(r["env_steps_per_second"] for r in results),
            "per_process": results}


def bench_sweep(cfg: BenchConfig, log=print) -> dict:
    cores_all = usable_cores()
    if jax.default_backend() != "cpu":
        rows = [bench_trainer(cfg, s, sweep_chunk(cfg, s)) for s in cfg.sweep_seeds]
        return {"backend": jax.default_backend(), "vmap": rows}
    n = min(cfg.sweep_cores, len(cores_all))
    cores = cores_all[:n]
    job = lambda seeds, devices, sync=False: {"kind": "sweep", "cfg": cfg.to_json(),
                                              "seeds": list(seeds), "devices": devices,
                                              "sync": sync}
    out: dict[str, Any] = {"cores": cores, "backend": "cpu"}
    out["one_seed_one_core"] = run_worker(job([1], 1), cfg, cores[:1])[0]
    _log_sweep(log, "1 seed, 1 pinned core", out["one_seed_one_core"])
    out["vmap"] = run_worker(job(cfg.sweep_seeds, 1), cfg, cores, expect=len(cfg.sweep_seeds))
    for r in out["vmap"]:
        _log_sweep(log, f"vmap, {r.get('seeds', '?')} seeds, {n} cores", r)
    if n > 1:
        sharded = [s for s in cfg.sweep_seeds if s % n == 0]
        out["sharded"] = run_worker(job(sharded, n), cfg, cores, devices=n, expect=len(sharded))
        for r in out["sharded"]:
            _log_sweep(log, f"shard_map over {n} devices, {r.get('seeds', '?')} seeds", r)
        out["processes"] = run_pinned_processes(
            cfg, cores, job(cfg.process_seeds, 1, sync=True), cfg.process_seeds)
        for r in out["processes"]:
            _log_sweep(log, f"{n} pinned processes x {r.get('seeds_per_process', '?')} seeds", r)
        out["capacity"] = bench_capacity(cfg, cores)
        if _ok({**out["capacity"], "env_steps_per_second": out["capacity"].get("speedup")}):
            log(f"  this run's share of the {n} cores: {out['capacity']['speedup']:.2f} cores "
                "(a fixed loop on all of them at once over one alone)")
    out["best"] = best_sweep_layout(out)
    if out["best"]:
        log(f"  best layout on {n} cores: {out['best']['layout']} "
            f"({out['best']['env_steps_per_second']:,.0f} env steps/s)")
    return out


def _log_sweep(log, name, r):
    if r.get("status", "ok") == "ok":
        log(f"  {name}: {r['env_steps_per_second']:,.0f} env steps/s total")
    else:
        log(f"  {name}: {r.get('status')}: {r.get('error', '')[-300:]}")


def _ok(r) -> bool:
    return isinstance(r, dict) and r.get("status", "ok") == "ok" and bool(
        r.get("env_steps_per_second"))


def best_sweep_layout(sweep: dict) -> dict | None:
    """The multi-seed layout (2 or more seeds) with the highest total env steps/s."""
    cands = []
    for r in sweep.get("vmap", []):
        if _ok(r) and r["seeds"] >= 2:
            cands.append((f"vmap {r['seeds']} seeds", r))
    for r in sweep.get("sharded", []):
        if _ok(r) and r["seeds"] >= 2:
            cands.append((f"shard_map {r['devices']} devices x {r['seeds'] // r['devices']} "
                          "seeds", r))
    for r in sweep.get("processes", []):
        if _ok(r) and r["seeds"] >= 2:
            cands.append((f"{r['processes']} pinned processes x {r['seeds_per_process']} seeds",
                          r))
    if not cands:
        return None
    name, r = max(cands, key=lambda c: c[1]["env_steps_per_second"])
    return {"layout": name, "seeds": r["seeds"], "env_steps_per_second": r["env_steps_per_second"]}


# ------------------------------------------------------------------------------ the ratios


def _get(d, *path):
    for p in path:
        if not isinstance(d, dict) or p not in d:
            return None
        d = d[p]
    return d


def _div(a, b):
    if a is None or b is None or not b:
        return None
    return a / b


def _sps(r) -> float | None:
    return r["env_steps_per_second"] if _ok(r) else None


def compute_ratios(figures: dict) -> dict[str, float | None]:
    """The issue's ratios from the figures of one run; None where a figure is missing."""
    trainer = _sps(figures.get("trainer"))
    vmapped = [r["env_steps_per_second"] for r in _get(figures, "env", "vmapped") or []
               if _ok(r)]
    best = _get(figures, "sweep", "best")
    return {
        "train_over_ceiling": _div(trainer, _get(figures, "ceiling", "updates_per_second")),
        "train_over_sb3": _div(trainer, _sps(_get(figures, "peers", "sb3"))),
        "train_over_python_loop": _div(trainer, _sps(_get(figures, "peers", "python_loop"))),
        "train_over_python_loop_pure_env": _div(
            trainer, _sps(_get(figures, "peers", "python_loop_pure_env"))),
        "sweep_2core_over_1core": _div(best and best["env_steps_per_second"],
                                       _sps(_get(figures, "sweep", "one_seed_one_core"))),
        "env_vmapped_over_gym": _div(max(vmapped) if vmapped else None,
                                     _sps(_get(figures, "env", "gym"))),
        # not a target: the cores this run really had (2.0 on an idle 2-core machine)
        "cpu_share_of_sweep_cores": _get(figures, "sweep", "capacity", "speedup"),
    }


def targets_met(ratios: dict) -> dict[str, bool | None]:
    return {k: None if ratios.get(k) is None else bool(ratios[k] >= t)
            for k, t in TARGETS.items()}


# -------------------------------------------------------------------------------- the run


def run_bench(cfg: BenchConfig, parts=PARTS, sb3: bool | None = None, log=print) -> dict:
    """Every measurement in `parts`, one after another in this process (the SB3 peer and the
    sweep layouts in worker processes), and the ratios."""
    unknown = sorted(set(parts) - set(PARTS))
    if unknown:
        raise ValueError(f"unknown benchmark part(s) {unknown}; choose from {list(PARTS)}")
    report: dict[str, Any] = {
        "machine": machine(), "versions": package_versions(), "config": cfg.to_json(),
        "load_average_start": load_average(), "figures": {},
    }
    figures = report["figures"]
    t0 = time.perf_counter()
    if "env" in parts:
        log("env stepping")
        figures["env"] = bench_env(cfg, log)
    if "ceiling" in parts:
        log("update ceiling")
        figures["ceiling"] = bench_ceiling(cfg)
        log(f"  bare update: {figures['ceiling']['updates_per_second']:,.0f} updates/s "
            f"(compile {figures['ceiling']['compile_seconds']:.1f} s)")
    if "trainer" in parts:
        log("GDQN trainer, one seed")
        figures["trainer"] = bench_trainer(cfg)
        log(f"  trainer: {figures['trainer']['env_steps_per_second']:,.0f} env steps/s "
            f"(compile {figures['trainer']['compile_seconds']:.1f} s)")
        if cfg.extras:  # not in the ratios: what a batch of one costs over jit alone
            figures["trainer_no_vmap"] = bench_trainer(cfg, vmapped=False)
            log(f"  trainer, jit(run_chunk) without vmap: "
                f"{figures['trainer_no_vmap']['env_steps_per_second']:,.0f} env steps/s")
    if "peers" in parts:
        log("peers")
        figures["peers"] = bench_peers(cfg, sb3, log)
    if "sweep" in parts:
        log("sweep scaling")
        figures["sweep"] = bench_sweep(cfg, log)
    report["load_average_end"] = load_average()
    report["total_seconds"] = time.perf_counter() - t0
    report["ratios"] = compute_ratios(figures)
    report["targets"] = TARGETS
    report["targets_met"] = targets_met(report["ratios"])
    return report


def summary(report: dict) -> str:
    m = report["machine"]
    lines = [f"machine: {m['cpu']} ({m['usable_cores']} usable cores, {m['backend']}); "
             f"load average {report['load_average_start']} -> {report['load_average_end']}",
             f"{'ratio':>32} {'value':>10} {'target':>8}"]
    for k, v in report["ratios"].items():
        t = TARGETS.get(k)
        value = "n/a" if v is None else f"{v:,.2f}"
        lines.append(f"{k:>32} {value:>10} {'' if t is None else f'>= {t:g}':>8}")
    return "\n".join(lines)


def _worker_main(job: dict) -> int:
    cfg = BenchConfig.from_json(job["cfg"])
    emit = lambda r: print(_RESULT + json.dumps(r), flush=True)
    if job["kind"] == "sb3":
        for threads in job["threads"]:
            emit(run_sb3(cfg, int(threads)))
    elif job["kind"] == "sweep":
        _worker_sweep(cfg, job["seeds"], int(job["devices"]), bool(job["sync"]), emit)
    elif job["kind"] == "spin":
        _worker_spin(cfg, int(job["iterations"]), emit)
    else:
        raise ValueError(f"unknown worker kind {job['kind']!r}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="gdqn-jax bench", description=__doc__.split("\n")[0])
    p.add_argument("--out", default=None, metavar="FILE.json", help="write the report here")
    p.add_argument("--quick", action="store_true", help="shorter timings, fewer sweep layouts")
    p.add_argument("--only", default=",".join(PARTS),
                   help=f"comma list of parts to run (default all: {','.join(PARTS)})")
    p.add_argument("--sweep-cores", type=int, default=None,
                   help="cores for the sweep layouts (default 2, or fewer if fewer are usable)")
    p.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.worker is not None:
        return _worker_main(json.loads(args.worker))
    parts = tuple(p.strip() for p in args.only.split(",") if p.strip())
    overrides = dict(QUICK) if args.quick else {}
    if args.sweep_cores is not None:
        if args.sweep_cores < 1:
            raise ValueError(f"--sweep-cores {args.sweep_cores}: must be at least 1")
        overrides["sweep_cores"] = args.sweep_cores
    cfg = BenchConfig(**overrides)
    report = run_bench(cfg, parts)
    report["command"] = "gdqn-jax bench " + " ".join(sys.argv[1:] if argv is None else argv)
    print(summary(report))
    if report["figures"].get("peers", {}).get("sb3", {}).get("status") == "not installed":
        print(f"SB3 DQN was not measured: {INSTALL_HINT}")
    if args.out:
        from gdqn_jax.io import write_json

        write_json(args.out, report)
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
