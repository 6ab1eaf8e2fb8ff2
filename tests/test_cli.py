"""The command line end to end on a tiny run: reproducible bytes, exact resume, clear errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import gdqn_jax
from gdqn_jax import runs
from gdqn_jax.cli import main

TINY = ["--set", "chunk_steps=50", "--set", "buffer_size=100", "--set", "batch_size=8",
        "--set", "hidden=8", "--set", "learning_starts=32", "--set", "num_eval_layouts=2",
        "--no-progress", "--no-gif"]


def _train(out: Path, steps: int, *extra: str) -> int:
    return main(["train", "--total-steps", str(steps), "--out", str(out), *TINY, *extra])


@pytest.fixture(scope="module")
def full_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "full"
    assert _train(out, 100, "--seed", "3", "--num-seeds", "2") == 0
    return out


def test_run_folder_contents(full_run):
    for name in ("config.json", "metrics.csv", "timings.csv", "checkpoint.msgpack", "curves.png"):
        assert (full_run / name).is_file(), name
    rows = runs.read_csv(full_run / "metrics.csv")
    # an evaluation before training and after each chunk, for each of the two seeds
    assert [(r["seed"], r["env_steps"]) for r in rows] == [
        ("3", "0"), ("4", "0"), ("3", "50"), ("4", "50"), ("3", "100"), ("4", "100")]
    cfg = runs.read_json(full_run / "config.json")
    assert cfg["seeds"] == [3, 4] and cfg["config"]["loop"]["chunk_steps"] == 50
    assert "jax" in cfg["versions"] and cfg["hparams_resolved"][0]["eps_p"] == pytest.approx(0.1)
    assert "steps_per_second" not in rows[0]  # timings live in timings.csv only
    # optimality against the shipped oracle of the paper preset's fixed layouts
    oracle = cfg["oracle"]
    # the shipped file's numbers (643.2, 633.6, 640.2 rounded), read here without the package
    shipped = json.loads((Path(gdqn_jax.__file__).parent / "oracle" / "data" /
                          "paper_fixed.json").read_text())["layouts"]
    assert oracle == {e["name"]: e["best_return"] for e in shipped}
    assert [round(oracle[n], 1) for n in ("left", "middle", "right")] == [643.2, 633.6, 640.2]
    for r in rows:
        ratios = [float(r[f"eval_{n}_return"]) / oracle[n] for n in ("left", "middle", "right")]
        assert float(r["optimality_left"]) == pytest.approx(ratios[0], rel=1e-6)
        assert float(r["optimality_mean"]) == pytest.approx(sum(ratios) / 3, rel=1e-6)


def test_resume_is_byte_identical(full_run, tmp_path):
    out = tmp_path / "resumed"
    assert _train(out, 50, "--seed", "3", "--num-seeds", "2") == 0
    assert main(["train", "--resume", str(out), "--total-steps", "100", "--no-progress",
                 "--no-gif", "--no-plot"]) == 0
    assert (out / "metrics.csv").read_bytes() == (full_run / "metrics.csv").read_bytes()


def test_eval_reprints_the_last_checkpoint(full_run, capsys):
    assert main(["eval", str(full_run)]) == 0
    out = capsys.readouterr().out
    assert "checkpoint at env step 100" in out
    rows = runs.read_csv(full_run / "metrics.csv")
    last = [r for r in rows if r["env_steps"] == "100" and r["seed"] == "3"][0]
    assert f"{float(last['eval_random_return']):8.1f}" in out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--set", "learning_rate=-1"], "HParams.learning_rate = -1.0: must be positive"),
        (["--set", "eps_p=1.5"], "HParams.eps_p = 1.5: a probability must lie in [0, 1]"),
        (["--set", "target_growth=0.5"], "HParams.target_growth = 0.5: C_r must be >= 1"),
        # the batch check, not the learning_starts one (whose message names batch_size too)
        (["--set", "batch_size=1000", "--set", "learning_starts=1000"],
         "TrainConfig.replay.batch_size = 1000: larger than the buffer"),
        (["--set", "no_such_thing=1"], "--set no_such_thing: unknown name"),
        (["--set", "restitution=2"], "EnvParams.restitution = 2.0: restitution must lie in"),
        (["--set", "learning_rate=fast"], "--set learning_rate='fast': not a number"),
        (["--num-seeds", "0"], "--num-seeds 0: must be at least 1"),
        # the goal-conditioned task: an unknown skill, a reward setting that is not one of its
        # names, a reward setting without goals
        (["--set", "goals=skill:lob"], "unknown skill 'lob'"),
        (["--set", "goals=uniform", "--set", "goal_reward=paper"],
         "TrainConfig.task.goal_reward = 'paper'"),
        (["--set", "goal_reward=any"], "goal_reward = 'any': needs a goal-conditioned run"),
    ],
)
def test_bad_input_exits_2_and_writes_nothing(tmp_path, capsys, argv, message):
    out = tmp_path / "bad"
    assert main(["train", "--total-steps", "100", "--out", str(out), *TINY, *argv]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_non_numeric_steps_and_bad_resume(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["train", "--total-steps", "many"])
    assert exc.value.code == 2
    (tmp_path / "notarun").mkdir()
    assert main(["train", "--resume", str(tmp_path / "notarun")]) == 2
    assert "not a run folder" in capsys.readouterr().err


def test_damaged_checkpoint_is_refused(full_run, tmp_path):
    import shutil

    broken = tmp_path / "broken"
    shutil.copytree(full_run, broken)
    blob = (broken / runs.CHECKPOINT).read_bytes()
    (broken / runs.CHECKPOINT).write_bytes(blob[: len(blob) // 2])  # a half-written file
    assert main(["eval", str(broken)]) == 2
    (broken / runs.CHECKPOINT).write_bytes(blob[:-10] + bytes(10))  # corrupted payload
    assert main(["eval", str(broken)]) == 2


def test_existing_run_is_not_overwritten(full_run, capsys):
    before = (full_run / "metrics.csv").read_bytes()
    assert _train(full_run, 100) == 2
    assert "--resume" in capsys.readouterr().err
    assert (full_run / "metrics.csv").read_bytes() == before
