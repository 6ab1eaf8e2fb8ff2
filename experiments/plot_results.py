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

sys.path.insert(0, str(Path(__file__).resolve().parent))

from gdqn_jax import runs  # noqa: E402
from gdqn_jax.reproduce import (  # noqa: E402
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


def read_oracle(path: Path | None) -> dict[str, dict]:
    """{layout name: entry} of an oracle JSON (`layouts`: name, puck_xy, best_return, actions)."""
    if path is None or not Path(path).is_file():
        return {}
    obj = runs.read_json(path)
    return {e["name"]: e for e in obj.get("layouts", []) if e.get("name") in FIXED}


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


def load_trained(folder: Path):
    """(program, spec, batched params) of the run folder's checkpoint."""
    from gdqn_jax.runner import RunSpec, build

    spec = RunSpec.from_json(runs.read_json(folder / "config.json"))
    prog = build(spec)
    template = prog["init"](prog["keys"], prog["hparams"])
    ts, meta = runs.load_checkpoint(folder, template)
    return prog, spec, ts.params, meta


def best_element(folder: Path, spec, point: int) -> tuple[int, int]:
    """(batch index, seed) of the point's seed with the best final random-layout return."""
    rows = runs.read_csv(folder / "metrics.csv")
    last = {}
    for r in rows:
        if int(r["point"]) == point:
            s = int(r["seed"])
            if s not in last or int(r["env_steps"]) >= int(last[s]["env_steps"]):
                last[s] = r
    seed = max(last, key=lambda s: float(last[s]["eval_random_return"]))
    return spec.batch.index((point, seed)), seed


def slug(text: str) -> str:
    """A file-name form of a label: lower case, runs of other characters as one '-'."""
    return re.sub(r"[^a-z0-9_]+", "-", text.lower()).strip("-") or "run"


def policy_of(prog, params, index: int):
    """act(obs, t) of batch element `index`: a grid action or, for DDPG, an acceleration."""
    import jax

    trainer = prog["trainer"]
    one = jax.tree.map(lambda x: x[index], params)
    greedy = jax.jit(lambda obs: trainer.policy(one, obs))
    if trainer.continuous:
        return (lambda obs, t: np.asarray(greedy(obs))), True
    return (lambda obs, t: int(greedy(obs))), False


def oracle_profile(env, env_params, entry):
    from profiles import rollout_profile

    plan = entry["actions"]
    continuous = bool(plan) and isinstance(plan[0], list)
    fill = [0.0, 0.0] if continuous else int(env.action_grid(env_params).shape[0] // 2)
    act = lambda obs, t: plan[t] if t < len(plan) else fill
    return rollout_profile(env, env_params, entry["puck_xy"], act, continuous=continuous)


def plot_profiles_and_gifs(exp: Experiment, out: Path, oracle: dict, gifs: bool,
                           profiles: bool, log=print) -> list[Path]:
    from profiles import plot_profiles, plot_single, plot_trajectory, rollout_profile

    from gdqn_jax.env import render

    written = []
    compared = {}
    env_params = None
    for run in exp.runs:
        folder = out / run.dir
        if not (folder / "checkpoint.msgpack").is_file():
            log(f"[{exp.name}] {run.dir}: no checkpoint, no profiles")
            continue
        prog, spec, params, meta = load_trained(folder)
        env, env_params = prog["env"], prog["env_params"]
        layouts = {n: tuple(map(float, xy)) for n, xy in
                   zip(FIXED, np.asarray(prog["eval_set"].fixed_layouts), strict=True)}
        for p, label in enumerate(run.labels):
            index, seed = best_element(folder, spec, p)
            act, continuous = policy_of(prog, params, index)
            name = f"{label} (seed {seed})"
            tag = slug(label)
            if profiles:
                prof = rollout_profile(env, env_params, layouts["left"], act, continuous)
                compared[name] = prof
                path = out / f"profile_left_{tag}"
                what = "goal" if prof.goal else prof.end
                plot_single(prof, env_params, path, formats=FORMATS,
                            title=f"Learned profile, left layout {layouts['left']}: {name} after "
                                  f"{meta['env_steps']:,} env steps; return {prof.ret:.1f}, "
                                  f"{what} at step {prof.steps}")
                written.append(path.with_suffix(".png"))
            if gifs and run.algo == "gdqn":
                suffix = "" if len(run.labels) == 1 else f"_{tag}"
                policy = lambda state, act=act, env=env: act(env.observation(state), 0)
                for lname, xy in layouts.items():
                    frames = render.rollout_frames(env, env_params, xy, policy)
                    path = folder / f"strike_{lname}{suffix}.gif"
                    render.write_gif(frames, path, fps=1.0 / float(env_params.dt))
                    written.append(path)
    if profiles and compared:
        if "left" in oracle and env_params is not None:
            compared["oracle"] = oracle_profile(env, env_params, oracle["left"])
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
    if oracle_path is None:  # the planner's results shipped with the package (paper preset)
        from importlib import resources

        shipped = resources.files("gdqn_jax.oracle") / "data" / "paper_fixed.json"
        oracle_path = Path(str(shipped)) if shipped.is_file() else None
    oracle = read_oracle(oracle_path)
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
                        "(default: RESULTS/oracle-fixed.json when present)")
    args = parser.parse_args(argv)
    for name in args.names:
        plot_experiment(args.results, name.replace("sweep:", "sweep-"),
                        Path(args.oracle) if args.oracle else None)
    return 0


if __name__ == "__main__":
    sys.exit(main())
