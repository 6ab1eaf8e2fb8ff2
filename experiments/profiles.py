"""Learned strike profiles: the paper's Fig. "Learned profiles" and the X-Y trajectory figure.

Generic over where the episode comes from: a policy's play (GDQN, DDQN, DDPG, the teacher) or an
oracle plan's replay, both the recorded rollout of `gdqn_jax.env.rollout`. Host side only.
These figures overlay several policies; `plot_single` draws one episode with the oracle's
`gdqn_jax.oracle.plot_profile`, so learned and oracle strikes look alike.

    prof = profile(gdqn_jax.policy.play(policy, (-5, -4)).episode, params)
    plot_profiles({"GDQN": prof}, params, "profile_left")      # positions, velocities, controls
    plot_trajectory({"GDQN": prof}, params, "trajectory_left")  # the mallet's path on the table
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from gdqn_jax.env.actions import action_grid
from gdqn_jax.env.rollout import Episode
from gdqn_jax.oracle import plot_profile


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
