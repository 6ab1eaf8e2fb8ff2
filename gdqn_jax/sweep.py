"""Sweeps past one machine: each process of JAX's multi-process runtime owns a slice of the
seeds x hyper-parameter batch, trains it (sharded over its local devices) and writes its own run
folder; `merge` joins the folders into one metrics.csv.

    gdqn-jax sweep --num-processes 2 --process-id 0 --coordinator host:1234 [train flags]
    gdqn-jax sweep --merge DIR

Process i owns elements i, i + n, i + 2n, ... of the (points x seeds) batch, so every process
gets a share of every point. The flags may also come from the environment: GDQN_NUM_PROCESSES,
GDQN_PROCESS_ID, GDQN_COORDINATOR.
"""

from __future__ import annotations

import os
from pathlib import Path

import jax

from gdqn_jax import runs
from gdqn_jax.runner import RunSpec, metric_columns


def part_dir(out: Path | str, index: int, count: int) -> Path:
    return Path(out) / f"part-{index}-of-{count}"


# The parts share no collective, but the runtime holds every process at exit until all have
# finished. At JAX's default (300 s) a part that ends sooner than the slowest by more than that
# fails the shutdown barrier, and the runtime then kills every process, the unfinished ones
# too. A part may finish hours before another (unequal shares, slower hosts), so it waits.
SHUTDOWN_TIMEOUT_S = 7 * 24 * 3600


def distributed_init(coordinator: str | None, num_processes: int, process_id: int) -> None:
    """jax.distributed.initialize for a multi-process sweep (a no-op for one process)."""
    if num_processes <= 1:
        return
    if not coordinator:
        raise ValueError("--coordinator host:port is required with --num-processes > 1")
    if not 0 <= process_id < num_processes:
        raise ValueError(f"--process-id {process_id}: must lie in [0, {num_processes})")
    jax.distributed.initialize(coordinator_address=coordinator, num_processes=num_processes,
                               process_id=process_id,
                               shutdown_timeout_seconds=SHUTDOWN_TIMEOUT_S)


def process_from_env(num_processes: int | None, process_id: int | None,
                     coordinator: str | None) -> tuple[int, int, str | None]:
    env = os.environ
    n = num_processes if num_processes is not None else int(env.get("GDQN_NUM_PROCESSES", 1))
    i = process_id if process_id is not None else int(env.get("GDQN_PROCESS_ID", 0))
    c = coordinator or env.get("GDQN_COORDINATOR")
    return n, i, c


def merge(out: Path | str) -> list[dict]:
    """Join every part's metrics.csv into out/metrics.csv, ordered like a single-process run."""
    out = Path(out)
    parts = sorted(out.glob("part-*-of-*"))
    if not parts:
        raise runs.RunFolderError(f"{out}: no part-*-of-* folders to merge")
    specs = [RunSpec.from_json(runs.read_json(p / "config.json")) for p in parts]
    counts = {s.part_count for s in specs}
    if len(counts) != 1 or len(specs) != counts.pop():
        raise runs.RunFolderError(f"{out}: incomplete sweep, found {[p.name for p in parts]}")
    order = {(p, s): k for k, (p, s) in enumerate(specs[0].full_batch)}
    rows = [r for p in parts for r in runs.read_csv(p / "metrics.csv")]
    rows.sort(key=lambda r: (int(r["env_steps"]), order[(int(r["point"]), int(r["seed"]))]))
    runs.write_csv(out / "metrics.csv", rows, metric_columns(specs[0].config))
    cfg = specs[0].to_json()
    cfg.update(part_index=0, part_count=1)
    runs.write_json(out / "config.json", {**cfg, "merged_from": [p.name for p in parts]})
    return rows
