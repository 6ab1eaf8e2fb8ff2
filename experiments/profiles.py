"""Learned strike profiles: the paper's Fig. "Learned profiles" and the X-Y trajectory figure.

Generic over where the actions come from: a policy of grid actions (GDQN, DDQN, the teacher), a
continuous policy (DDPG) or an open-loop plan (the oracle's action list). Host side only.
These figures overlay several policies; `plot_single` draws one episode with the oracle's
`gdqn_jax.oracle.plot_profile` (so learned and oracle strikes look alike) where it is available.

    prof = rollout_profile(env, params, (-5, -4), act, continuous=False)
    plot_profiles({"GDQN": prof}, params, "profile_left")      # positions, velocities, controls
    plot_trajectory({"GDQN": prof}, params, "trajectory_left")  # the mallet's path on the table
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from gdqn_jax.env.strike import StrikeEnv, state_at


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


def rollout_profile(env: StrikeEnv, params, puck_xy, act, continuous: bool = False,
                    max_steps: int | None = None) -> Profile:
    """Play `act` from the layout puck_xy until the episode ends.

    act(obs [8], t) -> a grid action (int) or, with `continuous`, an acceleration [2]; t is the
    step index, so an open-loop plan is `lambda obs, t: plan[t]`."""
    grid = np.asarray(env.action_grid(params))
    amax = float(params.max_accel)
    step = jax.jit(lambda s, a: env.step_accel(None, s, a, params))
    state = state_at(params, jnp.asarray(puck_xy, jnp.float32))
    limit = int(params.max_steps_in_episode) if max_steps is None else int(max_steps)
    pos, vel, acc = [np.asarray(state.mallet_pos)], [np.asarray(state.mallet_vel)], []
    ret, end, goal, v_after = 0.0, "time limit", False, None
    obs = env.observation(state)
    seen = [np.asarray(obs)]
    for t in range(limit):
        a = act(obs, t)
        accel = (np.clip(np.asarray(a, np.float32), -amax, amax) if continuous
                 else grid[int(a)])
        obs, state, reward, terminated, truncated, info = step(state, jnp.asarray(accel))
        acc.append(np.asarray(accel, np.float64))
        seen.append(np.asarray(obs))
        pos.append(np.asarray(state.mallet_pos))
        vel.append(np.asarray(state.mallet_vel))
        ret += float(reward)
        if bool(info["strike"]):
            end, goal = "strike", bool(info["goal"])
            v_after = np.asarray(info["puck_vel_after"], np.float64)
        elif bool(info["wall"]):
            end = "wall"
        if bool(terminated) or bool(truncated):
            break
    dt = float(params.dt)
    return Profile(time=dt * np.arange(len(pos)), obs=np.asarray(seen, np.float64),
                   mallet_pos=np.asarray(pos, np.float64),
                   mallet_vel=np.asarray(vel, np.float64), accel=np.asarray(acc, np.float64),
                   puck_start=np.asarray(puck_xy, np.float64), ret=ret, end=end, goal=goal,
                   puck_vel_after=v_after)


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

    from gdqn_jax.env.render import puck_path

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
    the table side by side) when it is importable, else `plot_profiles` of this one profile."""
    try:
        from gdqn_jax.oracle import plot_profile
    except ImportError:
        plot_profiles({"policy": prof}, params, path, title=title, formats=formats)
        return
    strike = None if prof.puck_vel_after is None else (prof.puck_start, prof.puck_vel_after)
    for fmt in formats:
        plot_profile(prof.obs, prof.accel, params, Path(path).with_suffix(f".{fmt}"),
                     title=title, strike=strike, formats=(fmt,))
