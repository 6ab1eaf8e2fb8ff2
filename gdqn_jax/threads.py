"""Threading chosen for the user, before JAX's CPU backend starts.

XLA on the CPU spreads the trainer's tiny matmuls over every core, which costs more than it
gives: one seed runs about 1.8x faster restricted to one core (`make bench`). So, unless told
otherwise, a run is laid out on the cores it may use:

- a batch (points x seeds) that the core count divides: one forced host device per core, and the
  runner shards the batch over them (`runner.batch_sharding`), so every core works;
- any other batch: the process is restricted to one core (as `taskset` would), chosen by the
  process id so that two runs started side by side tend to land on different cores.

`GDQN_THREADS=xla` leaves XLA's own threading alone; an XLA_FLAGS that already forces a host
device count, or a process already restricted to one core, is left as it is. Nothing here
changes a run's numbers beyond what the batch layout does (see README, Reproducibility).
"""

from __future__ import annotations

import os


def _backend_started() -> bool:
    try:
        from jax._src import xla_bridge
    except ImportError:  # pragma: no cover - jax is a dependency
        return False
    return bool(getattr(xla_bridge, "_backends", {}))


def plan(batch: int, cores: list[int], pid: int) -> dict:
    """The layout for a batch of `batch` runs on `cores`: {"devices": n} or {"pin": core} or {}.
    A pure function of its arguments (the tests call it)."""
    if batch < 1 or len(cores) < 2:
        return {}
    if batch % len(cores) == 0:
        return {"devices": len(cores)}
    return {"pin": sorted(cores)[pid % len(cores)]}


def configure(batch: int) -> str:
    """Apply `plan` to this process if JAX's backend has not started; returns what was done."""
    if os.environ.get("GDQN_THREADS", "").lower() == "xla":
        return "left to XLA (GDQN_THREADS=xla)"
    if not hasattr(os, "sched_getaffinity") or _backend_started():
        return "unchanged"
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" in flags:
        return "unchanged (XLA_FLAGS sets the host device count)"
    cores = sorted(os.sched_getaffinity(0))
    layout = plan(batch, cores, os.getpid())
    if "devices" in layout:
        n = layout["devices"]
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n}".strip()
        return f"{n} host devices, one per core"
    if "pin" in layout:
        os.sched_setaffinity(0, {layout["pin"]})
        return f"pinned to core {layout['pin']}"
    return "unchanged (one core)"
