"""curves.png: the oracle's and the teacher's lines on every return panel, the option set in the
title and the legend; the teacher's line is the teacher alone on the run's evaluation layouts.

tests/data/tiny_gdqn is a tiny paper-preset run (2 random evaluation layouts, the paper teacher);
the shipped paper oracle file records the paper teacher's return on each fixed layout, which its
line must give.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest

import gdqn_jax
from gdqn_jax import baselines, plots, runs
from gdqn_jax.cli import finish
from gdqn_jax.runner import RunSpec, build

GDQN = Path(__file__).parent / "data" / "tiny_gdqn"
RETURN_PANELS = ("eval_validation_return", "eval_random_return", "eval_left_return",
                 "eval_middle_return", "eval_right_return")


def _with_validation(rows):
    """The tiny run's rows as a run trained with validation layouts would write them: a
    validation curve 1000 above its evaluation curve."""
    return [{**r, "eval_validation_return": str(float(r["eval_random_return"]) + 1000.0)}
            for r in rows]


def _spec(**changes) -> RunSpec:
    spec = RunSpec.from_json(runs.read_json(GDQN / "config.json"))
    return dataclasses.replace(spec, **changes)


def test_legend_names_and_title_name_the_option_set():
    assert plots.point_labels([{"demo_weight": 10.0}], "striker") == ["striker"]
    assert plots.point_labels([{}], "gdqn") == ["gdqn"]
    grid = [{"demo_weight": 10.0, "lr_end": 1.0}, {"demo_weight": 10.0, "lr_end": 0.1}]
    assert plots.point_labels(grid, "striker") == ["lr_end=1", "lr_end=0.1"]
    assert plots.run_title("gdqn", "paper", "striker") == "gdqn, option set striker, paper preset"
    assert plots.run_title("ddqn", "si", None) == "ddqn, the CLI defaults, si preset"
    assert plots.run_title("gdqn", "paper", "sets/mine.json") == \
        "gdqn, option set mine.json, paper preset"


def test_every_return_panel_draws_the_oracle_and_the_teacher():
    rows = _with_validation(runs.read_csv(GDQN / "metrics.csv"))
    oracle = {k: (600.0 + i, "oracle (its first 64 layouts)" if i < 2 else "oracle")
              for i, k in enumerate(RETURN_PANELS)}
    teacher = {k: 300.0 + i for i, k in enumerate(RETURN_PANELS)}  # plain scores work too
    fig = plots.curves_figure(rows, labels=["striker"], title="t", oracle=oracle,
                              teacher=teacher)
    try:
        axes = fig.axes
        for i, ax in enumerate(axes[:5]):
            flat = {tuple(line.get_ydata()) for line in ax.get_lines() if len(
                set(line.get_ydata())) == 1}
            assert (600.0 + i, 600.0 + i) in flat and (300.0 + i, 300.0 + i) in flat, i
        assert len(axes[5].get_lines()) == 1  # the value panel: the curve alone
        legend = [t.get_text() for t in axes[6].get_legend().get_texts()]
        assert legend == ["striker (n=2)", "oracle (its first 64 layouts)", "teacher alone",
                          "oracle"]
    finally:
        plt.close(fig)


def _curve(ax):
    """The panel's one curve that is not a flat reference line (its y values)."""
    curves = [line.get_ydata() for line in ax.get_lines() if len(set(line.get_ydata())) > 1]
    assert len(curves) == 1
    return np.asarray(curves[0])


def test_the_headline_panel_reads_the_validation_curve_never_the_evaluation_curve():
    """The first panel, which the figure's reader chooses by, is the validation layouts' return;
    the evaluation layouts' is the second, shown only. A run without validation layouts gets a
    note in the first panel, not its evaluation curve."""
    plain = runs.read_csv(GDQN / "metrics.csv")
    fig = plots.curves_figure(_with_validation(plain), labels=["striker"])
    try:
        headline, evaluation = fig.axes[:2]
        assert "validation" in headline.get_title()
        assert "not used to choose" in evaluation.get_title()
        np.testing.assert_allclose(_curve(headline), _curve(evaluation) + 1000.0)
        ends = [int(r["env_steps"]) for r in plain if r["seed"] == "0"]
        mean = [np.mean([float(r["eval_random_return"]) for r in plain
                         if int(r["env_steps"]) == t]) for t in ends]
        np.testing.assert_allclose(_curve(evaluation), mean)
    finally:
        plt.close(fig)
    fig = plots.curves_figure(plain, labels=["striker"])
    try:
        headline = fig.axes[0]
        assert len(headline.get_lines()) == 0 and len(headline.collections) == 0
        assert [t.get_text() for t in headline.texts] == [plots.NO_VALIDATION]
        assert len(fig.axes[1].get_lines()) == 1  # the evaluation curve: shown, in its panel
    finally:
        plt.close(fig)


def test_the_oracle_guide_has_one_line_for_both():
    spec = _spec(config=_spec().config.with_settings(teacher="oracle"),
                 oracle_random={"count": 64, "best_return": 610.0, "goal_rate": 0.5})
    oracle, teacher = baselines.reference_lines(spec, program=None)
    assert teacher == {}
    assert oracle["eval_random_return"] == (610.0, "oracle (its first 64 layouts)")
    assert oracle["eval_left_return"] == (spec.oracle["left"], "oracle, the oracle teacher alone")


def test_finish_draws_the_paper_teachers_returns_and_names_the_set(tmp_path, monkeypatch):
    """finish's figure for a run built from the striker option set (its name is what the title
    and legend read): the teacher's line on the fixed layouts is the paper teacher's return
    there, as the shipped oracle file records it."""
    out = tmp_path / "run"
    out.mkdir()
    (out / "metrics.csv").write_bytes((GDQN / "metrics.csv").read_bytes())
    spec = _spec(option_set="striker", points=[{"demo_weight": 10.0}])
    drawn = {}
    monkeypatch.setattr(plots, "plot_curves", lambda rows, path, **kw: drawn.update(kw))
    finish(spec, out, {"program": build(spec)}, gif=False)
    assert drawn["title"] == "gdqn, option set striker, paper preset"
    assert drawn["labels"] == ["striker"]
    shipped = json.loads((Path(gdqn_jax.__file__).parent / "oracle" / "data" /
                          "paper_fixed.json").read_text())["layouts"]
    for e in shipped:
        key = f"eval_{e['name']}_return"
        assert drawn["oracle"][key] == (e["best_return"], "oracle")
        value, label = drawn["teacher"][key]
        assert label == "paper teacher alone"
        assert value == pytest.approx(e["teacher_return"], rel=1e-6), e["name"]
    value, _ = drawn["teacher"]["eval_random_return"]
    assert -200 < value < 700
    assert "eval_random_return" not in drawn["oracle"]  # no random-layout oracle for 2 layouts
