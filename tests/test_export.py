"""A policy exported without its replay buffer (`gdqn-jax export`): the file is small, and
`load_policy` and `gdqn-jax play` take it in place of the run folder, with the same networks.

tests/data/tiny_gdqn (seeds 0 and 1) and tiny_ddpg (seed 3) are the tiny runs test_policy.py
describes; seed 1 of tiny_gdqn strikes from the middle layout for a goal.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import jax
import numpy as np
import pytest

import gdqn_jax
from gdqn_jax import export, runs
from gdqn_jax.cli import main
from gdqn_jax.policy import export_policy

DATA = Path(__file__).parent / "data"
GDQN = DATA / "tiny_gdqn"
DDPG = DATA / "tiny_ddpg"


def _same_policy(a, b) -> None:
    assert (a.algo, a.preset, a.point, a.seed, a.env_steps, a.continuous) == \
        (b.algo, b.preset, b.point, b.seed, b.env_steps, b.continuous)
    assert a.env_overrides == b.env_overrides
    assert jax.tree.structure(a.params) == jax.tree.structure(b.params)
    for x, y in zip(jax.tree.leaves(a.params), jax.tree.leaves(b.params), strict=True):
        assert x.dtype == y.dtype
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


@pytest.mark.parametrize("run, seed", [(GDQN, 1), (DDPG, 3)])
def test_an_exported_policy_loads_as_the_run_folder_does(run, seed, tmp_path):
    out = tmp_path / "shared" / "striker.policy"
    path, exported = export_policy(run, out, seed=seed)
    assert path == out and out.is_file()
    assert out.stat().st_size < (run / runs.CHECKPOINT).stat().st_size / 3  # no replay buffer
    loaded = gdqn_jax.load_policy(out)
    _same_policy(loaded, gdqn_jax.load_policy(run, seed=seed))
    _same_policy(loaded, exported)
    assert loaded.folder == out
    obs = np.zeros((4, 8), np.float32) + np.float32([-17, 0, 0, 0, -5, 0, -4, 0])
    np.testing.assert_array_equal(np.asarray(loaded.act(obs)),
                                  np.asarray(exported.act(obs)))
    # the file carries the run's config.json whole
    record = export.read_policy_file(out)
    assert record["run_config"] == runs.read_json(run / "config.json")
    assert (record["point"], record["seed"]) == (0, seed)
    assert gdqn_jax.load_policy(out, seed=seed, point=0).seed == seed
    with pytest.raises(ValueError, match=r"seed 0: not in the run .*its seeds: \[" + str(seed)):
        gdqn_jax.load_policy(out, seed=0 if seed else 5)


def test_export_and_play_on_the_command_line(tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(GDQN, run)
    assert main(["export", str(run), "--seed", "1"]) == 0
    path = run / "policy-point0-seed1.msgpack"  # beside the run's files without --out
    out = capsys.readouterr().out
    assert f"wrote {path}" in out and "seed 1, env step 1000" in out
    assert main(["play", str(path), "--layout", "middle"]) == 0
    from_file = capsys.readouterr().out.splitlines()[-1]
    assert main(["play", str(run), "--seed", "1", "--layout", "middle"]) == 0
    assert capsys.readouterr().out.splitlines()[-1] == from_file
    assert "return 527.99" in from_file and "goal yes" in from_file


@pytest.mark.parametrize("args, message", [
    ([], "has seeds [0, 1]; choose one"),
    (["--seed", "7"], "seed 7: not in the run"),
    (["--seed", "0", "--out", "."], "a folder; give the file to write"),
])
def test_export_refuses_bad_input_and_writes_nothing(args, message, tmp_path, capsys,
                                                     monkeypatch):
    monkeypatch.chdir(tmp_path)
    run = tmp_path / "run"
    shutil.copytree(GDQN, run)
    before = sorted(p.name for p in run.iterdir())
    assert main(["export", str(run), *args]) == 2
    assert message in capsys.readouterr().err
    assert sorted(p.name for p in run.iterdir()) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_a_damaged_or_foreign_file_is_refused(tmp_path, capsys):
    good = tmp_path / "good.policy"
    export_policy(GDQN, good, seed=0)
    blob = bytearray(good.read_bytes())
    blob[-5] ^= 0xFF  # inside the parameters
    bad = tmp_path / "bad.policy"
    bad.write_bytes(bytes(blob))
    with pytest.raises(runs.RunFolderError, match="checksum mismatch"):
        gdqn_jax.load_policy(bad)
    with pytest.raises(runs.RunFolderError, match="a checkpoint: give its run folder"):
        gdqn_jax.load_policy(GDQN / runs.CHECKPOINT)
    assert main(["play", str(GDQN / "metrics.csv")]) == 2
    assert "not a gdqn_jax policy file" in capsys.readouterr().err
