"""The reproduction driver: tiny DDQN and DDPG runs end to end, resuming an interrupted target,
refusing a folder that holds another run, the shipped experiment files, and the summary tables
computed by hand from synthetic metrics rows."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gdqn_jax import reproduce, runner, runs
from gdqn_jax.reproduce import (
    ExperimentError,
    load_experiment,
    max_drop,
    parse_experiment,
    run_experiment,
    summarize,
)

TINY = {"total_steps": 100, "chunk_steps": 50, "buffer_size": 100, "batch_size": 8,
        "hidden": [8], "learning_starts": 32, "num_eval_layouts": 2}
TWO_ALGOS = {
    "title": "tiny",
    "config": TINY,
    "runs": [
        {"dir": "ddqn", "algo": "ddqn", "seeds": 2,
         "points": [{"label": "DDQN_20", "target_first": 20}]},
        {"dir": "ddpg", "algo": "ddpg", "seeds": 2, "points": [{"label": "DDPG"}]},
    ],
}


class Interrupted(Exception):
    pass


@pytest.fixture(scope="module")
def interrupted_then_resumed(tmp_path_factory):
    """The tiny experiment killed right after DDPG's first checkpoint, then run again."""
    results = tmp_path_factory.mktemp("results")
    exp = parse_experiment(TWO_ALGOS, "tiny")
    real_save = runs.save_checkpoint
    calls = []

    def save_then_die(folder, state, meta):
        real_save(folder, state, meta)
        if folder.name == "ddpg":
            raise Interrupted

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(runner.runs, "save_checkpoint", save_then_die)
        with pytest.raises(Interrupted):
            run_experiment(exp, results, progress=False, log=lambda *a: None)
    before = (results / "tiny" / "ddpg" / "metrics.csv").read_text()
    real_train = runner.train_run

    def spy(spec, out, **kw):
        calls.append((out.name, kw["resume"]))
        return real_train(spec, out, **kw)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(runner, "train_run", spy)
        found = run_experiment(exp, results, progress=False, log=lambda *a: None)
    return results, found, calls, before


@pytest.mark.integration
def test_each_algorithm_runs_end_to_end(interrupted_then_resumed):
    results, *_ = interrupted_then_resumed
    for algo in ("ddqn", "ddpg"):
        rows = runs.read_csv(results / "tiny" / algo / "metrics.csv")
        assert [(r["seed"], r["env_steps"]) for r in rows] == [
            ("0", "0"), ("1", "0"), ("0", "50"), ("1", "50"), ("0", "100"), ("1", "100")]
        last = rows[-1]
        assert int(last["updates"]) == 100 - TINY["learning_starts"] + 1
        assert np.isfinite(float(last["loss"])) and np.isfinite(float(last["mean_q"]))
        assert reproduce.checkpoint_steps(results / "tiny" / algo) == 100
    cfg = runs.read_json(results / "tiny" / "ddpg" / "config.json")
    assert cfg["config"]["algo"] == "ddpg"
    assert cfg["hparams_resolved"][0]["tau"] == pytest.approx(0.005)
    # optimality against the shipped oracle, as `gdqn-jax train` reports it
    assert set(cfg["oracle"]) == {"left", "middle", "right"}
    assert all(r["optimality_mean"] != "" for r in rows)
    # the DDQN point's fixed period: 69 updates, a copy every 20
    assert runs.read_csv(results / "tiny" / "ddqn" / "metrics.csv")[-1]["target_copies"] == "3"


@pytest.mark.integration
def test_an_interrupted_target_resumes(interrupted_then_resumed):
    results, found, calls, before = interrupted_then_resumed
    # the finished run is skipped; the interrupted one resumes at its checkpoint
    assert found == {"ddqn": "done", "ddpg": "resume"}
    assert calls == [("ddpg", True)]
    after = (results / "tiny" / "ddpg" / "metrics.csv").read_text()
    assert after.startswith(before)  # the rows up to the checkpoint were kept, not re-made
    assert len(runs.read_csv(results / "tiny" / "ddpg" / "timings.csv")) == 2
    # both sessions of the interrupted run count towards its wall time
    sessions = runs.read_csv(results / "tiny" / "ddpg" / reproduce.WALL_FILE)
    assert [(r["from_step"], r["to_step"]) for r in sessions] == [("0", "50"), ("50", "100")]
    assert reproduce.folder_wall_seconds(results / "tiny" / "ddpg") == pytest.approx(
        sum(float(r["seconds"]) for r in sessions))
    # and a third invocation trains nothing
    again = run_experiment(parse_experiment(TWO_ALGOS, "tiny"), results, progress=False,
                           log=lambda *a: None)
    assert again == {"ddqn": "done", "ddpg": "done"}
    assert (results / "tiny" / "ddpg" / "metrics.csv").read_text() == after


@pytest.mark.integration
def test_a_folder_holding_another_run_is_refused(interrupted_then_resumed):
    results, *_ = interrupted_then_resumed
    other = json.loads(json.dumps(TWO_ALGOS))
    other["runs"][1]["seeds"] = 3
    with pytest.raises(ExperimentError, match="differs in seeds"):
        run_experiment(parse_experiment(other, "tiny"), results, progress=False)
    other = json.loads(json.dumps(TWO_ALGOS))
    other["config"]["batch_size"] = 4
    with pytest.raises(ExperimentError, match="config.replay.batch_size"):
        run_experiment(parse_experiment(other, "tiny"), results, progress=False)


@pytest.mark.integration
def test_summary_of_a_results_folder(interrupted_then_resumed):
    results, *_ = interrupted_then_resumed
    text = reproduce.summary_markdown(results)
    assert "| tiny/ddqn: DDQN_20 | 2 | 100 |" in text
    assert "| tiny/ddpg: DDPG | 2 | 100 |" in text


def test_the_shipped_experiments_are_valid():
    ddqn = load_experiment("fig-ddqn")
    (run,) = ddqn.runs
    assert run.algo == "ddqn" and run.seeds == [0, 1, 2, 3, 4]
    assert [p["target_first"] for p in run.points] == [200, 1000, 5000]
    assert run.labels == ["DDQN_200", "DDQN_1000", "DDQN_5000"]
    fig_all = load_experiment("fig-all")
    assert [r.algo for r in fig_all.runs] == ["gdqn", "ddqn", "ddpg"]
    abl = load_experiment("ablations").runs[0]
    switches = {(p["eps_p"] > 0, p["ou_sigma"] > 0, p["target_growth"] > 1) for p in abl.points}
    assert len(switches) == 8  # every combination of the three switches, once
    sweep = load_experiment("sweep-core")
    assert sweep.kind == "sweep" and len(sweep.runs[0].points) == 8
    assert sweep.runs[0].labels[0] == "eps_p=0.05, learning_rate=0.0001, target_growth=1.1"
    quick = load_experiment("fig-all", quick=True)
    assert all(r.config["total_steps"] == reproduce.QUICK["total_steps"] and len(r.seeds) == 2
               for r in quick.runs)
    for name in ("sweep-wide", "sweep-ddpg"):
        load_experiment(name)  # every point validates
    striker = load_experiment("ablations-striker")
    assert [r.config.get("imitation", 0) for r in striker.runs] == [0, 1, 1, 2, 2, 2, 2, 2]
    assert [r.config.get("features", "raw") for r in striker.runs] == [
        "raw", "raw", "aim", "aim", "aim", "aim", "aim", "advice"]
    last = striker.runs[-1].spec()
    assert last.config.network.hidden == (256, 256) and last.points == [{"demo_weight": 10.0}]
    # the last row is the striker option set, setting for setting
    from gdqn_jax.agents.option_sets import option_set
    recipe = option_set("advice")
    assert all(last.config.settings()[k] == (tuple(v) if isinstance(v, list) else v)
               for k, v in recipe["config"].items())
    assert last.points == [recipe["hparams"]]
    # quick: a chunk of whole scan steps of the 16 tables, three chunks
    q = load_experiment("ablations-striker", quick=True).runs[0].config
    assert (q["chunk_steps"], q["total_steps"], q["buffer_size"]) == (1008, 3024, 10000)
    with pytest.raises(ExperimentError, match="no experiment"):
        load_experiment("fig-nothing")
    bad = {**TWO_ALGOS, "runs": [{"algo": "ddpg", "points": [{"tau": 2.0}]}]}
    with pytest.raises(ValueError, match="tau"):
        parse_experiment(bad, "bad")
    with pytest.raises(ExperimentError, match="unknown key"):
        parse_experiment({**TWO_ALGOS, "runs": [{"algo": "ddpg", "seed": 3}]}, "bad")


def _row(point, seed, step, rnd, fixed, goal, fixed_goal, q=0.0, strike=(1, 1, 1), val=None):
    row = {"point": point, "seed": seed, "env_steps": step, "eval_random_return": rnd,
           "eval_random_goal_rate": goal, "mean_q": q}
    if val is not None:  # a run trained with validation layouts
        row["eval_validation_return"] = val
    for name, ret, g, hit in zip(("left", "middle", "right"), fixed, fixed_goal, strike,
                                 strict=True):
        row[f"eval_{name}_return"] = ret
        row[f"eval_{name}_goal"] = g
        row[f"eval_{name}_strike"] = hit
    return row


def test_summary_matches_hand_computed_values():
    rows = [
        # point 0, seed 0: random return -75, 100, 40 (validation 0, 90, 60); seed 1: -75, 20,
        # 60 (validation 0, 50, 10)
        _row(0, 0, 0, -75, (-75, -75, -75), 0.0, (0, 0, 0), q=0.0, val=0),
        _row(0, 0, 50, 100, (300, 0, -60), 0.5, (1, 0, 0), q=10.0, strike=(1, 1, 0), val=90),
        _row(0, 0, 100, 40, (30, 60, 90), 0.25, (1, 1, 0), q=4.0, val=60),
        _row(0, 1, 0, -75, (-75, -75, -75), 0.0, (0, 0, 0), q=0.0, val=0),
        _row(0, 1, 50, 20, (0, 0, 0), 0.0, (0, 0, 0), q=2.0, strike=(0, 0, 0), val=50),
        _row(0, 1, 100, 60, (60, 60, 60), 0.75, (1, 1, 1), q=8.0, val=10),
        # point 1, one seed (7), evaluated as strings, as read back from metrics.csv, trained
        # without validation layouts
        *[{k: str(v) for k, v in _row(1, 7, s, r, (r, r, r), 0.0, (0, 0, 0)).items()}
          for s, r in ((0, -75), (50, -10), (100, -75))],
    ]
    e0, e1 = summarize(rows, ["A", "B"])
    assert (e0["label"], e0["seeds"], e0["env_steps"]) == ("A", 2, 100)
    # final 40, 60; best 100, 60 (mean and sample sd)
    assert e0["random_return_final_mean"] == pytest.approx(50.0)
    assert e0["random_return_final_sd"] == pytest.approx(np.sqrt(200.0))
    assert e0["random_return_best_mean"] == pytest.approx(80.0)
    assert e0["random_return_best_sd"] == pytest.approx(np.sqrt(800.0))
    # fixed: the mean over the three layouts; final 60 and 60, best max(-75, 80, 60) = 80, 60
    assert e0["fixed_return_final_mean"] == pytest.approx(60.0)
    assert e0["fixed_return_final_sd"] == pytest.approx(0.0)
    assert e0["fixed_return_best_mean"] == pytest.approx(70.0)
    assert e0["fixed_goal_final_mean"] == pytest.approx((2 / 3 + 1) / 2)
    assert e0["fixed_goal_best_mean"] == pytest.approx((2 / 3 + 1) / 2)
    assert e0["random_goal_final_mean"] == pytest.approx(0.5)
    assert e0["random_goal_best_mean"] == pytest.approx(0.625)
    # drops, read off the validation curve (the evaluation curve's would be 60 and 0): seed 0
    # falls 90 -> 60 (30), seed 1 50 -> 10 (40)
    assert e0["drop_mean"] == pytest.approx(35.0)
    assert e0["drop_sd"] == pytest.approx(np.sqrt(50.0))
    # average value: last 4 and 8; swing over the second half (evaluations 1 and 2): 6 and 6
    assert e0["q_final_mean"] == pytest.approx(6.0)
    assert e0["q_swing_mean"] == pytest.approx(6.0)
    # stalls over the second half (evaluations 1 and 2): seed 0 misses 1 of 6, seed 1 3 of 6
    assert e0["stall_mean"] == pytest.approx((1 / 6 + 1 / 2) / 2)
    assert e0["stall_sd"] == pytest.approx(np.std([1 / 6, 1 / 2], ddof=1))
    assert (e1["label"], e1["seeds"]) == ("B", 1)
    assert e1["random_return_final_mean"] == -75.0 and e1["random_return_final_sd"] == 0.0
    # no validation curve: no drop (the evaluation curve's, 65, is not read instead)
    assert e1["random_return_best_mean"] == -10.0 and np.isnan(e1["drop_mean"])
    cells = reproduce.table_cells(e0, "A", 3725.0, 5)
    assert cells[:6] == ["A", "2", "100", "1h02m (5 runs)", "50.0 ± 14.1", "80.0 ± 28.3"]
    assert cells[-2:] == ["35.0 ± 7.1", "0.33 ± 0.24"]
    assert reproduce.table_cells(e1, "B", 60.0, 1)[-2] == "–"


def test_max_drop_and_wall_time():
    assert max_drop([1, 5, 2, 7, 0, 3]) == 7.0  # 7 -> 0
    assert max_drop([1, 2, 3]) == 0.0
    timings = [{"chunk_seconds": "10.5", "eval_seconds": "0.5"},
               {"chunk_seconds": "4.0", "eval_seconds": "1.0"}]
    assert reproduce.wall_seconds(timings) == 16.0


@pytest.mark.parametrize("validation", [True, False])
def test_sweep_table_is_ranked_by_the_validation_curve_never_the_evaluation_curve(tmp_path,
                                                                                 validation):
    """Point 1 has the better evaluation return, point 0 the better validation return: the
    table ranks by validation; a sweep without a validation curve keeps the points' order."""
    from gdqn_jax.agents.gdqn import TrainConfig

    points = [{"learning_rate": 1e-4}, {"learning_rate": 1e-3}]
    spec = runner.RunSpec(TrainConfig.from_settings(total_steps=100, chunk_steps=50), points, [0])
    runs.write_json(tmp_path / "config.json", spec.to_json())
    rows = [_row(0, 0, 100, -20, (0, 0, 0), 0, (0, 0, 0), val=50 if validation else None),
            _row(1, 0, 100, 35, (0, 0, 0), 0, (0, 0, 0), val=10 if validation else None)]
    runs.write_csv(tmp_path / "metrics.csv", rows, list(rows[0]))
    runs.write_csv(tmp_path / "timings.csv", [{"chunk_seconds": 3, "eval_seconds": 1}],
                 ["chunk_seconds", "eval_seconds"])
    path = reproduce.write_sweep_summary(tmp_path, ["lr=1e-4", "lr=1e-3"])
    lines = path.read_text().splitlines()
    assert lines[0].startswith("| learning_rate | run |")
    assert lines[2].startswith("| 0.0001 | lr=1e-4 |") and lines[3].startswith("| 0.001 |")
    table = runs.read_csv(tmp_path / "summary.csv")
    assert [r["label"] for r in table] == ["lr=1e-4", "lr=1e-3"]


def test_records_print_named_values_as_lines_or_a_markdown_table():
    from gdqn_jax.reproduce import records

    rows = [{"run": "a", "opt": 0.97349, "n": 3}, {"run": "b", "opt": 1.0, "n": 12}]
    assert records(["run", "opt"], rows) == "run=a  opt=0.973\nrun=b  opt=1.000"
    assert records(["run", "n"], rows, as_markdown=True) == (
        "| run | n |\n|---|---|\n| a | 3 |\n| b | 12 |")
