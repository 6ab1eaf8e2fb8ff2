"""Figures of an experiment, from its results folder only (never trains).

    python experiments/plot_results.py fig-all [--results results] [--oracle FILE.json]

Per experiment (the `figures` of its JSON definition):
  curves    <name>.png/.pdf: the paper's five panels (random, left, middle, right, average value)
            against env steps, mean over seeds and a min-max band, one colour per point.
  finals    <name>_final.png/.pdf: final and best scores per point (mean, sd error bars).
  profiles  for the left layout: profile_left_<label>.png/.pdf per point (positions, velocities
            and controls of both axes, and its path on the table), profiles_left.png/.pdf (all
            of them side by side) and trajectory_left.png/.pdf (the X-Y paths together).
  gifs      <run>/strike_{left,middle,right}.gif for every GDQN run.
Profiles and GIFs replay a trained policy from the run's checkpoint: the seed with the best final
random-layout return (named in the titles). An oracle file (the `gdqn-jax oracle --layouts fixed`
JSON) adds its fixed-layout scores as dashed lines and its left-layout plan to the profiles.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

import numpy as np

from gdqn_jax import runs
from gdqn_jax.oracle import entries, read_oracle, shipped_oracle
from gdqn_jax.reproduce import (
    EXPERIMENT_FILE,
    FIXED,
    Experiment,
    ExperimentError,
    summarize,
    write_sweep_summary,
)

FORMATS = ("png", "pdf")


def load_experiment_results(results: Path, name: str) -> Experiment:
    path = Path(results) / name / EXPERIMENT_FILE
    if not path.is_file():
        raise ExperimentError(f"{path.parent}: no results (run `reproduce.py run {name}` first)")
    return Experiment.from_json(runs.read_json(path))


def labelled_rows(folder: Path, labels: list[str]) -> list[dict]:
    rows = runs.read_csv(folder / "metrics.csv")
    for r in rows:
        r["label"] = labels[int(r["point"])]
    return rows


def fixed_oracle(path: Path | None) -> dict[str, dict]:
    """{layout name: entry} of the fixed layouts in an oracle file (None: the paper preset's
    file shipped with the package)."""
    data = shipped_oracle("paper", "fixed") if path is None else read_oracle(path)
    return {} if data is None else {n: e for n, e in entries(data).items() if n in FIXED}


# ----------------------------------------------------------------------------------------------
# curves and finals


def plot_experiment_curves(exp: Experiment, out: Path, oracle: dict) -> Path:
    from gdqn_jax.plots import plot_curves

    rows = []
    for run in exp.runs:
        rows += labelled_rows(out / run.dir, run.labels)
    lines = {f"eval_{n}_return": float(e["best_return"]) for n, e in oracle.items()}
    title = exp.title + (" [QUICK smoke run]" if exp.quick else "")
    path = out / exp.name
    plot_curves(rows, path, title=title, oracle=lines or None, formats=FORMATS)
    return path.with_suffix(".png")


def plot_finals(exp: Experiment, out: Path) -> Path:
    """Horizontal bars per point: final (solid) and best (hatched) random-layout return, and the
    final goal rates, with sd over seeds as error bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    entries = []
    for run in exp.runs:
        entries += summarize(runs.read_csv(out / run.dir / "metrics.csv"), run.labels)
    labels = [e["label"] for e in entries]
    y = np.arange(len(entries))
    fig, axes = plt.subplots(1, 3, figsize=(15, 0.5 * len(entries) + 2), sharey=True)
    panels = (("random_return", "return, random layouts"),
              ("fixed_return", "return, fixed layouts (mean of 3)"),
              ("random_goal", "goal rate, random layouts"))
    for ax, (key, name) in zip(axes, panels, strict=True):
        h = 0.38
        for k, (what, style) in enumerate((("final", {}), ("best", {"hatch": "//",
                                                                     "alpha": 0.5}))):
            m = [e[f"{key}_{what}_mean"] for e in entries]
            sd = [e[f"{key}_{what}_sd"] for e in entries]
            ax.barh(y + (k - 0.5) * h, m, h, xerr=sd, color=[f"C{i}" for i in range(len(y))],
                    capsize=3, label=what, **style)
        ax.set_title(name)
        ax.grid(alpha=0.3, axis="x")
        ax.axvline(0, color="k", lw=0.7)
    axes[0].set_yticks(y, labels)
    axes[0].invert_yaxis()
    axes[0].legend(fontsize=8)
    steps = min(e["env_steps"] for e in entries)
    fig.suptitle(f"{exp.title}: final and best scores after {steps:,} env steps "
                 f"(mean ± sd over seeds)", fontsize=10)
    fig.tight_layout()
    path = out / f"{exp.name}_final"
    for fmt in FORMATS:
        fig.savefig(path.with_suffix(f".{fmt}"), dpi=100)
    plt.close(fig)
    return path.with_suffix(".png")


# ----------------------------------------------------------------------------------------------
# trained policies: profiles and GIFs


def best_seed(folder: Path, point: int) -> int:
    """The point's seed with the best final random-layout return."""
    last = {}
    for r in runs.read_csv(folder / "metrics.csv"):
        if int(r["point"]) == point:
            s = int(r["seed"])
            if s not in last or int(r["env_steps"]) >= int(last[s]["env_steps"]):
                last[s] = r
    return max(last, key=lambda s: float(last[s]["eval_random_return"]))


def slug(text: str) -> str:
    """A file-name form of a label: lower case, runs of other characters as one '-'."""
    return re.sub(r"[^a-z0-9_]+", "-", text.lower()).strip("-") or "run"


def plot_profiles_and_gifs(exp: Experiment, out: Path, oracle: dict, gifs: bool,
                           profiles: bool, log=print) -> list[Path]:
    """Each point's best seed played from the fixed layouts (`gdqn_jax.policy.play`): its left
    profile, the GIFs of a GDQN run, and the left profiles side by side with the oracle's."""
    from profiles import plot_profiles, plot_single, plot_trajectory, profile

    from gdqn_jax import fixed_layouts
    from gdqn_jax.oracle import replay
    from gdqn_jax.policy import load_policy, play
    from gdqn_jax.wrappers import render

    written = []
    compared = {}
    env_params = None
    for run in exp.runs:
        folder = out / run.dir
        if not (folder / runs.CHECKPOINT).is_file():
            log(f"[{exp.name}] {run.dir}: no checkpoint, no profiles")
            continue
        for p, label in enumerate(run.labels):
            seed = best_seed(folder, p)
            policy = load_policy(folder, seed=seed, point=p)
            env_params = policy.env_params
            layouts = fixed_layouts(policy.preset)
            drawn = FIXED if gifs and run.algo == "gdqn" else ("left",) if profiles else ()
            played = {n: play(policy, layouts[n]).episode for n in drawn}
            name = f"{label} (seed {seed})"
            tag = slug(label)
            if profiles:
                prof = profile(played["left"], env_params)
                compared[name] = prof
                path = out / f"profile_left_{tag}"
                what = "goal" if prof.goal else prof.end
                plot_single(prof, env_params, path, formats=FORMATS,
                            title=f"Learned profile, left layout {layouts['left']}: {name} after "
                                  f"{policy.env_steps:,} env steps; return {prof.ret:.1f}, "
                                  f"{what} at step {prof.steps}")
                written.append(path.with_suffix(".png"))
            if gifs and run.algo == "gdqn":
                suffix = "" if len(run.labels) == 1 else f"_{tag}"
                for lname, ep in played.items():
                    path = folder / f"strike_{lname}{suffix}.gif"
                    render.write_gif(render.episode_frames(env_params, ep), path,
                                     fps=1.0 / float(env_params.dt))
                    written.append(path)
    if profiles and compared:
        if "left" in oracle and env_params is not None:
            left = oracle["left"]
            compared["oracle"] = profile(replay(env_params, left["puck_xy"], left["actions"]),
                                         env_params)
        path = out / "profiles_left"
        plot_profiles(compared, env_params, path, formats=FORMATS,
                      title="Profiles from the left layout, side by side")
        written.append(path.with_suffix(".png"))
        path = out / "trajectory_left"
        plot_trajectory(compared, env_params, path, formats=FORMATS,
                        title="The mallet's trajectory in the X-Y plane, left layout")
        written.append(path.with_suffix(".png"))
    return written


def plot_experiment(results: Path | str, name: str, oracle_path: Path | None = None,
                    log=print) -> list[Path]:
    """Every figure of experiment `name` from results/<name>/; returns the files written."""
    results = Path(results)
    exp = load_experiment_results(results, name)
    out = results / exp.name
    if oracle_path is None and (results / "oracle-fixed.json").is_file():
        oracle_path = results / "oracle-fixed.json"
    oracle = fixed_oracle(oracle_path)
    written = []
    if "curves" in exp.figures:
        written.append(plot_experiment_curves(exp, out, oracle))
    if "finals" in exp.figures:
        written.append(plot_finals(exp, out))
    if exp.kind == "sweep":
        written.append(write_sweep_summary(out / exp.runs[0].dir, exp.runs[0].labels))
    if "profiles" in exp.figures or "gifs" in exp.figures:
        written += plot_profiles_and_gifs(exp, out, oracle, gifs="gifs" in exp.figures,
                                          profiles="profiles" in exp.figures, log=log)
    for path in written:
        log(f"[{exp.name}] wrote {path}")
    return written


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("names", nargs="+", help="experiments: fig-ddqn, fig-all, ablations, "
                        "sweep-NAME")
    parser.add_argument("--results", default="results")
    parser.add_argument("--oracle", default=None, help="an oracle JSON for the fixed layouts "
                        "(default: RESULTS/oracle-fixed.json when present, else the shipped "
                        "paper-preset one)")
    args = parser.parse_args(argv)
    for name in args.names:
        plot_experiment(args.results, name.replace("sweep:", "sweep-"),
                        Path(args.oracle) if args.oracle else None)
    return 0


if __name__ == "__main__":
    sys.exit(main())
