"""Threading chosen for the user, before JAX's CPU backend starts.

XLA on the CPU spreads the trainer's tiny matmuls over every core, which costs more than it
gives: one seed runs faster restricted to one core (`gdqn-jax bench` times both). So, unless
told otherwise, a run is laid out on the cores it may use:

- a batch (points x seeds) that the core count divides: one forced host device per core, and the
  runner shards the batch over them (`runner.batch_sharding`), so every core works;
- any other batch: the process is restricted to one core (as `taskset` would), the idlest of the
  cores it may use over a short look at /proc/stat (`idlest_core`), so that a run does not share
  a core with a job already busy there while another sits idle; where /proc/stat cannot be read
  or parsed, the core is chosen by the process id instead.

`GDQN_THREADS=xla` leaves XLA's own threading alone; an XLA_FLAGS that already forces a host
device count, or a process already restricted to one core, is left as it is. Nothing here
changes a run's numbers beyond what the batch layout does (see docs/training.md, Reproducibility).
"""

from __future__ import annotations

import os
import time

# How long configure() watches the cores before it picks one (seconds). /proc/stat counts in
# USER_HZ ticks (100 per second on Linux), so this gives each core about 15 ticks.
SAMPLE_INTERVAL_S = 0.15


def _backend_started() -> bool:
    try:
        from jax._src import xla_bridge
    except ImportError:  # pragma: no cover - jax is a dependency
        return False
    return bool(getattr(xla_bridge, "_backends", {}))


def plan(batch: int, cores: list[int], pid: int, idlest: int | None = None) -> dict:
    """The layout for a batch of `batch` runs on `cores`: {"devices": n} or {"pin": core} or {}.
    A pinned run takes `idlest` when it is one of `cores`, else the core the process id picks.
    A pure function of its arguments (the tests call it)."""
    if batch < 1 or len(cores) < 2:
        return {}
    if batch % len(cores) == 0:
        return {"devices": len(cores)}
    if idlest is not None and idlest in cores:
        return {"pin": idlest}
    return {"pin": sorted(cores)[pid % len(cores)]}


def _per_core_ticks(text: str) -> dict[int, tuple[int, int]] | None:
    """{core: (busy, total)} ticks from the `cpuN` lines of a /proc/stat text, or None if a
    `cpuN` line is malformed or there is none. total is user+nice+system+idle+iowait+irq+
    softirq+steal (guest time is already inside user and nice); busy is total - idle - iowait."""
    out: dict[int, tuple[int, int]] = {}
    for line in text.splitlines():
        fields = line.split()
        if not fields or not fields[0].startswith("cpu") or fields[0] == "cpu":
            continue
        core = fields[0][3:]
        if not core.isdigit() or len(fields) < 5:
            return None
        try:
            ticks = [int(f) for f in fields[1:9]]
        except ValueError:
            return None
        if any(t < 0 for t in ticks):
            return None
        ticks += [0] * (8 - len(ticks))
        total = sum(ticks)
        out[int(core)] = (total - ticks[3] - ticks[4], total)
    return out or None


def busy_fractions(before: str, after: str) -> dict[int, float] | None:
    """Each core's busy fraction between two /proc/stat snapshots (texts), or None if either is
    malformed. A core absent from either snapshot, or with no ticks between them, is left out."""
    a, b = _per_core_ticks(before), _per_core_ticks(after)
    if a is None or b is None:
        return None
    out = {}
    for core in sorted(a.keys() & b.keys()):
        busy = b[core][0] - a[core][0]
        total = b[core][1] - a[core][1]
        if total > 0:
            out[core] = min(max(busy / total, 0.0), 1.0)
    return out


def idlest_core(before: str, after: str, cores) -> int | None:
    """The least busy of `cores` between two /proc/stat snapshots (texts), ties to the lowest
    core number; None (the caller falls back) if a snapshot is malformed or one of `cores` was
    not measured. A pure function of its arguments (the tests call it)."""
    return _idlest(busy_fractions(before, after), cores)


def _idlest(busy: dict[int, float] | None, cores) -> int | None:
    cores = sorted(cores)
    if busy is None or not cores or any(c not in busy for c in cores):
        return None
    return min(cores, key=lambda c: busy[c])  # min keeps the first (lowest) of equals


def _read_proc_stat() -> str | None:
    try:
        with open("/proc/stat") as f:
            return f.read()
    except OSError:
        return None


def _measure_idlest(cores: list[int], interval: float = SAMPLE_INTERVAL_S
                    ) -> tuple[int, float] | None:
    """(core, busy fraction) of the idlest of `cores` over `interval` seconds, or None."""
    before = _read_proc_stat()
    if before is None:
        return None
    time.sleep(interval)
    after = _read_proc_stat()
    if after is None:
        return None
    busy = busy_fractions(before, after)
    core = _idlest(busy, cores)
    return None if core is None else (core, busy[core])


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
        measured = _measure_idlest(cores)
        if measured is None:
            note = "by process id: no per-core load from /proc/stat"
        else:
            layout = plan(batch, cores, os.getpid(), idlest=measured[0])
            note = f"the idlest: {measured[1]:.0%} busy"
        os.sched_setaffinity(0, {layout["pin"]})
        return f"pinned to core {layout['pin']} ({note})"
    return "unchanged (one core)"
