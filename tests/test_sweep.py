"""Sweeps over several processes: the merge order on synthetic part folders, and one real sweep
split over two processes on JAX's multi-process runtime (localhost, forced CPU devices)."""

from __future__ import annotations

import os
import socket
import subprocess
import sys

import pytest

from gdqn_jax import cli, runs
from gdqn_jax.agents.gdqn import TrainConfig
from gdqn_jax.runner import METRIC_COLUMNS, RunSpec
from gdqn_jax.sweep import merge, part_dir

TINY = ["--total-steps", "40", "--set", "chunk_steps=20", "--set", "buffer_size=40",
        "--set", "batch_size=8", "--set", "hidden=4", "--set", "learning_starts=16",
        "--set", "num_eval_layouts=2", "--set", "max_steps_in_episode=10",
        "--set", "learning_rate=1e-3,5e-4", "--num-seeds", "2", "--no-progress", "--no-gif",
        "--no-plot"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env() -> dict:
    env = dict(os.environ)
    # added to the session's flags (tests/conftest.py), whose compile cache it then shares
    env["XLA_FLAGS"] = f"{env.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count=2"
    env["JAX_PLATFORMS"] = "cpu"
    return env


def _sweep(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "gdqn_jax.cli", "sweep", *args, *TINY],
                            env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)


# jaxlib's distributed runtime can abort in its gRPC server's teardown, after the work is done
# (seen once, in a fresh-clone run of the suite: "Check failed: queue.Pop() == nullptr" under
# DistributedRuntimeService::Shutdown, at the coordinator's exit): a race inside gRPC, not in
# the sweep. A part that said it wrote its folder and then hit it has done its share, and the
# merge below checks what it wrote; any other failure fails the test.
TEARDOWN_ABORT = "DistributedRuntimeService::Shutdown"


def _wait(proc: subprocess.Popen) -> str:
    out, _ = proc.communicate(timeout=600)
    teardown = proc.returncode == -6 and TEARDOWN_ABORT in out and " wrote " in out
    assert proc.returncode == 0 or teardown, out
    return out


def _synthetic_parts(root, count, points, seeds, steps, skip=()):
    """Part folders as `count` processes would write them: part i owns every count-th element
    of (points x seeds), each row tagged with its element and step."""
    spec = RunSpec(TrainConfig.from_settings(total_steps=100, chunk_steps=50), [{}] * points,
                   list(seeds))
    for i in range(count):
        if i in skip:
            continue
        part = RunSpec(spec.config, spec.points, spec.seeds, i, count)
        folder = part_dir(root, i, count)
        folder.mkdir(parents=True)
        runs.write_json(folder / "config.json", part.to_json())
        rows = [{"point": p, "seed": s, "env_steps": t, "loss": f"{p}-{s}-{t}"}
                for p, s in part.batch for t in steps]
        runs.write_csv(folder / "metrics.csv", rows, METRIC_COLUMNS)


def test_merge_orders_rows_by_step_then_as_a_single_process_would(tmp_path):
    # 2 points x 3 seeds over 4 processes: part 0 owns (0, 5) and (1, 6), part 1 (0, 6) and
    # (1, 7), part 2 (0, 7), part 3 (1, 5); each part's file lists its rows element by element
    _synthetic_parts(tmp_path, 4, 2, [5, 6, 7], [0, 50, 100])
    rows = merge(tmp_path)
    want = [(p, s, t) for t in (0, 50, 100) for p in (0, 1) for s in (5, 6, 7)]
    assert [(int(r["point"]), int(r["seed"]), int(r["env_steps"])) for r in rows] == want
    on_disk = runs.read_csv(tmp_path / "metrics.csv")
    assert [r["loss"] for r in on_disk] == [f"{p}-{s}-{t}" for p, s, t in want]
    cfg = runs.read_json(tmp_path / "config.json")
    assert (cfg["part_index"], cfg["part_count"]) == (0, 1)
    assert cfg["merged_from"] == [f"part-{i}-of-4" for i in range(4)]


def test_merge_refuses_an_incomplete_sweep(tmp_path):
    _synthetic_parts(tmp_path, 3, 1, [0, 1, 2], [0], skip=(1,))
    with pytest.raises(runs.RunFolderError, match=r"incomplete sweep, found \['part-0-of-3', "
                                                r"'part-2-of-3'\]"):
        merge(tmp_path)
    with pytest.raises(runs.RunFolderError, match="no part-"):
        merge(tmp_path / "part-0-of-3")


@pytest.mark.integration
def test_two_processes_train_their_shares_and_merge(tmp_path):
    """One real two-process sweep (each process with two forced host devices). The merged
    metrics have every element at every evaluation in single-process order, with the counts a
    run of 40 steps gives; the numbers of a single-process run are not compared here (a
    smaller vmapped batch may round differently, docs/training.md: Reproducibility)."""
    coord = f"127.0.0.1:{_free_port()}"
    parts = [_sweep("--out", str(tmp_path), "--num-processes", "2", "--process-id", str(i),
                    "--coordinator", coord) for i in range(2)]
    outs = [_wait(p) for p in parts]
    assert f"process 0 of 2 wrote {part_dir(tmp_path, 0, 2)}" in outs[0]
    spec0 = RunSpec.from_json(runs.read_json(part_dir(tmp_path, 0, 2) / "config.json"))
    spec1 = RunSpec.from_json(runs.read_json(part_dir(tmp_path, 1, 2) / "config.json"))
    assert spec0.batch == [(0, 0), (1, 0)] and spec1.batch == [(0, 1), (1, 1)]
    # the merge reads files only: the command line in this process (no third interpreter)
    assert cli.main(["sweep", "--merge", str(tmp_path)]) == 0
    rows = runs.read_csv(tmp_path / "metrics.csv")
    assert [(r["env_steps"], r["point"], r["seed"]) for r in rows] == [
        (t, p, s) for t in ("0", "20", "40") for p in ("0", "1") for s in ("0", "1")]
    last = rows[-4:]
    # 40 steps, learning from step 16: 25 updates; 4 or more 10-step episodes
    assert all(r["updates"] == "25" for r in last)
    assert all(int(r["episodes"]) >= 4 for r in last)
    assert all(r["eval_random_return"] != "" and r["loss"] != "" for r in last)


def test_a_part_that_finishes_first_waits_for_the_others_at_exit(monkeypatch):
    # The runtime's shutdown barrier holds each process until every part is done; at JAX's
    # default 300 s a part that ended earlier than the slowest failed it, and the runtime then
    # killed the unfinished parts too (seen with 3 and 2 seeds of the striker recipe per part).
    import jax

    from gdqn_jax import sweep

    seen = {}
    monkeypatch.setattr(jax.distributed, "initialize", lambda **kw: seen.update(kw))
    sweep.distributed_init("localhost:1234", 2, 1)
    assert seen["coordinator_address"] == "localhost:1234"
    assert (seen["num_processes"], seen["process_id"]) == (2, 1)
    assert seen["shutdown_timeout_seconds"] >= 24 * 3600  # a day or more, not 300 s
    seen.clear()
    sweep.distributed_init(None, 1, 0)  # one process: no runtime at all
    assert seen == {}
    with pytest.raises(ValueError, match="--coordinator host:port is required"):
        sweep.distributed_init(None, 2, 0)
