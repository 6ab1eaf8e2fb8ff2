"""A sweep split over two processes on JAX's multi-process runtime (localhost, forced CPU
devices) merges to the numbers of a single-process run of the same sweep."""

from __future__ import annotations

import os
import socket
import subprocess
import sys

import numpy as np
import pytest

from gdqn_jax import io
from gdqn_jax.runner import RunSpec

TINY = ["--total-steps", "60", "--set", "chunk_steps=30", "--set", "buffer_size=300",
        "--set", "batch_size=8", "--set", "hidden=8", "--set", "learning_starts=16",
        "--set", "num_eval_layouts=4", "--set", "learning_rate=1e-3,5e-4", "--num-seeds", "2",
        "--no-progress", "--no-gif"]
EXACT = ("point", "seed", "env_steps", "episodes", "updates", "target_copies")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env() -> dict:
    env = dict(os.environ)
    env["XLA_FLAGS"] = "--xla_force_host_platform_device_count=2"
    env["JAX_PLATFORMS"] = "cpu"
    return env


def _sweep(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "gdqn_jax.cli", "sweep", *args, *TINY],
                            env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)


def _wait(proc: subprocess.Popen) -> str:
    out, _ = proc.communicate(timeout=600)
    assert proc.returncode == 0, out
    return out


def test_two_processes_merge_to_the_single_process_run(tmp_path):
    port = _free_port()
    coord = f"127.0.0.1:{port}"
    parts = [_sweep("--out", str(tmp_path / "multi"), "--num-processes", "2", "--process-id",
                    str(i), "--coordinator", coord) for i in range(2)]
    single = _sweep("--out", str(tmp_path / "single"))
    for p in parts:
        _wait(p)
    _wait(single)
    spec0 = RunSpec.from_json(io.read_json(tmp_path / "multi" / "part-0-of-2" / "config.json"))
    assert spec0.batch == [(0, 0), (1, 0)]  # every second element: both points get a share
    merged = subprocess.run([sys.executable, "-m", "gdqn_jax.cli", "sweep", "--merge",
                             str(tmp_path / "multi")], env=_env(), capture_output=True, text=True)
    assert merged.returncode == 0, merged.stderr
    a = io.read_csv(tmp_path / "multi" / "metrics.csv")
    b = io.read_csv(tmp_path / "single" / "metrics.csv")
    assert len(a) == len(b) == 4 * 3
    for ra, rb in zip(a, b, strict=True):
        for col in EXACT:
            assert ra[col] == rb[col], col
        # the same program on a smaller vmapped batch may round differently in the last bits
        num = [c for c in ra if c not in EXACT and ra[c] != ""]
        np.testing.assert_allclose([float(ra[c]) for c in num], [float(rb[c]) for c in num],
                                   rtol=1e-3, atol=1e-3)


def test_merge_refuses_an_incomplete_sweep(tmp_path):
    (tmp_path / "part-0-of-2").mkdir()
    (tmp_path / "part-0-of-2" / "config.json").write_text(
        '{"config": {"hidden": [8], "env_overrides": []}, "points": [{}], "seeds": [0, 1],'
        ' "part_index": 0, "part_count": 2}')
    with pytest.raises(io.RunFolderError):
        from gdqn_jax.sweep import merge

        merge(tmp_path)
