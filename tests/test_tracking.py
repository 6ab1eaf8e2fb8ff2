"""Run logs (`--log tensorboard`, `--log wandb`): what they hold is metrics.csv, read back with
TensorBoard's own reader and from W&B's offline run files, and a run with them leaves the run
folder's own files as a run without them does.

One tiny run of two sweep points logs to both backends; a second, without --log, is its byte
reference. A resumed run's logs are checked on the rows alone (the loggers opened twice on one
folder). W&B runs offline here and never reaches the network (WANDB_MODE=offline, no API key).
"""

from __future__ import annotations

import json
import struct
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from gdqn_jax import runs, tracking
from gdqn_jax.cli import main
from gdqn_jax.runner import METRIC_COLUMNS

TINY = ["--set", "chunk_steps=50", "--set", "buffer_size=100", "--set", "batch_size=8",
        "--set", "hidden=8", "--set", "learning_starts=32", "--set", "num_eval_layouts=2",
        "--set", "eps_p=0.1,0.5", "--seed", "3", "--no-progress", "--no-gif", "--no-plot"]
ELEMENTS = {"point0-seed3": (0, 3), "point1-seed3": (1, 3)}


def _offline_wandb(mp: pytest.MonkeyPatch, home: Path) -> None:
    mp.setenv("WANDB_MODE", "offline")
    mp.setenv("WANDB_SILENT", "true")
    for name in ("WANDB_API_KEY", "WANDB_IDENTITY_TOKEN_FILE", "WANDB_BASE_URL", "NETRC"):
        mp.delenv(name, raising=False)
    for name in ("WANDB_CONFIG_DIR", "WANDB_CACHE_DIR", "WANDB_DATA_DIR"):
        mp.setenv(name, str(home / name.lower()))


@pytest.fixture(scope="module")
def runs_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("tracking")
    with pytest.MonkeyPatch.context() as mp:
        _offline_wandb(mp, root)
        assert main(["train", "--total-steps", "100", "--out", str(root / "logged"), *TINY,
                     "--log", "tensorboard", "--log", "wandb"]) == 0
        assert main(["train", "--total-steps", "100", "--out", str(root / "plain"), *TINY]) == 0
    return root


def _csv_by_element(folder: Path) -> dict[str, list[dict]]:
    out = {}
    for r in runs.read_csv(folder / "metrics.csv"):
        out.setdefault(tracking.element_name(int(r["point"]), int(r["seed"])), []).append(r)
    return out


def _series(rows: list[dict]) -> dict[str, list[tuple[int, float]]]:
    """{column: [(env steps, value)]} of metrics.csv rows, the empty cells left out."""
    out = {}
    for r in rows:
        for c in METRIC_COLUMNS:
            if c not in ("point", "seed", "env_steps") and r[c] != "":
                out.setdefault(c, []).append((int(r["env_steps"]), float(r[c])))
    return out


def test_a_logged_run_leaves_the_run_folder_as_one_without(runs_dir):
    for name in ("metrics.csv", "config.json"):  # config.json records no --log
        assert (runs_dir / "logged" / name).read_bytes() == (runs_dir / "plain" / name).read_bytes()
    assert not (runs_dir / "plain" / "tensorboard").exists()
    assert not (runs_dir / "plain" / "wandb").exists()


def test_tensorboard_event_files_hold_the_metrics_csv_values(runs_dir):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    from tensorboard.plugins.hparams import metadata

    by_element = _csv_by_element(runs_dir / "logged")
    assert sorted(p.name for p in (runs_dir / "logged" / "tensorboard").iterdir()) == sorted(
        ELEMENTS)
    for name, (point, seed) in ELEMENTS.items():
        events = EventAccumulator(str(runs_dir / "logged" / "tensorboard" / name))
        events.Reload()
        expected = _series(by_element[name])
        assert "eval_random_return" in expected and "loss" in expected
        assert sorted(events.Tags()["scalars"]) == sorted(expected)
        for column, points in expected.items():
            got = [(e.step, e.value) for e in events.Scalars(column)]
            assert got == [(s, float(np.float32(v))) for s, v in points], column
        content = events.PluginTagToContent(metadata.PLUGIN_NAME)
        start = metadata.parse_session_start_info_plugin_data(
            content[metadata.SESSION_START_INFO_TAG])
        hp = {k: v.WhichOneof("kind") and getattr(v, v.WhichOneof("kind"))
              for k, v in start.hparams.items()}
        assert hp["seed"] == seed and hp["point"] == point
        assert hp["eps_p"] == pytest.approx([0.1, 0.5][point])
        assert hp["chunk_steps"] == 50 and hp["hidden"] == "8" and hp["option_set"] == "none"
        assert hp["teacher"] == "paper" and hp["discount"] == pytest.approx(0.99)


def _wandb_records(path: Path):
    """The records of a W&B run file (`.wandb`): a 7-byte header, then LevelDB-log blocks of
    32 KiB, each record a 7-byte header (checksum, length, kind: 1 full, 2 first, 3 middle,
    4 last) and a piece of a protobuf Record."""
    from wandb.proto import wandb_internal_pb2

    data = path.read_bytes()
    assert data[:4] == b":W&B"
    i, pending = 7, b""
    while i + 7 <= len(data):
        left = 32768 - i % 32768
        if left < 7:  # a block's tail too short for a header is padding
            i += left
            continue
        _, length, kind = struct.unpack("<IHB", data[i:i + 7])
        if kind == 0 and length == 0:
            break
        pending += data[i + 7:i + 7 + length]
        i += 7 + length
        if kind in (1, 4):
            record = wandb_internal_pb2.Record()
            record.ParseFromString(pending)
            pending = b""
            yield record


def _wandb_runs(folder: Path) -> dict[str, dict]:
    """{display name: {"id", "group", "config", "history": [{key: value}]}} over the offline run
    folders under `folder` (a resumed run adds a folder with the same id)."""
    out = {}
    for path in sorted(folder.glob("offline-run-*/run-*.wandb")):
        run = None
        for record in _wandb_records(path):
            kind = record.WhichOneof("record_type")
            if kind == "run":
                r = record.run
                run = out.setdefault(r.display_name, {"id": r.run_id, "group": r.run_group,
                                                      "config": {}, "history": []})
                assert run["id"] == r.run_id
                run["config"].update({u.key: json.loads(u.value_json) for u in r.config.update})
            elif kind == "history":
                run["history"].append({i.key or "/".join(i.nested_key): json.loads(i.value_json)
                                       for i in record.history.item})
    return out


def test_wandb_offline_runs_hold_the_metrics_csv_values(runs_dir):
    folder = runs_dir / "logged" / "wandb"
    wandb_runs = _wandb_runs(folder)
    assert sorted(wandb_runs) == sorted(ELEMENTS)
    ids = runs.read_json(folder / "run_ids.json")
    by_element = _csv_by_element(runs_dir / "logged")
    for name, (point, seed) in ELEMENTS.items():
        run = wandb_runs[name]
        assert run["id"] == ids[name] and run["group"] == "logged"  # the run folder's name
        assert run["config"]["seed"] == seed and run["config"]["point"] == point
        assert run["config"]["eps_p"] == pytest.approx([0.1, 0.5][point])
        steps = [h["_step"] for h in run["history"]]
        assert steps == [0, 50, 100]
        for column, points in _series(by_element[name]).items():
            got = [(h["_step"], h[column]) for h in run["history"] if column in h]
            assert got == points, column  # the numbers metrics.csv holds, exactly
        assert [h["env_steps"] for h in run["history"]] == steps
    assert len(list(folder.glob("offline-run-*"))) == 2


def test_a_resumed_run_logs_into_the_same_runs_each_step_once(runs_dir, tmp_path, monkeypatch):
    """The loggers of a run stopped after its first chunk and resumed: W&B goes on in the same
    run ids, and each series holds every step once."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    from tensorboard.plugins.hparams import metadata

    _offline_wandb(monkeypatch, tmp_path)
    folder = tmp_path / "run"
    folder.mkdir()
    for name in ("config.json", "metrics.csv"):
        (folder / name).write_bytes((runs_dir / "plain" / name).read_bytes())
    rows = runs.read_csv(folder / "metrics.csv")
    for start, part in enumerate((rows[:4], rows[4:])):  # steps 0 and 50, then 100
        if start:  # W&B names an offline run's folder by its id and its start to the second: a
            time.sleep(1.02 - time.time() % 1)  # real resume starts a chunk later, this one waits
        logs = tracking.RunLogs(("tensorboard", "wandb"), folder, "resumed")
        logs(part)
        logs.close()
    wandb_runs = _wandb_runs(folder / "wandb")
    ids = runs.read_json(folder / "wandb" / "run_ids.json")
    assert len(list((folder / "wandb").glob("offline-run-*"))) == 4
    for name in ELEMENTS:
        assert wandb_runs[name]["id"] == ids[name]
        assert [h["_step"] for h in wandb_runs[name]["history"]] == [0, 50, 100]
        events = EventAccumulator(str(folder / "tensorboard" / name))
        events.Reload()
        # TensorBoard drops what lies at or past a step it meets again: the resumed start's file
        # holds no step-0 hyper-parameters, the first start's are still read
        assert [e.step for e in events.Scalars("eval_random_return")] == [0, 50, 100]
        assert metadata.SESSION_START_INFO_TAG in events.PluginTagToContent(metadata.PLUGIN_NAME)


@pytest.mark.parametrize("log, missing, message", [
    ("mlflow", None, "--log 'mlflow': unknown backend 'mlflow'; choose from tensorboard, wandb"),
    ("wandb", "wandb", "the package 'wandb' is not installed"),
    ("tensorboard", "tensorboard.summary.writer.event_file_writer",
     "the package 'tensorboard' is not installed"),
])
def test_a_bad_or_missing_backend_exits_2_and_writes_nothing(tmp_path, capsys, monkeypatch,
                                                             log, missing, message):
    if missing:
        monkeypatch.setitem(sys.modules, missing, None)  # the import fails as if not installed
    out = tmp_path / "run"
    for command in (["train", "--out", str(out)], ["sweep", "--out", str(out)]):
        assert main([*command, "--total-steps", "100", *TINY, "--log", log]) == 2
        err = capsys.readouterr().err
        assert message in err
        if missing:
            assert "pip install -e '.[log]'" in err
        assert not out.exists()
    assert list(tmp_path.iterdir()) == []


def test_parse_backends_takes_repeats_and_comma_lists():
    assert tracking.parse_backends(None) == ()
    assert tracking.parse_backends(["wandb", "tensorboard,wandb"]) == ("wandb", "tensorboard")
    with pytest.raises(ValueError, match="--log 'tensorboard,': unknown backend ''"):
        tracking.parse_backends(["tensorboard,"])


def test_wandb_is_offline_unless_the_user_logged_in_or_chose(tmp_path):
    home = tmp_path / "home"
    home.mkdir()
    assert tracking.wandb_mode({}, home) == "offline"
    assert tracking.wandb_mode({"WANDB_MODE": "disabled", "WANDB_API_KEY": "k"}, home) == \
        "disabled"
    assert tracking.wandb_mode({"WANDB_API_KEY": "k" * 40}, home) == "online"
    (home / ".netrc").write_text("machine example.org login user password secret\n")
    assert tracking.wandb_mode({}, home) == "offline"
    (home / ".netrc").write_text("machine api.wandb.ai login user password " + "k" * 40 + "\n")
    assert tracking.wandb_mode({}, home) == "online"
    assert tracking.wandb_mode({"WANDB_BASE_URL": "https://wandb.example.org"}, home) == \
        "offline"
    other = tmp_path / "netrc"
    other.write_text("machine wandb.example.org login user password secret\n")
    assert tracking.wandb_mode({"NETRC": str(other),
                                "WANDB_BASE_URL": "https://wandb.example.org"}, home) == "online"
    (home / ".netrc").write_text("bogus api.wandb.ai\n")
    assert tracking.wandb_mode({}, home) == "offline"  # an unreadable netrc is no login
