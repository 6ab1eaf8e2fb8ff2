"""Worker processes: each measurement that needs its own threading runs in a fresh interpreter
laid out before jax starts (pinned to cores, forced host devices, or gdqn_jax.threads' choice),
and reports its results as JSON lines on stdout."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from gdqn_jax.bench.common import BenchConfig, rate_of

RESULT_PREFIX = "BENCH_RESULT "
READY_LINE = "BENCH_READY"

# Runs before jax is imported: the layout, then the worker. threading "default" applies what the
# CLI applies (gdqn_jax.threads.configure for a batch of job["batch"]); the note of what was
# done travels in the job.
_BOOTSTRAP = """\
import json, os, sys
cores = [int(c) for c in sys.argv[1].split(',') if c]
job = json.loads(sys.argv[2])
if cores and hasattr(os, 'sched_setaffinity'):
    os.sched_setaffinity(0, cores)
    job['threading_applied'] = 'pinned to core(s) ' + ','.join(map(str, cores))
if job.get('threading') == 'default':
    from gdqn_jax import threads
    job['threading_applied'] = threads.configure(int(job.get('batch', 1)))
from gdqn_jax.bench.run import main
sys.exit(main(['--worker', json.dumps(job)]))
"""


def _pinned_command(cores: list[int] | None, job: dict) -> list[str]:
    """A command that lays itself out (pins itself to `cores`, or the CLI's threading) before
    jax is imported, then runs the worker."""
    cores_arg = ",".join(map(str, cores or []))
    return [sys.executable, "-c", _BOOTSTRAP, cores_arg, json.dumps(job)]


def _worker_env(devices: int, threading: str | None = None, cpu: bool = True) -> dict:
    """The worker's environment: `devices` forced host devices, the threading's variable, and
    the CPU backend unless `cpu` is False (then the backend jax picks, as in this process)."""
    env = dict(os.environ)
    flags = [f for f in env.get("XLA_FLAGS", "").split()
             if not f.startswith("--xla_force_host_platform_device_count")]
    if devices > 1:
        flags.append(f"--xla_force_host_platform_device_count={devices}")
    env["XLA_FLAGS"] = " ".join(flags)
    if cpu:
        env.setdefault("JAX_PLATFORMS", "cpu")
    if threading == "xla":
        env["GDQN_THREADS"] = "xla"
    elif threading is not None:
        env.pop("GDQN_THREADS", None)  # the default path, as a user without the variable gets it
    # the worker must import this checkout's gdqn_jax, also when run from a source tree
    root = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = os.pathsep.join([root, *filter(None, [env.get("PYTHONPATH")])])
    return env


class _Worker:
    def __init__(self, job: dict, cores: list[int] | None, devices: int = 1):
        self.stderr = tempfile.TemporaryFile(mode="w+")
        self.proc = subprocess.Popen(
            _pinned_command(cores, job), stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            stderr=self.stderr, text=True,
            env=_worker_env(devices, job.get("threading"), job.get("cpu", True)))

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
        line = w.read_until(RESULT_PREFIX, deadline)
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
                if not all(w.read_until(READY_LINE, deadline) is not None for w in workers):
                    ready = False
                    break
                for w in workers:
                    w.send("go")
            rs = [w.read_until(RESULT_PREFIX, deadline) for w in workers] if ready else [None]
            if any(r is None for r in rs):
                out.append(failed(k))
                break
            out.append(combine_processes(k, [json.loads(r) for r in rs]))
    finally:
        for w in workers:
            w.close()
    return out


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
    rates = [rate_of(n, span) for n, span in calls]
    best = int(np.argmax(rates))
    return {"status": "ok", "processes": len(results), "seeds_per_process": seeds_per_process,
            "seeds": seeds_per_process * len(results), "span_seconds": calls[best][1],
            "env_steps_per_second": rates[best], "all_env_steps_per_second": rates,
            "sum_of_process_rates": sum(r["env_steps_per_second"] for r in results),
            "per_process": results}
