"""Checkpoints carry a format version; older ones migrate, newer or unknown ones are refused.

tests/data/checkpoint_format1 and checkpoint_format2 are the same tiny run (GDQN, paper preset,
seed 0, 200 env steps in chunks of 100, buffer 64, batch 16, hidden 16-16, 2 evaluation layouts)
written before checkpoints had a format field: format 1 by the code before the packed replay rows
(one array per transition field), format 2 by the code after them (one uint32 row per
transition). Their metrics.csv files are identical.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import jax
import jax.numpy as jnp
import msgpack
import numpy as np
import pytest
from flax import serialization

from gdqn_jax import runs
from gdqn_jax.cli import main

DATA = Path(__file__).parent / "data"
FORMAT1 = DATA / "checkpoint_format1"
FORMAT2 = DATA / "checkpoint_format2"
CUR = runs.CHECKPOINT_FORMAT  # the format this version writes


def _record(folder):
    blob = (Path(folder) / runs.CHECKPOINT).read_bytes()
    return msgpack.unpackb(blob[len(runs.MAGIC):], raw=False)


def _raw_state(folder):
    return serialization.msgpack_restore(_record(folder)["state"])


def _assert_same_tree(a, b):
    fa, ta = jax.tree_util.tree_flatten_with_path(a)
    fb, tb = jax.tree_util.tree_flatten_with_path(b)
    assert ta == tb
    for (where, x), (_, y) in zip(fa, fb, strict=True):
        assert np.asarray(x).dtype == np.asarray(y).dtype, jax.tree_util.keystr(where)
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y),
                                      err_msg=jax.tree_util.keystr(where))


def _write_raw(folder, record):
    """A checkpoint file from a hand-made record (the checksum made to match)."""
    record = {**record, "sha256": hashlib.sha256(record["state"]).hexdigest()}
    runs.atomic_write_bytes(Path(folder) / runs.CHECKPOINT,
                          runs.MAGIC + msgpack.packb(record, use_bin_type=True))


def _copy(src, dst):
    shutil.copytree(src, dst)
    return dst


def test_a_new_checkpoint_records_the_current_format(tmp_path):
    assert runs.CHECKPOINT_FORMAT == 9
    runs.save_checkpoint(tmp_path, {"x": jnp.arange(3)}, {"env_steps": 5})
    record = _record(tmp_path)
    assert record["format"] == CUR
    assert runs.checkpoint_format(tmp_path) == CUR
    with _no_warning():
        restored, meta = runs.load_checkpoint(tmp_path, {"x": jnp.zeros(3, jnp.int32)})
    assert meta == {"env_steps": 5}
    np.testing.assert_array_equal(restored["x"], [0, 1, 2])


def test_the_fixtures_have_no_format_field_and_are_told_apart_by_their_buffer():
    assert "format" not in _record(FORMAT1) and "format" not in _record(FORMAT2)
    assert set(_raw_state(FORMAT1)["buffer"]) == {"data", "insert_pos", "size"}
    assert set(_raw_state(FORMAT2)["buffer"]) == {"rows", "insert_pos", "size"}
    assert runs.checkpoint_format(FORMAT1) == 1
    assert runs.checkpoint_format(FORMAT2) == 2
    assert (FORMAT1 / "metrics.csv").read_bytes() == (FORMAT2 / "metrics.csv").read_bytes()


def test_pack_rows_by_hand():
    """Two slots of a one-float observation: obs 1.0 / -2.0, action 3 / 0, reward -0.5 / 0.25,
    next_obs 2.0 / 0.0, terminated True / False. IEEE-754 bits: 1.0 = 0x3F800000,
    -2.0 = 0xC0000000, -0.5 = 0xBF000000, 0.25 = 0x3E800000, 2.0 = 0x40000000."""
    data = {"obs": np.float32([[1.0], [-2.0]]), "action": np.int32([3, 0]),
            "reward": np.float32([-0.5, 0.25]), "next_obs": np.float32([[2.0], [0.0]]),
            "terminated": np.bool_([True, False])}
    rows = runs.pack_rows(data)
    assert rows.dtype == np.uint32
    np.testing.assert_array_equal(rows, np.uint32([
        [0x3F800000, 3, 0xBF000000, 0x40000000, 1],
        [0xC0000000, 0, 0x3E800000, 0x00000000, 0],
    ]))


def test_format_1_migrates_to_exactly_the_format_2_state():
    migrated = runs.MIGRATIONS[1](_raw_state(FORMAT1))
    _assert_same_tree(migrated, _raw_state(FORMAT2))


def test_format_2_to_3_adds_the_empty_plan_of_the_paper_teacher():
    state = runs.MIGRATIONS[2](_raw_state(FORMAT2))
    assert "plan" in state and state["plan"] is None
    # a train state without a guide (DDPG's) is left as it is
    assert runs.MIGRATIONS[2]({"params": {}, "buffer": {}}) == {"params": {}, "buffer": {}}


def test_format_6_to_7_drops_the_retired_jump_start_and_refuses_a_jump_start_run():
    state = {"learner": {}, "tables": {}, "buffer": {}, "jump": None}
    assert runs.MIGRATIONS[6](state) == {"learner": {}, "tables": {}, "buffer": {}}
    assert runs.MIGRATIONS[6]({"params": {}, "buffer": {}}) == {"params": {}, "buffer": {}}
    with pytest.raises(runs.RunFolderError, match="jump start was retired"):
        runs.MIGRATIONS[6]({**state, "jump": {"horizon": np.int32(60)}})


def test_format_7_to_8_gives_each_world_a_resting_previous_velocity():
    world = {"gain": np.float32([1.0, 0.9]), "restitution": np.float32([0.9, 0.8]),
             "delay": np.int32([0, 1]), "pos_noise": np.float32([0, 0.1]),
             "vel_noise": np.float32([0, 0]), "seed": np.uint32([1, 2]),
             "queue": np.zeros((2, 3, 2), np.float32)}
    state = {"tables": {"env_state": {"mallet_pos": np.zeros((2, 2)), "world": world}}}
    new = runs.MIGRATIONS[7](state)
    got = new["tables"]["env_state"]["world"]["prev_vel"]
    assert got.shape == (2, 2) and got.dtype == np.float32 and not got.any()
    # a state with no world is left as it is
    plain = {"tables": {"env_state": {"mallet_pos": np.zeros(2), "world": None}}}
    assert runs.MIGRATIONS[7](plain) == plain


def test_format_8_to_9_gives_a_gdqn_learner_no_average():
    learner = {k: {"w": np.ones(2)} for k in runs.LEARNER_FIELDS}
    state = {"learner": learner, "tables": {}, "buffer": {}}
    new = runs.MIGRATIONS[8](state)
    assert new["learner"]["average"] is None
    assert {k: v for k, v in new["learner"].items() if k != "average"} == learner
    # a train state without a learner (DDPG's) is left as it is
    assert runs.MIGRATIONS[8]({"params": {}, "buffer": {}}) == {"params": {}, "buffer": {}}


def test_format_4_to_5_nests_the_learner_and_the_tables_leaf_for_leaf():
    old = runs.MIGRATIONS[3](runs.MIGRATIONS[2](_raw_state(FORMAT2)))  # a flat format-4 state
    new = runs.MIGRATIONS[4](old)
    assert set(new) == {"learner", "tables", "buffer", "key", "env_steps", "episodes", "jump"}
    assert new["jump"] is None
    assert set(new["learner"]) == set(runs.LEARNER_FIELDS)
    assert set(new["tables"]) == set(runs.TABLE_FIELDS)
    for group in ("learner", "tables"):
        for name, value in new[group].items():
            _assert_same_tree(value, old[name])
    for name in ("buffer", "key", "env_steps", "episodes"):
        _assert_same_tree(new[name], old[name])
    # a train state without a guided flag (DDPG's) is left as it is
    assert runs.MIGRATIONS[4]({"params": {}, "buffer": {}}) == {"params": {}, "buffer": {}}


@pytest.fixture(scope="module")
def template():
    """A train state of the fixtures' run as this version of gdqn_jax builds it: the template a
    resume reads a checkpoint into (the trainer's init, batched as the runner batches it)."""
    import gdqn_jax
    from gdqn_jax.agents.registry import algo_module
    from gdqn_jax.runner import RunSpec, batched_init, stack_points

    spec = RunSpec.from_json(runs.read_json(FORMAT1 / "config.json"))
    config = spec.config
    env, env_params = gdqn_jax.make(preset=config.preset)
    algo = algo_module(config.algo)
    trainer = algo.make_train(config, env, env_params)
    hparams = stack_points([algo.make_hparams(config.algo, **spec.points[p])
                            for p, _ in spec.batch])
    keys = jnp.stack([jax.random.key(s) for _, s in spec.batch])
    return batched_init(trainer)(keys, hparams)


@pytest.mark.parametrize("folder", [FORMAT1, FORMAT2], ids=["format1", "format2"])
def test_an_old_checkpoint_loads_with_a_notice_into_the_current_train_state(folder, template):
    version = runs.checkpoint_format(folder)
    with pytest.warns(runs.CheckpointMigrated,
                      match=rf"checkpoint format {version} migrated in memory to format {CUR}; "
                            r"`gdqn-jax migrate .*` rewrites the file"):
        ts, meta = runs.load_checkpoint(folder, template)
    assert meta == {"env_steps": 200}
    raw = _raw_state(folder)
    _assert_same_tree(jax.device_get(ts.params), raw["params"])
    assert ts.plan is None
    if version == 1:  # the buffer, unpacked by the replay code, holds the stored fields
        data = jax.device_get(ts.buffer.data)
        for name in ("obs", "action", "reward", "next_obs", "terminated"):
            np.testing.assert_array_equal(getattr(data, name), raw["buffer"]["data"][name],
                                          err_msg=name)
    else:
        np.testing.assert_array_equal(ts.buffer.rows, raw["buffer"]["rows"])
    np.testing.assert_array_equal(ts.env_steps, [200])
    # (tests/test_policy.py plays the loaded network of format 1 to the run's own evaluation)


def test_migrate_false_refuses_an_old_format_naming_both_and_the_command():
    with pytest.raises(runs.RunFolderError,
                       match=rf"checkpoint format 2, but this gdqn_jax reads format {CUR}: run "
                             r"`gdqn-jax migrate .*checkpoint_format2` to rewrite it"):
        runs.load_checkpoint(FORMAT2, {}, migrate=False)


def test_a_newer_format_is_refused_naming_both(tmp_path):
    record = {**_record(FORMAT2), "format": CUR + 1}
    _write_raw(tmp_path, record)
    with pytest.raises(runs.RunFolderError,
                       match=rf"checkpoint format {CUR + 1}, but this gdqn_jax reads format "
                             rf"{CUR} .*written by a newer gdqn_jax"):
        runs.load_checkpoint(tmp_path, {})


@pytest.mark.parametrize("value", ["3", 0, True], ids=["text", "zero", "bool"])
def test_an_unknown_format_value_is_refused(tmp_path, value):
    _write_raw(tmp_path, {**_record(FORMAT2), "format": value})
    with pytest.raises(runs.RunFolderError,
                       match=rf"unknown checkpoint format {value!r}; this gdqn_jax reads "
                             rf"format {CUR}"):
        runs.load_checkpoint(tmp_path, {})


def test_a_format_without_a_migration_is_refused(tmp_path, monkeypatch):
    monkeypatch.delitem(runs.MIGRATIONS, 1)
    with pytest.raises(runs.RunFolderError,
                       match=rf"checkpoint format 1, but this gdqn_jax reads format {CUR} and "
                             r"has no migration from format 1: .*train into a new folder"):
        runs.load_checkpoint(FORMAT1, {})


def test_cli_migrate_rewrites_in_place_and_keeps_the_old_file(tmp_path, capsys, template):
    run = _copy(FORMAT1, tmp_path / "run")
    assert main(["migrate", str(run)]) == 0
    assert f"checkpoint.msgpack: format 1 -> {CUR}" in capsys.readouterr().out
    assert runs.checkpoint_format(run) == CUR
    assert (run / "checkpoint.format1.msgpack").read_bytes() == \
        (FORMAT1 / runs.CHECKPOINT).read_bytes()
    new = _record(run)
    assert json.loads(new["meta"]) == {"env_steps": 200}
    _assert_same_tree(_raw_state(run), runs.migrate_state(_raw_state(FORMAT1), 1, FORMAT1))
    with _no_warning():  # the rewritten file loads as it is, no migration
        ts, _ = runs.load_checkpoint(run, template, migrate=False)
    _assert_same_tree(jax.device_get(ts.params), _raw_state(FORMAT1)["params"])
    assert main(["migrate", str(run)]) == 0
    assert f"already format {CUR}, nothing to do" in capsys.readouterr().out


def test_cli_migrate_each_part_of_a_sweep_folder(tmp_path, capsys):
    for i in range(2):
        _copy(FORMAT2, tmp_path / f"part-{i}-of-2")
    assert main(["migrate", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert out.count(f"format 2 -> {CUR}") == 2
    assert [runs.checkpoint_format(tmp_path / f"part-{i}-of-2") for i in range(2)] == [CUR, CUR]


def test_cli_migrate_refuses_a_non_run_folder_and_a_newer_format(tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("x")
    assert main(["migrate", str(tmp_path)]) == 2
    assert "not a run folder (no checkpoint.msgpack, no sweep parts)" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]
    _write_raw(tmp_path, {**_record(FORMAT2), "format": CUR + 2})
    before = (tmp_path / runs.CHECKPOINT).read_bytes()
    assert main(["migrate", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert f"checkpoint format {CUR + 2}, but this gdqn_jax reads format {CUR}" in err
    assert (tmp_path / runs.CHECKPOINT).read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == [runs.CHECKPOINT, "notes.txt"]


class _no_warning:
    """Fail if a CheckpointMigrated warning is raised inside the block."""

    def __enter__(self):
        import warnings

        self._ctx = warnings.catch_warnings()
        self._ctx.__enter__()
        warnings.simplefilter("error", runs.CheckpointMigrated)

    def __exit__(self, *exc):
        return self._ctx.__exit__(*exc)


def test_a_format_3_run_that_carries_an_aim_is_refused_by_name(template):
    """Format 4 added the aim searched once per episode; a format-3 striker run has no value for
    it (it would have to be searched again), so loading refuses it rather than half-restore it."""
    with_aim = template.replace(tables=template.tables.replace(
        aim=jnp.zeros(template.episodes.shape, jnp.float32)))
    with pytest.warns(runs.CheckpointMigrated), pytest.raises(
            runs.RunFolderError, match=r"has \d+ leaves but this run's has \d+ \(missing: "
                                    r"\S*aim\S*\).*cannot be resumed"):
        runs.load_checkpoint(FORMAT2, with_aim)
