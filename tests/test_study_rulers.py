"""experiments/study.py's time-to-target and stability figures read the validation curve only:
a run whose evaluation curve reaches the target first is timed on its validation curve, and a
run without validation layouts gets '-' (the evaluation curve never stands in)."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

import pytest

from gdqn_jax import runs

EXPERIMENTS = Path(__file__).parents[1] / "experiments"


@pytest.fixture(scope="module")
def study():
    sys.path.insert(0, str(EXPERIMENTS))
    try:
        yield importlib.import_module("study")
    finally:
        sys.path.remove(str(EXPERIMENTS))


def _run(folder: Path, validation: bool) -> Path:
    """Seed 0 at steps 100, ..., 800: the evaluation curve reaches 0.95 at 100, and over the
    last quarter (the last two evaluations) falls by half; the validation curve reaches 0.95 at
    300, and over the last quarter falls by a tenth."""
    folder.mkdir()
    rnd = [0.96, 0.97, 0.5, 0.5, 0.5, 0.5, 0.96, 0.48]
    val = [0.5, 0.9, 1.0, 0.9, 0.9, 0.9, 1.0, 0.9]
    rows = []
    steps = [100 * (i + 1) for i in range(8)]
    for i, step in enumerate(steps):
        row = {"point": 0, "seed": 0, "env_steps": step, "episodes": i,
               "optimality_random": rnd[i], "eval_oracle_set_goal_rate": 0.5,
               "eval_random_goal_rate": 0.5,
               **{f"optimality_{n}": 0.9 for n in ("left", "middle", "right")},
               **{f"eval_{n}_goal": 1.0 for n in ("left", "middle", "right")}}
        if validation:
            row["optimality_validation"] = val[i]
        rows.append(row)
    runs.write_csv(folder / "metrics.csv", rows, list(rows[0]))
    runs.write_csv(folder / "timings.csv", [{"env_steps": s, "chunk_seconds": 10}
                                            for s in steps],
                   ["env_steps", "chunk_seconds"])
    return folder


def test_time_to_reads_the_validation_curve(study, tmp_path):
    assert study.time_to(_run(tmp_path / "v", True), 0) == (300, 30.0, "validation")


def test_time_to_gives_a_dash_without_a_validation_curve(study, tmp_path):
    assert study.time_to(_run(tmp_path / "e", False), 0) == (None, None, "-")


@pytest.mark.parametrize("validation", [True, False])
def test_final_rows_fall_is_the_validation_curves(study, tmp_path, capsys, validation):
    """`fall` is the validation curve's over the last quarter (0.1 of its best there; the
    evaluation curve's would be 0.5), '-' without one, as is the step it reached 0.95."""
    run = _run(tmp_path / "r", validation)
    study.cmd_final_rows(type("Args", (), {"runs": [str(run)]})())
    row = capsys.readouterr().out.strip().splitlines()[-1].split(" | ")
    fall, reached = row[9], row[10]
    if validation:
        assert (fall, reached) == ("0.100", "300")
    else:
        assert (fall, reached) == ("-", "-")
