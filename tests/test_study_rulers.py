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
    """Seed 0 at steps 100, 200, 300, 400: the evaluation curve reaches 0.95 at 100 and falls by
    half; the validation curve reaches 0.95 at 300 and falls by a tenth."""
    folder.mkdir()
    rnd = [0.96, 0.97, 0.5, 0.5]
    val = [0.5, 0.9, 1.0, 0.9]
    rows = []
    for i, step in enumerate((100, 200, 300, 400)):
        row = {"point": 0, "seed": 0, "env_steps": step, "optimality_random": rnd[i]}
        if validation:
            row["optimality_validation"] = val[i]
        rows.append(row)
    runs.write_csv(folder / "metrics.csv", rows, list(rows[0]))
    runs.write_csv(folder / "timings.csv", [{"env_steps": s, "chunk_seconds": 10}
                                            for s in (100, 200, 300, 400)],
                   ["env_steps", "chunk_seconds"])
    return folder


def test_time_to_reads_the_validation_curve(study, tmp_path):
    assert study.time_to(_run(tmp_path / "v", True), 0) == (300, 30.0, "validation")


def test_time_to_gives_a_dash_without_a_validation_curve(study, tmp_path):
    assert study.time_to(_run(tmp_path / "e", False), 0) == (None, None, "-")
