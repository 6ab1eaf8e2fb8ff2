"""5. sweep: total env steps/s of many seeds on `sweep_cores` cores laid out as one vmapped
program, the same sharded over forced host devices (shard_map), and one process per core
(pinned with sched_setaffinity) each vmapping its share; against one seed on one core. Every
layout runs in its own pinned subprocess, so XLA_FLAGS apply before jax is imported."""

from __future__ import annotations

import sys
import time
from typing import Any

import jax
import numpy as np

from gdqn_jax.bench.common import (
    BenchConfig,
    clock_now,
    compile_aot,
    elapsed_since,
    is_ok,
    rate_of,
    usable_cores,
)
from gdqn_jax.bench.trainer import bench_trainer, make_batched
from gdqn_jax.bench.workers import READY_LINE, run_pinned_processes, run_worker


def sweep_chunk(cfg: BenchConfig, seeds: int) -> int:
    return max(cfg.sweep_min_chunk, cfg.sweep_seed_steps // seeds)


def worker_sweep(cfg: BenchConfig, seeds_list, devices: int, sync: bool, emit,
                  runner_layout: bool = False, note: dict | None = None) -> None:
    """Run the trainer for each seed count in turn and emit one result each. With `sync`, wait
    for a line on stdin before each timed call, so pinned processes time each call together.
    runner_layout: the batch placed as the runner places it (the default path's layout)."""
    for seeds in seeds_list:
        chunk = sweep_chunk(cfg, seeds)
        fn, ts, hp = make_batched(cfg, seeds, chunk, devices, runner_layout=runner_layout)
        compiled, compile_s = compile_aot(fn, ts, hp)
        ts = jax.block_until_ready(compiled(ts, hp)[0])
        walls, cpus, windows = [], [], []
        for _ in range(cfg.repeats):
            if sync:
                print(READY_LINE, flush=True)
                sys.stdin.readline()
            t_start = time.time()
            start = clock_now()
            ts = jax.block_until_ready(compiled(ts, hp)[0])
            wall, cpu = elapsed_since(start)
            windows.append([t_start, time.time()])
            walls.append(wall)
            cpus.append(cpu)
        best = int(np.argmin(walls))
        emit({"seeds": seeds, "devices": devices, "chunk_steps": chunk,
              "compile_seconds": compile_s, "seconds": walls[best], "all_seconds": walls,
              "cpu_seconds": cpus[best], "windows": windows, "call_steps": seeds * chunk,
              "env_steps_per_second": rate_of(seeds * chunk, walls[best]),
              "host_devices": len(jax.devices()), **(note or {})})


def worker_spin(cfg: BenchConfig, iterations: int, emit) -> None:
    """A fixed pure-Python loop (no threads, no jax), timed like the sweep workers' calls."""
    walls, windows = [], []
    for _ in range(cfg.repeats):
        print(READY_LINE, flush=True)
        sys.stdin.readline()
        t_start, start = time.time(), time.perf_counter()
        x = 0
        for i in range(iterations):
            x += i * i
        walls.append(time.perf_counter() - start)
        windows.append([t_start, time.time()])
    emit({"windows": windows, "call_steps": iterations, "all_seconds": walls,
          "env_steps_per_second": rate_of(iterations, min(walls))})


def bench_capacity(cfg: BenchConfig, cores: list[int], iterations: int = 15_000_000) -> dict:
    """How much of `cores` this run actually gets: a fixed loop on one core alone, then on every
    core at once. On an idle machine the speedup is the core count; other jobs lower it, and
    with it the ceiling of every multi-core sweep layout."""
    job = {"kind": "spin", "cfg": cfg.to_json(), "iterations": iterations}
    alone = run_pinned_processes(cfg, cores[:1], job, [1])[0]
    together = run_pinned_processes(cfg, cores, job, [1])[0]
    if not (is_ok(alone) and is_ok(together)):
        return {"status": "failed", "error": alone.get("error") or together.get("error")}
    return {"status": "ok", "cores": cores, "iterations": iterations,
            "one_core_rate": alone["env_steps_per_second"],
            "all_cores_rate": together["env_steps_per_second"],
            "speedup": together["env_steps_per_second"] / alone["env_steps_per_second"]}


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
        if is_ok({**out["capacity"], "env_steps_per_second": out["capacity"].get("speedup")}):
            log(f"  this run's share of the {n} cores: {out['capacity']['speedup']:.2f} cores "
                "(a fixed loop on all of them at once over one alone)")
    # the default path: what `--num-seeds S` gets with no flags (gdqn_jax.threads' layout for a
    # batch of S, the runner's sharding), one process per seed count as each is a fresh run
    out["default"] = []
    for s in cfg.default_seeds:
        d = {**job([s], 1), "threading": "default", "batch": s, "runner_layout": True}
        out["default"].extend(run_worker(d, cfg, cores))
        _log_sweep(log, f"default threading, {s} seeds "
                   f"({out['default'][-1].get('threading_applied', '?')})", out["default"][-1])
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


def best_sweep_layout(sweep: dict) -> dict | None:
    """The multi-seed layout (2 or more seeds) with the highest total env steps/s."""
    cands = []
    for r in sweep.get("vmap", []):
        if is_ok(r) and r["seeds"] >= 2:
            cands.append((f"vmap {r['seeds']} seeds", r))
    for r in sweep.get("sharded", []):
        if is_ok(r) and r["seeds"] >= 2:
            cands.append((f"shard_map {r['devices']} devices x {r['seeds'] // r['devices']} "
                          "seeds", r))
    for r in sweep.get("processes", []):
        if is_ok(r) and r["seeds"] >= 2:
            cands.append((f"{r['processes']} pinned processes x {r['seeds_per_process']} seeds",
                          r))
    for r in sweep.get("default", []):
        if is_ok(r) and r["seeds"] >= 2:
            cands.append((f"default threading x {r['seeds']} seeds", r))
    if not cands:
        return None
    name, r = max(cands, key=lambda c: c[1]["env_steps_per_second"])
    return {"layout": name, "seeds": r["seeds"], "env_steps_per_second": r["env_steps_per_second"]}
