"""Speed benchmarks, measured side by side in one run on this machine.

    gdqn-jax bench --out results/bench.json [--quick] [--set NAME=VALUE ...]
                   [--only env,ceiling,trainer,tables,peers,sweep]

1. env (env.py): env steps/s of the pure env under jit(vmap) in a lax.scan at 1 ... 65,536
   layouts, and of the Gymnasium face one step at a time.
2. ceiling (ceiling.py): gradient updates/s of the bare double-DQN update alone (the paper's
   network, batch 64, RMSProp) in a lax.scan, on minibatches drawn with the trainer's own
   O(batch) sampling: the limit the full trainer can approach.
3. trainer (trainer.py): env steps/s of the full GDQN trainer for one seed (one update per env
   step), run as the CLI runs it (jit(run_chunk): the runner does not vmap a batch of one).
4. tables (trainer.py): env steps/s and updates/s of the trainer for one seed stepping N = 1, 4,
   16, 32, 64, 256 tables per scan step, one update per scan step.
5. peers (peers.py), same network, batch, buffer and update ratio: Stable-Baselines3 DQN
   (PyTorch, CPU) on the Gymnasium face, and the loop most users write (a Python loop over the
   Gymnasium env calling one jitted update per step, CleanRL style).
6. sweep (sweep.py): total env steps/s of many seeds on `sweep_cores` cores as one vmapped
   program, sharded over forced host devices (shard_map), one pinned process per core, and the
   default path of `--num-seeds S`; against one seed on one core.

The one-seed figures (ceiling, trainer, tables) run in worker processes (workers.py) laid out
before jax starts: the default path, gdqn_jax.threads' choice as `gdqn-jax train` applies it,
and beside it the process pinned to one core (figures.pinned) and, with extras, XLA's own
threading (figures.xla_threads). The ceiling and the trainer of one threading share a process,
so `train_over_ceiling` compares like with like.

Compile time (lower + compile) is reported apart from run time; each run figure is the best of
`repeats` timed calls after a warm-up call. The JSON holds the CPU model, core count, load
average and package versions, the figures, and a `ratios` object computed from those figures
by `compute_ratios` (report.py). A benchmark, never a test: nothing here asserts on wall time.
"""

from __future__ import annotations

from gdqn_jax.bench.ceiling import bench_ceiling, make_update, random_transitions
from gdqn_jax.bench.common import (
    INSTALL_HINT,
    PACKAGES,
    PARTS,
    QUICK,
    TARGETS,
    THREADINGS,
    BenchConfig,
    compile_aot,
    cpu_model,
    load_average,
    machine,
    package_versions,
    timed_calls,
    train_config,
    usable_cores,
)
from gdqn_jax.bench.env import bench_env, bench_env_vmapped, bench_gym, env_steps_for
from gdqn_jax.bench.peers import bench_peers, bench_python_loop, bench_sb3, run_sb3, sb3_available
from gdqn_jax.bench.report import compute_ratios, summary, targets_met
from gdqn_jax.bench.run import build_parser, check_parts, main, parse_settings, run_bench
from gdqn_jax.bench.sweep import bench_capacity, bench_sweep, best_sweep_layout, sweep_chunk
from gdqn_jax.bench.trainer import (
    bench_tables,
    bench_tables_one,
    bench_trainer,
    make_batched,
    run_single,
    tables_buffer,
    tables_row,
    tables_scan_steps,
)
from gdqn_jax.bench.workers import combine_processes, run_pinned_processes, run_worker

__all__ = [
    "INSTALL_HINT", "PACKAGES", "PARTS", "QUICK", "TARGETS", "THREADINGS", "BenchConfig",
    "bench_capacity", "bench_ceiling", "bench_env", "bench_env_vmapped", "bench_gym",
    "bench_peers", "bench_python_loop", "bench_sb3", "bench_sweep", "bench_tables",
    "bench_tables_one", "bench_trainer", "best_sweep_layout", "build_parser", "check_parts",
    "combine_processes", "compile_aot", "compute_ratios", "cpu_model", "env_steps_for",
    "load_average", "machine", "main", "make_batched", "make_update", "package_versions",
    "parse_settings", "random_transitions", "run_bench", "run_pinned_processes", "run_sb3",
    "run_single", "run_worker", "sb3_available", "summary", "sweep_chunk", "tables_buffer",
    "tables_row", "tables_scan_steps", "targets_met", "timed_calls", "train_config",
    "usable_cores",
]
