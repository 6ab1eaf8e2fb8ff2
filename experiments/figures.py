"""Figures of an experiment, from its results folder only (never trains): what
`python experiments/reproduce.py plot NAME` draws.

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

The learned-profile figures (the paper's "Learned profiles" and the X-Y trajectory figure) are
generic over where the episode comes from, a policy's play or an oracle plan's replay, both the
recorded rollout of `gdqn_jax.env.rollout`:

    prof = profile(gdqn_jax.policy.play(policy, (-5, -4)).episode, params)
    plot_profiles({"GDQN": prof}, params, "profile_left")      # positions, velocities, controls
    plot_trajectory({"GDQN": prof}, params, "trajectory_left")  # the mallet's path on the table
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np

from gdqn_jax import runs
from gdqn_jax.env.actions import action_grid
from gdqn_jax.env.rollout import Episode
from gdqn_jax.oracle import entries, plot_profile, read_oracle, shipped_oracle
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
    """The point's seed with the best final validation-layout return; in a run without
    validation layouts, its first seed (the evaluation layouts' return is reported, never used
    to choose)."""
    last = {}
    for r in runs.read_csv(folder / "metrics.csv"):
        if int(r["point"]) == point:
            s = int(r["seed"])
            if s not in last or int(r["env_steps"]) >= int(last[s]["env_steps"]):
                last[s] = r
    if not all(r.get("eval_validation_return") for r in last.values()):
        return min(last)
    return max(last, key=lambda s: float(last[s]["eval_validation_return"]))


def slug(text: str) -> str:
    """A file-name form of a label: lower case, runs of other characters as one '-'."""
    return re.sub(r"[^a-z0-9_]+", "-", text.lower()).strip("-") or "run"


def plot_profiles_and_gifs(exp: Experiment, out: Path, oracle: dict, gifs: bool,
                           profiles: bool, log=print) -> list[Path]:
    """Each point's seed of `best_seed` (the best on the validation layouts, or the first where
    the run has none) played from the fixed layouts (`gdqn_jax.policy.play`): its left
    profile, the GIFs of a GDQN run, and the left profiles side by side with the oracle's."""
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
            if not runs.read_csv(folder / "metrics.csv")[0].get("eval_validation_return"):
                log(f"[{exp.name}] {run.dir}: no validation curve; seed {seed} drawn, not chosen")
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


# ----------------------------------------------------------------------------------------------
# learned profiles


@dataclasses.dataclass
class Profile:
    """One episode from a layout. Arrays are numpy; index t is the state after t steps."""

    time: np.ndarray  # [T + 1] seconds
    obs: np.ndarray  # [T + 1, 8] observations (mallet and puck), the env's order
    mallet_pos: np.ndarray  # [T + 1, 2]
    mallet_vel: np.ndarray  # [T + 1, 2]
    accel: np.ndarray  # [T, 2], the acceleration applied at each step (after the env's clip)
    puck_start: np.ndarray  # [2]
    ret: float
    end: str  # "strike", "wall" or "time limit"
    goal: bool
    puck_vel_after: np.ndarray | None  # [2] after the impact, None without a strike

    @property
    def steps(self) -> int:
        return len(self.accel)


def profile(ep: Episode, params) -> Profile:
    """The profile of a recorded episode (`policy.play(...).episode`, `render.play_episode`,
    `oracle.replay`): grid actions become their accelerations, continuous ones are clipped to
    the limits as the env clips them."""
    actions = np.asarray(ep.actions)
    if actions.ndim == 2:
        amax = float(params.max_accel)
        accel = np.clip(actions.astype(np.float32), -amax, amax).astype(np.float64)
    else:
        accel = np.asarray(action_grid(params), np.float64)[actions.astype(np.int64)]
    accel = accel.reshape(-1, 2)
    field = lambda name: np.asarray([np.asarray(getattr(s, name)) for s in ep.states],  # noqa: E731
                                    np.float64)
    m, mv, p, pv = (field(n) for n in ("mallet_pos", "mallet_vel", "puck_pos", "puck_vel"))
    obs = np.stack([m[:, 0], mv[:, 0], m[:, 1], mv[:, 1], p[:, 0], pv[:, 0], p[:, 1], pv[:, 1]], 1)
    end = "strike" if ep.strike else "wall" if ep.wall else "time limit"
    return Profile(time=float(params.dt) * np.arange(len(ep.states)), obs=obs, mallet_pos=m,
                   mallet_vel=mv, accel=accel, puck_start=p[0], ret=sum(map(float, ep.rewards)),
                   end=end, goal=ep.goal, puck_vel_after=ep.strike_vel)


def _describe(name: str, p: Profile) -> str:
    what = "goal" if p.goal else p.end
    return f"{name} (return {p.ret:.1f}, {what} at step {p.steps})"


def _save(fig, path, formats):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    for fmt in formats:
        fig.savefig(path.with_suffix(f".{fmt}"), dpi=100)


def plot_profiles(profiles: dict[str, Profile], params, path, *, title: str | None = None,
                  formats=("png", "pdf")) -> None:
    """Positions, velocities and controls (rows) of the X and Y axes (columns) over time, one
    colour per profile; the limits are dashed. The paper's Fig. "Learned profiles"."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
    vmax, amax = float(params.max_speed), float(params.max_accel)
    for i, (name, p) in enumerate(profiles.items()):
        colour = f"C{i}"
        for axis in (0, 1):
            axes[0, axis].plot(p.time, p.mallet_pos[:, axis], color=colour,
                               label=_describe(name, p))
            axes[1, axis].plot(p.time, p.mallet_vel[:, axis], color=colour)
            if p.steps:
                # a control holds over its step: a step plot from t to t + T
                t = np.append(p.time[:-1], p.time[-1])
                a = np.append(p.accel[:, axis], p.accel[-1, axis])
                axes[2, axis].step(t, a, where="post", color=colour)
    for axis, name in ((0, "X"), (1, "Y")):
        axes[0, axis].set_title(f"{name} axis")
        axes[0, axis].set_ylabel(f"{name.lower()} position")
        axes[1, axis].set_ylabel(f"{name.lower()} velocity")
        axes[2, axis].set_ylabel(f"{name.lower()} control (acceleration)")
        axes[2, axis].set_xlabel("time (s)")
        for row, lim in ((1, vmax), (2, amax)):
            for sign in (-1, 1):
                axes[row, axis].axhline(sign * lim, color="k", ls="--", lw=0.7, alpha=0.5)
            axes[row, axis].set_ylim(-1.15 * lim, 1.15 * lim)
    lo, hi = (np.asarray(b) for b in params.mallet_box)
    for axis in (0, 1):
        axes[0, axis].set_ylim(lo[axis] - 1, hi[axis] + 1)
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8, loc="best")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    _save(fig, path, formats)
    plt.close(fig)


def plot_trajectory(profiles: dict[str, Profile], params, path, *, title: str | None = None,
                    formats=("png", "pdf")) -> None:
    """The mallet's path in the X-Y plane of the table (markers every step), the puck at its
    layout and, after a strike, the puck's path to the goal line. The paper's X-Y figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Rectangle

    from gdqn_jax.wrappers.render import puck_path

    x_min, x_max, y_max = float(params.x_min), float(params.x_max), float(params.y_max)
    goal = float(params.goal_half_width)
    fig, ax = plt.subplots(figsize=(11, 6))
    ax.add_patch(Rectangle((x_min, -y_max), x_max - x_min, 2 * y_max, fill=False, lw=1.5))
    ax.plot([0, 0], [-y_max, y_max], color="tab:red", lw=0.8, alpha=0.6)
    ax.plot([x_max, x_max], [-goal, goal], color="tab:green", lw=5)
    ax.plot([x_max], [float(params.target_y)], "o", color="tab:orange", ms=5)
    for i, (name, p) in enumerate(profiles.items()):
        colour = f"C{i}"
        ax.plot(p.mallet_pos[:, 0], p.mallet_pos[:, 1], ".-", color=colour, ms=3, lw=1,
                label=_describe(name, p))
        ax.add_patch(Circle(tuple(p.mallet_pos[-1]), float(params.mallet_radius), fill=False,
                            color=colour, lw=1))
        if p.puck_vel_after is not None:
            path_xy = puck_path(params, p.puck_start, p.puck_vel_after)
            ax.plot(path_xy[:, 0], path_xy[:, 1], "--", color=colour, lw=1)
    starts = {tuple(p.puck_start) for p in profiles.values()}
    for xy in starts:
        ax.add_patch(Circle(xy, float(params.puck_radius), color="k"))
    home = np.asarray(params.home)
    ax.plot([home[0]], [home[1]], "x", color="gray")
    ax.set_xlim(x_min - 1, x_max + 1)
    ax.set_ylim(-y_max - 1, y_max + 1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (along the table)")
    ax.set_ylabel("y (across)")
    ax.legend(fontsize=8, loc="lower right")
    ax.grid(alpha=0.2)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    _save(fig, path, formats)
    plt.close(fig)


def plot_single(prof: Profile, params, path, *, title: str | None = None,
                formats=("png", "pdf")) -> None:
    """One episode's profile figure: the oracle package's `plot_profile` (profiles and the path on
    the table side by side)."""
    strike = None if prof.puck_vel_after is None else (prof.puck_start, prof.puck_vel_after)
    for fmt in formats:
        plot_profile(prof.obs, prof.accel, params, Path(path).with_suffix(f".{fmt}"),
                     title=title, strike=strike, formats=(fmt,))
