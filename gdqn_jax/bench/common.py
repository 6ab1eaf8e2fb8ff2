"""The benchmark's settings, the machine's description and the timing helpers every part uses."""

from __future__ import annotations

import dataclasses
import importlib.metadata
import os
import platform
import time
from pathlib import Path

import jax
import numpy as np

import gdqn_jax
from gdqn_jax.agents import gdqn
from gdqn_jax.runner import package_versions as core_versions

PARTS = ("env", "ceiling", "trainer", "tables", "peers", "sweep")
TARGETS = {  # the speed each ratio should reach on a 2-core CPU
    "train_over_ceiling": 0.9,
    "train_over_sb3": 12.0,
    "train_over_python_loop": 2.5,
    "tables32_over_train1": 20.0,
    "tables32_over_sb3": 200.0,
    "sweep_2core_over_1core": 1.8,
    "env_vmapped_over_gym": 1000.0,
}
PACKAGES = ("jax", "jaxlib", "flax", "optax", "chex", "gymnasium", "numpy", "torch",
            "stable-baselines3")
INSTALL_HINT = "pip install -e .[bench]"
THREADINGS = ("default", "pinned", "xla")  # how a single-seed worker process is laid out


@dataclasses.dataclass(frozen=True)
class BenchConfig:
    """Sizes of every measurement. The defaults are the paper's network and batch."""

    hidden: tuple[int, ...] = (100, 100, 40)
    batch_size: int = 64
    buffer_size: int = 200_000
    preset: str = "paper"
    task: str = "strike"  # the env part's task (env.tasks): strike, moving, randomized
    repeats: int = 3
    env_batches: tuple[int, ...] = (1, 64, 1_024, 16_384, 65_536)
    env_step_budget: int = 2_000_000  # env steps per timed call; steps = budget / layouts
    env_max_steps: int = 2_000
    env_min_steps: int = 20
    gym_steps: int = 2_000
    update_steps: int = 3_000  # updates per timed call of the ceiling
    train_steps: int = 3_000  # env steps per timed call (one chunk) of the trainer
    learning_starts: int = 1_000  # the trainer's; the peers use peer_learning_starts
    # tables: one seed stepping N tables per scan step, one update per scan step
    tables_envs: tuple[int, ...] = (1, 4, 16, 32, 64, 256)
    # env steps per timed call, scan steps = this / N clipped to [min, max] (and past
    # learning_starts within the warm-up call); the update dominates a scan step, so a call
    # takes about as long at every N
    tables_env_step_budget: int = 2_000_000
    tables_max_scan_steps: int = 8_000
    tables_min_scan_steps: int = 2_000
    peer_learning_starts: int = 100
    peer_warmup: int = 300  # env steps before the timed window (past learning_starts)
    peer_steps: int = 1_500
    target_period: int = 1_000  # the peers' fixed target period (updates)
    sweep_seeds: tuple[int, ...] = (1, 2, 4, 8, 16, 32)
    sweep_seed_steps: int = 3_000  # seed-steps per timed call; chunk = this / seeds
    sweep_min_chunk: int = 100
    process_seeds: tuple[int, ...] = (1, 4)  # seeds per pinned process
    default_seeds: tuple[int, ...] = (2, 8)  # --num-seeds S with no flags, as a user runs it
    sweep_cores: int = 2
    worker_timeout: float = 900.0
    pinned: bool = True  # also the ceiling and the trainer in a process pinned to one core
    # also the trainer without vmap, both under XLA's own threading, and the Python loop over
    # the pure env
    extras: bool = True

    def to_json(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v
                for k, v in dataclasses.asdict(self).items()}

    @staticmethod
    def from_json(obj: dict) -> BenchConfig:
        fields = {f.name for f in dataclasses.fields(BenchConfig)}
        return BenchConfig(**{k: tuple(v) if isinstance(v, list) else v
                              for k, v in obj.items() if k in fields})

    def validate(self) -> BenchConfig:
        """ValueError naming the first bad setting."""
        def need(cond, name, what):
            if not cond:
                raise ValueError(f"bench setting {name} = {getattr(self, name)!r}: {what}")

        for name in ("batch_size", "buffer_size", "repeats", "env_step_budget", "env_max_steps",
                     "env_min_steps", "gym_steps", "update_steps", "train_steps",
                     "learning_starts", "tables_env_step_budget", "tables_max_scan_steps",
                     "tables_min_scan_steps", "peer_learning_starts", "peer_steps",
                     "target_period", "sweep_seed_steps", "sweep_min_chunk", "sweep_cores"):
            v = getattr(self, name)
            need(isinstance(v, int) and not isinstance(v, bool) and v > 0, name,
                 "must be a positive integer")
        for name in ("hidden", "env_batches", "tables_envs", "sweep_seeds", "process_seeds",
                     "default_seeds"):
            v = getattr(self, name)
            need(len(v) > 0 and all(isinstance(x, int) and x > 0 for x in v), name,
                 "must be a non-empty list of positive integers")
        need(self.batch_size <= self.buffer_size, "batch_size", "larger than the buffer")
        need(self.learning_starts >= self.batch_size, "learning_starts",
             f"must be >= batch_size ({self.batch_size})")
        need(self.buffer_size // max(self.tables_envs) * max(self.tables_envs)
             >= self.batch_size, "tables_envs",
             "the largest N leaves a buffer (rounded down to a multiple of N) under the batch")
        need(self.env_min_steps <= self.env_max_steps, "env_min_steps",
             f"must be <= env_max_steps ({self.env_max_steps})")
        need(self.tables_min_scan_steps <= self.tables_max_scan_steps, "tables_min_scan_steps",
             f"must be <= tables_max_scan_steps ({self.tables_max_scan_steps})")
        need(self.preset in ("paper", "si"), "preset", "choose 'paper' or 'si'")
        need(self.task in ("strike", "moving", "randomized"), "task",
             "choose 'strike', 'moving' or 'randomized'")
        need(self.worker_timeout > 0, "worker_timeout", "must be positive")
        return self


QUICK = dict(
    repeats=2, env_step_budget=500_000, env_max_steps=1_000, gym_steps=1_000,
    update_steps=1_500, train_steps=1_500, tables_env_step_budget=400_000,
    tables_max_scan_steps=2_000, tables_min_scan_steps=1_000,
    peer_steps=600, peer_warmup=200,
    sweep_seeds=(1, 2, 8), sweep_seed_steps=2_000, process_seeds=(1,), default_seeds=(2,),
)


def train_config(cfg: BenchConfig, chunk_steps: int, learning_starts: int | None = None,
                 num_envs: int = 1, buffer_size: int | None = None):
    """The trainer's static config for a benchmark chunk of `chunk_steps` env steps."""
    return gdqn.TrainConfig.from_settings(
        algo="gdqn", preset=cfg.preset, total_steps=chunk_steps * 1_000, chunk_steps=chunk_steps,
        buffer_size=cfg.buffer_size if buffer_size is None else buffer_size,
        batch_size=cfg.batch_size, hidden=tuple(cfg.hidden),
        learning_starts=cfg.learning_starts if learning_starts is None else learning_starts,
        num_envs=num_envs, num_eval_layouts=8,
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


def clock_now():
    return time.perf_counter(), time.process_time()


def elapsed_since(start) -> tuple[float, float]:
    wall, cpu = clock_now()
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
        start = clock_now()
        state = jax.block_until_ready(call(state))
        wall, cpu = elapsed_since(start)
        walls.append(wall)
        cpus.append(cpu)
    best = int(np.argmin(walls))
    return state, walls[best], cpus[best], walls


def best_seconds(fn, *args, repeats: int = 3) -> float:
    """The best wall seconds of `fn(*args)` (waited on) over `repeats` calls, after one call to
    warm up (and compile). For functions whose result is not fed back; see `timed_calls`."""
    jax.block_until_ready(fn(*args))
    walls = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn(*args))
        walls.append(time.perf_counter() - start)
    return min(walls)


def rate_of(n: float, seconds: float) -> float | None:
    return n / seconds if seconds and seconds > 0 else None


def is_ok(r) -> bool:
    return isinstance(r, dict) and r.get("status", "ok") == "ok" and bool(
        r.get("env_steps_per_second"))


def fmt_rate(r, key: str = "env_steps_per_second", unit: str = "env steps/s") -> str:
    """One figure for the log: the rate, or the failure and the tail of its error."""
    if isinstance(r, dict) and r.get("status", "ok") == "ok" and r.get(key):
        extra = f" (compile {r['compile_seconds']:.1f} s)" if "compile_seconds" in r else ""
        return f"{r[key]:,.0f} {unit}{extra}"
    r = r if isinstance(r, dict) else {}
    return f"{r.get('status', 'missing')}: {str(r.get('message', r.get('error', '')))[-300:]}"
