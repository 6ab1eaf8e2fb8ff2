"""The paper's experiments as named, resumable batches, and the tables made from their results.

An experiment (a JSON file under gdqn_jax/configs/experiments/, shipped in the wheel, or a sweep
grid under its sweeps/) is a list of runs, one per algorithm; each run is ONE vmapped program
over its points (hyper-parameter sets) x seeds and writes one run folder (config.json,
metrics.csv, timings.csv, checkpoint):

    {"title": "...", "config": {"total_steps": 200000, "chunk_steps": 5000},
     "runs": [{"dir": ".", "algo": "ddqn", "seeds": 5,
               "points": [{"label": "DDQN_200", "target_first": 200}, ...]}]}

A sweep file gives a grid instead of points, {"algo": ..., "seeds": ..., "grid": {name: [values]},
"fixed": {name: value}}, and becomes one run of the cartesian product.

`run_experiment` trains each run, resuming from its checkpoint when the folder holds one (a
target that was interrupted and re-run picks up at its last chunk), skipping a finished run, and
refusing a folder that holds a different run. `--quick` (QUICK=1) shrinks every run for a smoke
check and writes under a separate results root, so it never mixes with the full runs.

The tables read only the results folders: `summarize` reduces metrics rows to final and best
scores per label (mean and spread over seeds), `summary_markdown` writes results/summary.md.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import os
import platform
import time
from pathlib import Path
from typing import Any

import chex
import msgpack
import numpy as np

from gdqn_jax import runner, runs
from gdqn_jax.agents.config import read_distill_steps
from gdqn_jax.agents.gdqn import TrainConfig
from gdqn_jax.agents.registry import algo_module
from gdqn_jax.runner import (
    RunSpec,
    default_oracle,
    default_oracle_random,
    default_oracle_validation,
    final_table,
)

# shipped in the wheel (package data), beside the option sets
EXPERIMENTS_DIR = Path(__file__).resolve().parent / "configs" / "experiments"
EXPERIMENT_FILE = "experiment.json"  # the resolved definition, written into the results folder
WALL_FILE = "wall.csv"  # the driver's wall-clock time per session of a run folder
# The sizes of a QUICK=1 smoke run: every program compiles and runs a few chunks.
QUICK = dict(total_steps=3000, chunk_steps=1000, buffer_size=10_000, learning_starts=500,
             num_eval_layouts=32, max_seeds=2)
FIXED = ("left", "middle", "right")
# what experiments/figures.py can draw for an experiment
FIGURES = ("curves", "finals", "profiles", "gifs")


class ExperimentError(ValueError):
    pass


# ----------------------------------------------------------------------------------------------
# experiment definitions


@dataclasses.dataclass
class Run:
    """One program of an experiment: an algorithm, its points (label -> hparams) and seeds."""

    dir: str  # relative to the experiment's results folder ("." for the folder itself)
    algo: str
    labels: list[str]
    points: list[dict[str, float]]
    seeds: list[int]
    config: dict[str, Any]  # TrainConfig fields (total_steps included)

    def spec(self):
        cfg = dict(self.config)
        if "hidden" in cfg:
            cfg["hidden"] = tuple(cfg["hidden"])
        if "env_overrides" in cfg:
            cfg["env_overrides"] = tuple(sorted((k, float(v))
                                                for k, v in dict(cfg["env_overrides"]).items()))
        config = TrainConfig.from_settings(algo=self.algo, **cfg)
        points, loss = read_distill_steps(self.points, config.loop.total_steps)
        config = (config.with_settings(loss=loss) if loss else config).validate()
        # the shipped oracle, as `gdqn-jax train` uses it: metrics.csv gains the optimality columns
        return RunSpec(config, points, list(self.seeds),
                       oracle=default_oracle(config),
                       oracle_random=default_oracle_random(config),
                       oracle_validation=default_oracle_validation(config))


@dataclasses.dataclass
class Experiment:
    name: str
    title: str
    runs: list[Run]
    kind: str = "experiment"  # or "sweep"
    quick: bool = False
    figures: list[str] = dataclasses.field(default_factory=lambda: ["curves"])

    def to_json(self) -> dict:
        return {"name": self.name, "title": self.title, "kind": self.kind, "quick": self.quick,
                "figures": self.figures, "runs": [dataclasses.asdict(r) for r in self.runs]}

    @staticmethod
    def from_json(obj: dict) -> Experiment:
        return Experiment(obj["name"], obj["title"], [Run(**r) for r in obj["runs"]],
                          obj.get("kind", "experiment"), obj.get("quick", False),
                          list(obj.get("figures", ["curves"])))


def experiment_path(name: str, root: Path | str = EXPERIMENTS_DIR) -> Path:
    """`fig-ddqn` -> configs/experiments/fig-ddqn.json; `sweep-NAME` or `sweep:NAME` ->
    configs/experiments/sweeps/NAME.json."""
    root = Path(root)
    for prefix in ("sweep-", "sweep:"):
        if name.startswith(prefix):
            path = root / "sweeps" / f"{name[len(prefix):]}.json"
            break
    else:
        path = root / f"{name}.json"
    if not path.is_file():
        known = sorted(p.stem for p in root.glob("*.json"))
        sweeps = sorted(f"sweep-{p.stem}" for p in (root / "sweeps").glob("*.json"))
        raise ExperimentError(f"no experiment {name!r} ({path} is missing); known: "
                              f"{known + sweeps}")
    return path


def results_name(name: str) -> str:
    return name.replace("sweep:", "sweep-")


def _label(point: dict[str, float]) -> str:
    return ", ".join(f"{k}={v:g}" for k, v in sorted(point.items())) or "defaults"


TOP_KEYS = {"title", "config", "runs", "figures", "grid", "fixed", "algo", "seeds"}
RUN_KEYS = {"dir", "algo", "seeds", "points", "config", "label"}


def _known_keys(obj: dict, known: set[str], where: str) -> None:
    unknown = sorted(set(obj) - known)
    if unknown:
        raise ExperimentError(f"{where}: unknown key(s) {unknown}; known: {sorted(known)}")


def parse_experiment(obj: dict, name: str, quick: bool = False) -> Experiment:
    """The definition (an experiment or a sweep grid) as runs of resolved points and configs."""
    _known_keys(obj, TOP_KEYS, name)
    shared = dict(obj.get("config", {}))
    if "grid" in obj:  # a named sweep: one run over the cartesian product
        grid = obj["grid"]
        if not grid or not all(isinstance(v, list) and v for v in grid.values()):
            raise ExperimentError(f"{name}: 'grid' must map names to non-empty lists")
        names = sorted(grid)
        points = [{**obj.get("fixed", {}), **dict(zip(names, combo, strict=True))}
                  for combo in itertools.product(*(grid[n] for n in names))]
        labels = [", ".join(f"{n}={p[n]:g}" for n in names) for p in points]
        runs_json = [{"dir": ".", "algo": obj["algo"], "seeds": obj.get("seeds", 1),
                      "points": [{"label": lab, **p} for lab, p in zip(labels, points,
                                                                     strict=True)]}]
        kind = "sweep"
    else:
        runs_json = obj["runs"]
        kind = "experiment"
    runs = []
    for r in runs_json:
        _known_keys(r, RUN_KEYS, f"{name}: a run")
        config = {**shared, **r.get("config", {})}
        seeds = r.get("seeds", 1)
        seed_list = list(range(seeds)) if isinstance(seeds, int) else list(seeds)
        raw = r.get("points") or [{"label": r.get("label", r["algo"])}]
        labels = [p.get("label") or _label({k: v for k, v in p.items() if k != "label"})
                  for p in raw]
        points = [{k: float(v) for k, v in p.items() if k != "label"} for p in raw]
        if len(set(labels)) != len(labels):
            raise ExperimentError(f"{name}: duplicate point labels {labels}")
        if quick:
            config.update({k: v for k, v in QUICK.items() if k != "max_seeds"})
            seed_list = seed_list[: QUICK["max_seeds"]]
            n = int(config.get("num_envs", 1))
            if n > 1:  # a chunk and the buffer hold whole steps of every table
                chunk = -(-config["chunk_steps"] // n) * n
                config.update(chunk_steps=chunk, total_steps=3 * chunk,
                              buffer_size=config["buffer_size"] // n * n)
        runs.append(Run(dir=r.get("dir", r["algo"]), algo=r["algo"], labels=labels,
                        points=points, seeds=seed_list, config=config))
    dirs = [r.dir for r in runs]
    if len(set(dirs)) != len(dirs) or ("." in dirs and len(dirs) > 1):
        raise ExperimentError(f"{name}: run folders must be distinct, got {dirs}")
    figures = list(obj.get("figures", ["curves", "finals"] if kind == "sweep" else ["curves"]))
    unknown = sorted(set(figures) - set(FIGURES))
    if unknown:
        raise ExperimentError(f"{name}: unknown figures {unknown}; choose from {list(FIGURES)}")
    exp = Experiment(name=results_name(name), title=obj.get("title", name), runs=runs, kind=kind,
                     quick=quick, figures=figures)
    for run in exp.runs:  # validate everything on the host before anything trains
        spec = run.spec()
        for p in spec.points:
            algo_module(run.algo).make_hparams(run.algo, **p)
    return exp


def load_experiment(name: str, quick: bool = False,
                    root: Path | str = EXPERIMENTS_DIR) -> Experiment:
    path = experiment_path(name, root)
    try:
        obj = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ExperimentError(f"{path}: not valid JSON ({err})") from None
    return parse_experiment(obj, name, quick)


# ----------------------------------------------------------------------------------------------
# running


def checkpoint_steps(folder: Path | str) -> int | None:
    """The env step of the folder's checkpoint (its metadata only), None if there is none."""
    path = Path(folder) / runs.CHECKPOINT
    if not path.is_file():
        return None
    blob = path.read_bytes()
    if not blob.startswith(runs.MAGIC):
        raise runs.RunFolderError(f"{path}: not a gdqn_jax checkpoint")
    try:
        record = msgpack.unpackb(blob[len(runs.MAGIC):], raw=False)
        return int(json.loads(record["meta"])["env_steps"])
    except Exception as err:
        raise runs.RunFolderError(f"{path}: damaged checkpoint ({err})") from None


def _comparable(spec_json: dict) -> dict:
    """A run's spec less its length (a longer run of the same spec resumes it)."""
    cfg = dict(spec_json["config"])
    cfg.pop("total_steps", None)
    if isinstance(cfg.get("loop"), dict):  # the nested settings: the length is loop's
        cfg["loop"] = {k: v for k, v in cfg["loop"].items() if k != "total_steps"}
    return {"config": cfg, "points": spec_json["points"], "seeds": spec_json["seeds"]}


def run_state(run: Run, folder: Path) -> tuple[str, int]:
    """('new' | 'resume' | 'done', steps in the checkpoint) for a run and its folder."""
    steps = checkpoint_steps(folder)
    if steps is None:
        return "new", 0
    stored = RunSpec.from_json(runs.read_json(folder / "config.json")).to_json()
    wanted = run.spec().to_json()
    if _comparable(stored) != _comparable(wanted):
        diff = [k for k in ("points", "seeds") if stored[k] != wanted[k]]
        for k, want in wanted["config"].items():  # a settings group: the names within it
            have = stored["config"].get(k)
            if k == "total_steps" or have == want:
                continue
            if isinstance(want, dict) and isinstance(have, dict):
                diff += [f"config.{k}.{n}" for n in want
                         if not (k == "loop" and n == "total_steps") and have.get(n) != want[n]]
            else:
                diff.append(f"config.{k}")
        raise ExperimentError(
            f"{folder} holds a different run (it differs in {', '.join(diff)}); move it away, "
            "or write to another results folder")
    return ("done" if steps >= run.spec().config.loop.total_steps else "resume"), steps


def run_experiment(exp: Experiment, results: Path | str, *, progress: bool = True,
                   log=print) -> dict[str, str]:
    """Train every run of `exp` under results/<exp.name>/, resuming interrupted runs.

    Returns {run dir: 'new' | 'resume' | 'done'} (what was found before training)."""
    out = Path(results) / exp.name
    # check every folder first: a mismatch is an error before anything trains
    states = {run.dir: run_state(run, out / run.dir) for run in exp.runs}
    runs.write_json(out / EXPERIMENT_FILE, exp.to_json())
    found = {}
    for run in exp.runs:
        folder = out / run.dir
        state, steps = states[run.dir]
        found[run.dir] = state
        spec = run.spec()
        if state == "resume":  # keep the oracle the folder started with: one ruler per file
            stored = runs.read_json(folder / "config.json")
            spec = dataclasses.replace(spec, oracle=stored.get("oracle"),
                                       oracle_random=stored.get("oracle_random"),
                                       oracle_validation=stored.get("oracle_validation"))
        where = f"{exp.name}/{run.dir}" if run.dir != "." else exp.name
        b = len(spec.batch)
        if state == "done":
            log(f"[{where}] finished ({steps} steps), skipped")
            continue
        log(f"[{where}] {run.algo}: {len(spec.points)} point(s) x {len(spec.seeds)} seed(s) = "
            f"{b} runs of {spec.config.loop.total_steps} steps in one program"
            + (f", resuming at step {steps}" if state == "resume" else ""))
        # runner.build guards its chunk with chex.assert_max_traces, whose counter is keyed by
        # the call site: a second run of one process must start it afresh.
        chex.clear_trace_counter()
        started, t0 = time.strftime("%Y-%m-%dT%H:%M:%S"), time.perf_counter()
        try:
            result = runner.train_run(spec, folder, resume=state == "resume",
                                      progress=progress, log=log)
        finally:
            # every session, an interrupted one too (build, compilation and checkpoints
            # included), so a resumed run's wall time is the sum of its sessions
            sessions = runs.read_csv(folder / WALL_FILE) if state == "resume" else []
            sessions.append({"started": started, "seconds": round(time.perf_counter() - t0, 2),
                             "from_step": steps, "to_step": checkpoint_steps(folder) or 0})
            runs.write_csv(folder / WALL_FILE, sessions,
                         ["started", "seconds", "from_step", "to_step"])
        log(final_table(result["rows"], spec))
    return found


# ----------------------------------------------------------------------------------------------
# tables (from results folders only)


def _f(r: dict, key: str) -> float:
    v = r.get(key, "")
    return float("nan") if v in ("", None) else float(v)


def _fixed(r: dict, what: str) -> float:
    return float(np.mean([_f(r, f"eval_{n}_{what}") for n in FIXED]))


# name -> function of one metrics row: the scores the table reports
SCORES = {
    "random_return": lambda r: _f(r, "eval_random_return"),
    "random_goal": lambda r: _f(r, "eval_random_goal_rate"),
    "fixed_return": lambda r: _fixed(r, "return"),  # mean over the left, middle, right layouts
    "fixed_goal": lambda r: _fixed(r, "goal"),
}
# the curve the stability figures read: the validation layouts' return (the evaluation curve is
# reported, never used to choose); a run without validation layouts has none
VALIDATION_RETURN = "eval_validation_return"


def max_drop(values) -> float:
    """The largest fall from the running best: max_t (max_{s <= t} v_s - v_t), >= 0."""
    v = np.asarray(values, np.float64)
    if v.size == 0:
        return float("nan")
    return float(np.max(np.maximum.accumulate(v) - v))


def _mean_sd(xs) -> tuple[float, float]:
    xs = np.asarray(xs, np.float64)
    return float(np.mean(xs)), float(np.std(xs, ddof=1)) if xs.size > 1 else 0.0


def summarize(rows: list[dict], labels: list[str] | None = None) -> list[dict]:
    """Final and best scores per point, as mean and sample standard deviation over seeds.

    For each seed of a point: `final` is the score at its last evaluation, `best` its largest
    score over all evaluations (each score on its own), `drop` the largest fall of the
    validation-layout return from its running best (`max_drop`; nan where the run has no
    validation curve: the evaluation curve is not read instead), `q_final` the last average
    value and `q_swing` its range (max - min) over the second half of the evaluations, and
    `stall` the fraction of fixed-layout evaluations in that second half where the greedy
    policy never touched the puck (the paper's collapse: the mallet dithers in place and the
    episode pays its whole time penalty). Evaluations at env step 0 count (the untrained
    network). Returns one dict per point (in point order) with keys label, point, seeds,
    env_steps and
    <score>_<final|best>_<mean|sd>, drop_<mean|sd>, q_final_<mean|sd>, q_swing_<mean|sd>,
    stall_<mean|sd>."""
    by_point: dict[int, dict[int, list[dict]]] = {}
    for r in rows:
        by_point.setdefault(int(r["point"]), {}).setdefault(int(r["seed"]), []).append(r)
    out = []
    for p in sorted(by_point):
        seeds = by_point[p]
        entry: dict[str, Any] = {"point": p, "label": labels[p] if labels else f"point {p}",
                                 "seeds": len(seeds)}
        series = {s: sorted(rs, key=lambda r: int(r["env_steps"])) for s, rs in seeds.items()}
        entry["env_steps"] = int(min(int(rs[-1]["env_steps"]) for rs in series.values()))
        for name, score in SCORES.items():
            finals = [score(rs[-1]) for rs in series.values()]
            bests = [max(score(r) for r in rs) for rs in series.values()]
            for what, xs in (("final", finals), ("best", bests)):
                m, sd = _mean_sd(xs)
                entry[f"{name}_{what}_mean"], entry[f"{name}_{what}_sd"] = m, sd
        drops = [max_drop([_f(r, VALIDATION_RETURN) for r in rs]) for rs in series.values()]
        # what a sweep's points are ranked by (nan without a validation curve)
        entry["validation_return_final_mean"], _ = _mean_sd(
            [_f(rs[-1], VALIDATION_RETURN) for rs in series.values()])
        entry["drop_mean"], entry["drop_sd"] = _mean_sd(drops)
        # the average value (mean Q): where it ends, and how far it moves over the second half
        q = [[_f(r, "mean_q" if "mean_q" in r else "mean_logit") for r in rs]
             for rs in series.values()]
        entry["q_final_mean"], entry["q_final_sd"] = _mean_sd([v[-1] for v in q])
        swings = [max(v[len(v) // 2:]) - min(v[len(v) // 2:]) for v in q]
        entry["q_swing_mean"], entry["q_swing_sd"] = _mean_sd(swings)
        stalls = [1.0 - float(np.mean([_fixed(r, "strike") for r in rs[len(rs) // 2:]]))
                  for rs in series.values()]
        entry["stall_mean"], entry["stall_sd"] = _mean_sd(stalls)
        out.append(entry)
    return out


def wall_seconds(timings: list[dict]) -> float:
    """Training plus evaluation time (compilation included) from timings.csv rows."""
    return float(sum(_f(t, "chunk_seconds") + _f(t, "eval_seconds") for t in timings))


def folder_wall_seconds(folder: Path) -> float:
    """The run folder's wall time: the driver's sessions (wall.csv: everything, checkpoint
    writes included) where it has them, else training plus evaluation from timings.csv."""
    sessions = runs.read_csv(Path(folder) / WALL_FILE)
    if sessions:
        return float(sum(_f(r, "seconds") for r in sessions))
    return wall_seconds(runs.read_csv(Path(folder) / "timings.csv"))


def _pm(m: float, sd: float, digits: int) -> str:
    if math.isnan(m):
        return "–"
    return f"{m:.{digits}f} ± {sd:.{digits}f}"


def _hms(seconds: float) -> str:
    seconds = int(round(seconds))
    h, rest = divmod(seconds, 3600)
    return f"{h}h{rest // 60:02d}m" if h else f"{rest // 60}m{rest % 60:02d}s"


TABLE_HEAD = ["run", "seeds", "env steps / seed", "program wall time",
              "random return final", "random return best", "random goal final",
              "random goal best", "fixed return final", "fixed return best", "fixed goal final",
              "fixed goal best", "largest drop", "fixed stalls (2nd half)"]


def table_cells(entry: dict, run_name: str, wall: float, batch: int) -> list[str]:
    cells = [run_name, str(entry["seeds"]), f"{entry['env_steps']:,}",
             f"{_hms(wall)} ({batch} runs)"]
    for name in SCORES:
        digits = 2 if name.endswith("goal") else 1
        for what in ("final", "best"):
            cells.append(_pm(entry[f"{name}_{what}_mean"], entry[f"{name}_{what}_sd"], digits))
    cells.append(_pm(entry["drop_mean"], entry["drop_sd"], 1))
    cells.append(_pm(entry["stall_mean"], entry["stall_sd"], 2))
    return cells


def markdown(head: list[str], body: list[list[str]]) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in body]
    return "\n".join(lines)


def cell(value) -> str:
    """A table cell: a float to 3 decimals, anything else as str."""
    return f"{value:.3f}" if isinstance(value, float) else str(value)


def records(cols: list[str], rows: list[dict], as_markdown: bool = False) -> str:
    """Rows of named values (floats to 3 decimals): a markdown table, or one `name=value` line
    per row (the experiment scripts' two outputs)."""
    if as_markdown:
        return markdown(cols, [[cell(r[c]) for c in cols] for r in rows])
    return "\n".join("  ".join(f"{c}={cell(r[c])}" for c in cols) for r in rows)


def find_runs(results: Path | str) -> list[tuple[str, str, Path, list[str]]]:
    """(experiment name, run dir, folder, labels) of every run under results (via experiment.json;
    a bare run folder without one gets labels from its points)."""
    results = Path(results)
    found = []
    for exp_file in sorted(results.glob(f"*/{EXPERIMENT_FILE}")):
        exp = Experiment.from_json(runs.read_json(exp_file))
        for run in exp.runs:
            folder = exp_file.parent / run.dir
            if (folder / "metrics.csv").is_file():
                found.append((exp.name, run.dir, folder.resolve(), run.labels))
    for cfg in sorted(results.glob("*/config.json")):
        if not (cfg.parent / EXPERIMENT_FILE).is_file() and (cfg.parent / "metrics.csv").is_file():
            spec = RunSpec.from_json(runs.read_json(cfg))
            found.append((cfg.parent.name, ".", cfg.parent.resolve(),
                          [_label(p) if p else spec.config.algo for p in spec.points]))
    return found


def run_table(folder: Path, labels: list[str], prefix: str = "") -> tuple[list[dict], list]:
    """(summaries, markdown rows) of one run folder."""
    rows = runs.read_csv(folder / "metrics.csv")
    spec = RunSpec.from_json(runs.read_json(folder / "config.json"))
    wall = folder_wall_seconds(folder)
    entries = summarize(rows, labels)
    body = [table_cells(e, prefix + e["label"], wall, len(spec.batch)) for e in entries]
    return entries, body


def sweep_table(folder: Path, labels: list[str]) -> tuple[str, list[dict]]:
    """A sweep's table (markdown) and CSV rows: one per point, its hyper-parameters as columns,
    ranked by the final validation-layout return (best first); a sweep without a validation
    curve keeps its points' order (the evaluation layouts' return is reported, never used to
    choose)."""
    spec = RunSpec.from_json(runs.read_json(folder / "config.json"))
    entries, body = run_table(folder, labels)
    names = sorted({k for p in spec.points for k in p})
    validation = [e["validation_return_final_mean"] for e in entries]
    order = list(range(len(entries)))
    if not any(math.isnan(v) for v in validation):
        order.sort(key=lambda i: -validation[i])
    head = names + TABLE_HEAD
    md_body = [[f"{spec.points[entries[i]['point']].get(n, float('nan')):g}" for n in names]
               + body[i] for i in order]
    csv_rows = [{**{n: spec.points[entries[i]["point"]].get(n) for n in names}, **entries[i]}
                for i in order]
    return markdown(head, md_body), csv_rows


def write_sweep_summary(folder: Path | str, labels: list[str]) -> Path:
    folder = Path(folder)
    md, csv_rows = sweep_table(folder, labels)
    runs.atomic_write_text(folder / "summary.md", md + "\n")
    runs.write_csv(folder / "summary.csv", csv_rows, list(csv_rows[0]))
    return folder / "summary.md"


def machine_line(folder: Path) -> str:
    cfg = runs.read_json(folder / "config.json")
    v = cfg.get("versions", {})
    return (f"{platform.machine()} {platform.system()}, {os.cpu_count()} CPU cores, "
            f"python {v.get('python', '?')}, jax {v.get('jax', '?')}")


def summary_markdown(results: Path | str) -> str:
    """results/summary.md: every run found under `results`, one table row per point."""
    runs = find_runs(results)
    if not runs:
        raise ExperimentError(f"{results}: no results folders (run an experiment first)")
    body = []
    facts = []
    for exp_name, run_dir, folder, labels in runs:
        name = exp_name if run_dir == "." else f"{exp_name}/{run_dir}"
        entries, rows = run_table(folder, labels, prefix=f"{name}: ")
        body += rows
        if not exp_name.startswith("sweep-"):  # a sweep's own summary.md has its points
            facts += [_facts(name, e, folder) for e in entries]
    text = [
        "# Results summary",
        "",
        f"Generated from the results folders under `{results}` (machine: "
        f"{machine_line(runs[0][2])}).",
        "",
        "Scores are the greedy policy's return and goal rate, on 256 random layouts and on the "
        "three fixed layouts (their mean), as mean ± sample sd over seeds. *final*: at the last "
        "evaluation; *best*: the largest value over the run (per seed, then averaged); "
        "*largest drop*: the largest fall of the validation-layout return from its running "
        "best (– where a run has no validation curve; the random evaluation layouts' return is "
        "not read instead); "
        "*fixed stalls*: the fraction of fixed-layout evaluations over the second half of the run "
        "in which the greedy policy never touched the puck. "
        "Program wall time is that of the whole vmapped batch the point belongs to (every "
        "session of the driver: compilation, evaluation and checkpoints included).",
        "",
        markdown(TABLE_HEAD, body),
        "",
        "## Facts for the paper's claims",
        "",
        *facts,
        "",
    ]
    return "\n".join(text)


def _facts(name: str, e: dict, folder: Path) -> str:
    env = runs.read_json(folder / "config.json").get("env_params", {})
    floor = -float(env.get("time_penalty", 0.5)) * float(env.get("max_steps_in_episode", 150))
    drop = ("no validation curve" if math.isnan(e["drop_mean"])
            else f"largest drop on the validation layouts {e['drop_mean']:.1f}")
    return (f"- {name}: {e['label']}: random return best {e['random_return_best_mean']:.1f}, "
            f"final {e['random_return_final_mean']:.1f} (a whole episode's time penalty is "
            f"{floor:g}), {drop}; fixed-layout goal rate final "
            f"{e['fixed_goal_final_mean']:.2f}; average value final {e['q_final_mean']:.1f}, "
            f"swing over the second half {e['q_swing_mean']:.1f}; fixed-layout evaluations "
            f"without a strike over the second half {e['stall_mean']:.2f}.")


def write_summary(results: Path | str) -> Path:
    path = Path(results) / "summary.md"
    runs.atomic_write_text(path, summary_markdown(results))
    return path
