"""The strike's profile figure (the paper's "Learned profiles"): positions, velocities and controls
of both axes over time, and the path on the table. Host side; for any policy's episode.

    rep = replay(params, puck_xy, actions)
    plot_profile(rep.states, rep.actions, params, "left.png", title="oracle, left")
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import jax
import numpy as np

from gdqn_jax.env import actions as actions_lib
from gdqn_jax.env import physics


def _stack_states(states_seq):
    """[T + 1, 8]-like host arrays (mallet pos/vel, puck pos/vel) from EnvStates or observations.

    Accepts a list of EnvState, one EnvState with a leading time axis, or observations [T + 1, 8]
    in the env's order [m_x, m_vx, m_y, m_vy, p_x, p_vx, p_y, p_vy]."""
    if hasattr(states_seq, "mallet_pos"):
        m, mv = np.asarray(states_seq.mallet_pos), np.asarray(states_seq.mallet_vel)
        p, pv = np.asarray(states_seq.puck_pos), np.asarray(states_seq.puck_vel)
    elif len(states_seq) and hasattr(states_seq[0], "mallet_pos"):
        m = np.stack([np.asarray(s.mallet_pos) for s in states_seq])
        mv = np.stack([np.asarray(s.mallet_vel) for s in states_seq])
        p = np.stack([np.asarray(s.puck_pos) for s in states_seq])
        pv = np.stack([np.asarray(s.puck_vel) for s in states_seq])
    else:
        obs = np.asarray(states_seq, np.float64)
        if obs.ndim != 2 or obs.shape[1] != 8:
            raise ValueError(f"plot_profile: states must be EnvStates or [T + 1, 8] observations, "
                             f"got shape {obs.shape}")
        m, mv = obs[:, [0, 2]], obs[:, [1, 3]]
        p, pv = obs[:, [4, 6]], obs[:, [5, 7]]
    return [np.asarray(a, np.float64).reshape(-1, 2) for a in (m, mv, p, pv)]


def _accelerations(actions_seq, params) -> np.ndarray:
    a = np.asarray(actions_seq)
    if a.ndim == 1:  # grid indices
        grid = np.asarray(actions_lib.action_grid(params), np.float64)
        return grid[a.astype(np.int64)] if a.size else np.zeros((0, 2))
    if a.ndim == 2 and a.shape[1] == 2:
        limit = float(params.max_accel)
        return np.clip(a.astype(np.float64), -limit, limit)
    raise ValueError(f"plot_profile: actions must be [T] grid indices or [T, 2] accelerations, "
                     f"got shape {a.shape}")


def plot_profile(states_seq, actions_seq, params, path, title: str | None = None,
                 strike=None, formats: tuple[str, ...] | None = None) -> Path:
    """Save the profile figure of one episode and return its path.

    states_seq: T + 1 states (states[0] the layout, states[t + 1] after actions[t]) as EnvStates,
    a time-stacked EnvState or [T + 1, 8] observations. actions_seq: [T] grid indices or [T, 2]
    accelerations. strike: optional (puck_pos, puck_vel) just after the impact, to draw the puck's
    path to the goal line (found from the states when the puck moves in the last one).
    The file is written atomically; its format follows the suffix of `path` (png, pdf, svg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Rectangle

    m, mv, p, pv = _stack_states(states_seq)
    acc = _accelerations(actions_seq, params)
    steps = acc.shape[0]
    if m.shape[0] != steps + 1:
        raise ValueError(f"plot_profile: {m.shape[0]} states for {steps} actions; expected "
                         f"one more state than actions")
    dt = float(params.dt)
    t_state = dt * np.arange(steps + 1)
    t_action = dt * np.arange(steps + 1)
    vmax, amax = float(params.max_speed), float(params.max_accel)

    fig = plt.figure(figsize=(15, 7), constrained_layout=True)
    grid = fig.add_gridspec(3, 3, width_ratios=[1, 1, 1.7])
    rows = [("position", m, p), ("velocity", mv, pv), ("control (acceleration)", None, None)]
    for col, axis in enumerate("xy"):
        for row, (label, mallet, puck) in enumerate(rows):
            ax = fig.add_subplot(grid[row, col])
            if row < 2:
                ax.plot(t_state, mallet[:, col], color="tab:blue", label="mallet")
                ax.plot(t_state, puck[:, col], color="k", ls=":", label="puck")
                if row == 1:
                    for s in (-1, 1):
                        ax.axhline(s * vmax, color="0.6", lw=0.8, ls="--")
            else:
                ax.step(t_action, np.append(acc[:, col], acc[-1, col] if steps else 0.0),
                        where="post", color="tab:red")
                for s in (-1, 1):
                    ax.axhline(s * amax, color="0.6", lw=0.8, ls="--")
                ax.set_xlabel("time")
            ax.set_ylabel(f"{label}, {axis}")
            ax.grid(alpha=0.3)
            if row == 0 and col == 0:
                ax.legend(loc="best", fontsize=8)

    # The table, the mallet's path and the puck's flight after the strike.
    ax = fig.add_subplot(grid[:, 2])
    x_min, x_max, y_max = float(params.x_min), float(params.x_max), float(params.y_max)
    ax.add_patch(Rectangle((x_min, -y_max), x_max - x_min, 2 * y_max, fill=False, lw=1.5))
    ax.axvline(0.0, color="tab:red", lw=0.8, alpha=0.6)
    gw = float(params.goal_half_width)
    ax.plot([x_max, x_max], [-gw, gw], color="tab:green", lw=5, solid_capstyle="butt")
    ax.plot(m[:, 0], m[:, 1], color="tab:blue", lw=1.2, marker=".", ms=3, label="mallet")
    rm, rp = float(params.mallet_radius), float(params.puck_radius)
    ax.add_patch(Circle(m[0], rm, fill=False, color="tab:blue", ls="--", lw=0.8))
    ax.add_patch(Circle(m[-1], rm, fill=False, color="tab:blue", lw=1.2))
    ax.add_patch(Circle(p[0], rp, color="k", alpha=0.8))
    if strike is None and steps and np.any(np.abs(pv[-1]) > 0):
        strike = (p[0], pv[-1])  # the puck rests until the impact, so it is struck where it lay
    if strike is not None:
        path_xy = _puck_path(params, *strike)
        ax.plot(path_xy[:, 0], path_xy[:, 1], color="tab:orange", lw=1.2, label="puck after")
    ax.set_xlim(x_min - 1, x_max + 1)
    ax.set_ylim(-y_max - 1, y_max + 1)
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.legend(loc="lower right", fontsize=8)
    if title:
        fig.suptitle(title)

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fmt = (formats or (path.suffix.lstrip(".") or "png",))[0]
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        fig.savefig(tmp, format=fmt, dpi=120)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    finally:
        plt.close(fig)
    return path


def _puck_path(params, pos, vel) -> np.ndarray:
    """The free puck's polyline to the goal line: the render module's if present, else sampled
    from `physics.fly`."""
    pos, vel = np.asarray(pos, np.float32), np.asarray(vel, np.float32)
    try:
        from gdqn_jax.wrappers.render import puck_path
    except ImportError:
        cross = physics.goal_crossing(pos, vel, params)
        t_end = float(cross.time) if bool(cross.crosses) else 2.0
        times = np.linspace(0.0, t_end, 200, dtype=np.float32)
        pts, _ = jax.vmap(physics.fly, in_axes=(None, None, 0, None))(pos, vel, times, params)
        return np.asarray(pts, np.float64)
    return np.asarray(puck_path(params, pos, vel), np.float64)
