"""3. trainer: env steps/s of the full GDQN trainer for one seed (one update per env step), run
as the CLI runs it: jit(run_chunk) for a batch of one (the runner skips the vmap there), and
jit(vmap(run_chunk)) for more.

The one-seed measurements (the ceiling, the trainer, the tables) run in worker processes laid
out before jax starts, so that each is measured under a stated threading:

- "default": what a user gets, gdqn_jax.threads' choice for a batch of one (as the CLI applies);
- "pinned": the process restricted to the first usable core;
- "xla": XLA's own threading over every usable core (GDQN_THREADS=xla).

The ceiling and the trainer of one threading run in the same process, so `train_over_ceiling`
compares like with like."""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import NamedSharding
from jax.sharding import PartitionSpec as P

import gdqn_jax
from gdqn_jax.agents.registry import algo_module, make_train
from gdqn_jax.bench.ceiling import bench_ceiling
from gdqn_jax.bench.common import (
    THREADINGS,
    BenchConfig,
    compile_aot,
    rate_of,
    timed_calls,
    train_config,
    usable_cores,
)
from gdqn_jax.bench.workers import run_worker
from gdqn_jax.runner import batch_sharding

SINGLE_KINDS = ("ceiling", "trainer", "trainer_vmap", "tables")


def runner_vmaps(seeds: int, devices: int = 1) -> bool:
    """Whether the runner vmaps a batch of `seeds` on `devices`: not a batch of one."""
    return seeds > 1 or devices > 1


def make_batched(cfg: BenchConfig, seeds: int, chunk_steps: int, devices: int = 1,
                 vmapped: bool | None = None, num_envs: int = 1, buffer_size: int | None = None,
                 runner_layout: bool = False):
    """(jitted run_chunk over a batch of `seeds`, initial state, hparams) as the CLI runs it:
    jit(vmap(run_chunk)), or with devices > 1 the same vmapped chunk under shard_map, each device
    running seeds / devices of the batch. vmapped=None: as the runner, which runs a batch of one
    as jit(run_chunk) alone (vmapped=False); vmapped=True vmaps a batch of one all the same.
    runner_layout: the batch placed as the runner places it (`runner.batch_sharding` over this
    process's devices, whole where they do not divide it)."""
    tc = train_config(cfg, chunk_steps, num_envs=num_envs, buffer_size=buffer_size)
    env, env_params = gdqn_jax.make(preset=cfg.preset)
    algo = algo_module(tc.algo)
    trainer = make_train(tc, env, env_params)
    hp_one = algo.make_hparams(tc.algo)
    hp = jax.tree.map(lambda x: jnp.stack([x] * seeds), hp_one)
    keys = jnp.stack([jax.random.key(s) for s in range(seeds)])
    if vmapped is None:
        vmapped = runner_vmaps(seeds, devices)
    if not vmapped:
        if seeds != 1 or devices != 1:
            raise ValueError("vmapped=False runs one seed on one device")
        ts = jax.jit(trainer.init)(keys[0], hp_one)
        return jax.jit(trainer.run_chunk, donate_argnums=0), ts, hp_one
    run_chunk = jax.vmap(trainer.run_chunk)
    init = jax.vmap(trainer.init)
    if devices > 1:
        if seeds % devices:
            raise ValueError(f"seeds = {seeds} is not a multiple of devices = {devices}")
        mesh = jax.make_mesh((devices,), ("batch",), devices=jax.devices()[:devices])
        # Each device runs its share of the batch alone (no collectives), so the varying-axes
        # check has nothing to guard; with it on, this JAX refuses the batching of the
        # trainer's lax.cond (the learning gate) inside the shard.
        run_chunk = jax.shard_map(run_chunk, mesh=mesh, in_specs=P("batch"),
                                  out_specs=P("batch"), check_vma=False)
        init = jax.shard_map(init, mesh=mesh, in_specs=P("batch"), out_specs=P("batch"),
                             check_vma=False)
        sharding = NamedSharding(mesh, P("batch"))
        hp, keys = jax.device_put((hp, keys), sharding)
    elif runner_layout:
        sharding = batch_sharding(seeds)
        if sharding is not None:
            hp, keys = jax.device_put((hp, keys), sharding)
            # every leaf of the state on the batch sharding, as the chunk's output comes back
            # (init's outputs may come back replicated, and a compiled chunk takes one layout)
            ts = jax.device_put(jax.jit(init)(keys, hp), sharding)
            return jax.jit(run_chunk, donate_argnums=0), ts, hp
    ts = jax.jit(init)(keys, hp)
    return jax.jit(run_chunk, donate_argnums=0), ts, hp


def _first(x) -> int:
    return int(np.asarray(jax.device_get(x)).reshape(-1)[0])


def bench_trainer(cfg: BenchConfig, seeds: int = 1, chunk_steps: int | None = None,
                  devices: int = 1, vmapped: bool | None = None) -> dict:
    chunk = cfg.train_steps if chunk_steps is None else chunk_steps
    if vmapped is None:
        vmapped = runner_vmaps(seeds, devices)
    fn, ts, hp = make_batched(cfg, seeds, chunk, devices, vmapped)
    compiled, compile_s = compile_aot(fn, ts, hp)
    ts, wall, cpu, walls = timed_calls(lambda s: compiled(s, hp)[0], ts, cfg.repeats)
    return {"seeds": seeds, "devices": devices, "vmapped": vmapped, "chunk_steps": chunk,
            "compile_seconds": compile_s, "seconds": wall, "cpu_seconds": cpu,
            "all_seconds": walls, "env_steps_after": _first(ts.env_steps),
            "env_steps_per_second": rate_of(seeds * chunk, wall),
            "env_steps_per_cpu_second": rate_of(seeds * chunk, cpu)}


# ------------------------------------------------------------------------------ tables


def tables_scan_steps(cfg: BenchConfig, num_envs: int) -> int:
    """Scan steps per timed call at N tables: one budget of env steps, clipped, and at least
    enough that the warm-up call passes learning_starts (so every timed scan step updates)."""
    steps = int(np.clip(cfg.tables_env_step_budget // num_envs, cfg.tables_min_scan_steps,
                        cfg.tables_max_scan_steps))
    return max(steps, -(-cfg.learning_starts // num_envs))


def tables_buffer(cfg: BenchConfig, num_envs: int) -> int:
    """The buffer rounded down to a multiple of N, so each table keeps its slots."""
    return cfg.buffer_size // num_envs * num_envs


def bench_tables_one(cfg: BenchConfig, num_envs: int) -> dict:
    """One seed stepping `num_envs` tables per scan step, one update per scan step, as the CLI
    runs it (jit(run_chunk): a batch of one is not vmapped)."""
    scan = tables_scan_steps(cfg, num_envs)
    chunk, buf = scan * num_envs, tables_buffer(cfg, num_envs)
    fn, ts, hp = make_batched(cfg, 1, chunk, num_envs=num_envs, buffer_size=buf)
    compiled, compile_s = compile_aot(fn, ts, hp)
    ts, wall, cpu, walls = timed_calls(lambda s: compiled(s, hp)[0], ts, cfg.repeats)
    return {"num_envs": num_envs, "updates_per_step": 1, "scan_steps": scan,
            "chunk_steps": chunk, "buffer_size": buf, "compile_seconds": compile_s,
            "seconds": wall, "cpu_seconds": cpu, "all_seconds": walls,
            "env_steps_after": _first(ts.env_steps), "updates_after": _first(ts.updates),
            "env_steps_per_second": rate_of(chunk, wall),
            # past learning_starts, so every scan step of a timed call is one update
            "updates_per_second": rate_of(scan, wall),
            "env_steps_per_cpu_second": rate_of(chunk, cpu)}


def bench_tables(cfg: BenchConfig, log=None) -> dict:
    rows = []
    for n in cfg.tables_envs:
        rows.append(bench_tables_one(cfg, n))
        if log is not None:
            log(f"  {n} tables: {fmt_tables(rows[-1])}")
    return {"seeds": 1, "updates_per_step": 1, "rows": rows}


def fmt_tables(r) -> str:
    if r.get("status", "ok") != "ok":
        return f"{r.get('status')}: {str(r.get('error', ''))[-300:]}"
    return (f"{r['env_steps_per_second']:,.0f} env steps/s, {r['updates_per_second']:,.0f} "
            f"updates/s (compile {r['compile_seconds']:.1f} s)")


def tables_row(tables: dict | None, num_envs: int) -> dict | None:
    """The row of `num_envs` tables, None if missing."""
    for r in (tables or {}).get("rows", []) if isinstance(tables, dict) else []:
        if r.get("num_envs") == num_envs:
            return r
    return None


# --------------------------------------------------------------------- one-seed workers


def worker_single(cfg: BenchConfig, kinds, emit, note: dict) -> None:
    """The one-seed measurements `kinds` in turn in this process, each emitted with the
    process's threading."""
    for kind in kinds:
        if kind == "ceiling":
            r = bench_ceiling(cfg)
        elif kind == "trainer":
            r = bench_trainer(cfg)
        elif kind == "trainer_vmap":
            r = bench_trainer(cfg, vmapped=True)
        elif kind == "tables":
            r = bench_tables(cfg)
        else:
            raise ValueError(f"unknown one-seed measurement {kind!r}")
        emit({**r, **note, "xla_flags": os.environ.get("XLA_FLAGS", ""),
              "affinity": usable_cores(), "host_devices": len(jax.devices())})


def run_single(cfg: BenchConfig, threading: str, kinds) -> dict[str, dict]:
    """The one-seed measurements `kinds`, in one worker process laid out by `threading`."""
    if threading not in THREADINGS:
        raise ValueError(f"threading {threading!r}: choose from {list(THREADINGS)}")
    cores = usable_cores()[:1] if threading == "pinned" else None
    # on the backend this process has (a GPU where there is one), unlike the CPU layouts
    job = {"kind": "single", "cfg": cfg.to_json(), "kinds": list(kinds),
           "threading": threading, "batch": 1, "cpu": jax.default_backend() == "cpu"}
    rs = run_worker(job, cfg, cores, expect=len(kinds))
    return dict(zip(kinds, rs, strict=True))
