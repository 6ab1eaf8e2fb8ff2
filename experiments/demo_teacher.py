"""The teacher (the paper's guidance policy, Section 4.5) striking from the three test layouts.

    python experiments/demo_teacher.py --out runs/demo [--preset paper|si]

Prints one row per layout (steps, return, strike, goal, crossing y), and writes
`teacher_strikes.png` (the three strikes side by side: the mallet's trajectory and the puck's
path after the strike) and `teacher_<layout>.gif` per layout into --out.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

import jax
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import Circle, Rectangle  # noqa: E402

import gdqn_jax  # noqa: E402
from gdqn_jax.reproduce import markdown  # noqa: E402
from gdqn_jax.teachers import teacher_action  # noqa: E402
from gdqn_jax.wrappers.render import episode_frames, play_episode, puck_path, write_gif  # noqa: E402


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/demo"), help="output folder")
    parser.add_argument("--preset", default="paper", choices=sorted(gdqn_jax.env.PRESETS))
    parser.add_argument("--size", type=int, default=480, help="GIF width in pixels")
    parser.add_argument("--no-gif", action="store_true", help="write the PNG only")
    return parser.parse_args(argv)


def draw_table(ax, params):
    p = jax.device_get(params)
    x_min, x_max, y_max = float(p.x_min), float(p.x_max), float(p.y_max)
    goal = float(p.goal_half_width)
    ax.add_patch(Rectangle((x_min, -y_max), x_max - x_min, 2 * y_max, facecolor="#e8f0f8",
                           edgecolor="#1c3868", linewidth=2, zorder=0))
    ax.plot([0, 0], [-y_max, y_max], color="#c84646", linewidth=1, zorder=1)
    ax.add_patch(Rectangle((float(p.spawn_x_lo), float(p.spawn_y_lo)),
                           float(p.spawn_x_hi - p.spawn_x_lo), float(p.spawn_y_hi - p.spawn_y_lo),
                           fill=False, edgecolor="#b0bccc", linestyle="--", linewidth=0.8))
    ax.plot([x_min, x_min], [-goal, goal], color="#78787f", linewidth=5, solid_capstyle="butt")
    ax.plot([x_max, x_max], [-goal, goal], color="#28aa50", linewidth=5, solid_capstyle="butt")
    ax.plot([x_max], [float(p.target_y)], marker="o", color="#f08c14", markersize=5, zorder=5)
    margin = 0.04 * (x_max - x_min)
    ax.set_xlim(x_min - margin, x_max + margin)
    ax.set_ylim(-y_max - margin, y_max + margin)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def draw_episode(ax, params, ep, title):
    draw_table(ax, params)
    trail = ep.mallet_trail
    ax.plot(trail[:, 0], trail[:, 1], ".-", color="#6e96e6", markersize=2.5, linewidth=1,
            label="mallet", zorder=3)
    start_puck = ep.states[0].puck_pos
    ax.add_patch(Circle(tuple(map(float, start_puck)), float(params.puck_radius),
                        color="#1e1e22", zorder=4))
    m_end = ep.states[-1].mallet_pos
    ax.add_patch(Circle(tuple(map(float, m_end)), float(params.mallet_radius),
                        facecolor="#2454c4", edgecolor="#0e2464", alpha=0.85, zorder=4))
    if ep.strike:
        path = puck_path(params, ep.strike_pos, ep.strike_vel)
        ax.plot(path[:, 0], path[:, 1], "--", color="#eb7814", linewidth=1.5,
                label="puck after strike", zorder=3)
        ax.plot(path[-1, 0], path[-1, 1], "x", color="#eb7814", markersize=7, zorder=5)
    ax.set_title(title, fontsize=9)


def summary_row(name, xy, ep):
    return {
        "layout": name,
        "puck_xy": [float(v) for v in xy],
        "steps": ep.steps,
        "return": round(ep.episode_return, 3),
        "strike": ep.strike,
        "goal": ep.goal,
        "wall": ep.wall,
        "truncated": ep.truncated,
        "cross_y": None if ep.cross_y is None else round(ep.cross_y, 4),
    }


def main(argv=None) -> int:
    args = parse_args(argv)
    env, params = gdqn_jax.make("AirHockeyStrike-v0", preset=args.preset)
    teacher = jax.jit(lambda state: teacher_action(state, params))
    layouts = gdqn_jax.fixed_layouts(args.preset)
    args.out.mkdir(parents=True, exist_ok=True)

    rows, episodes = [], {}
    for name, xy in layouts.items():
        ep = play_episode(env, params, xy, teacher)
        episodes[name] = ep
        rows.append(summary_row(name, xy, ep))
        if not args.no_gif:
            frames = episode_frames(params, ep, size=args.size)
            write_gif(frames, args.out / f"teacher_{name}.gif", fps=1.0 / float(params.dt))

    print(f"teacher policy, preset {args.preset!r}")
    print(markdown(["layout", "puck_xy", "steps", "return", "strike", "goal", "crossing y"],
                   [[r["layout"], f"({r['puck_xy'][0]:g}, {r['puck_xy'][1]:g})", str(r["steps"]),
                     f"{r['return']:.2f}", "yes" if r["strike"] else "no",
                     "yes" if r["goal"] else "no",
                     "-" if r["cross_y"] is None else f"{r['cross_y']:.3f}"] for r in rows]))

    fig, axes = plt.subplots(1, len(layouts), figsize=(4.2 * len(layouts), 2.6), squeeze=False)
    for ax, r in zip(axes[0], rows, strict=True):
        ep = episodes[r["layout"]]
        outcome = "goal" if r["goal"] else ("strike" if r["strike"] else "no strike")
        draw_episode(ax, params, ep, f"{r['layout']} {tuple(r['puck_xy'])}: {outcome}, "
                                     f"{r['steps']} steps, R = {r['return']:.1f}")
    axes[0][0].legend(loc="lower left", fontsize=7, framealpha=0.8)
    fig.suptitle(f"Teacher strikes ({args.preset} preset)", fontsize=10)
    fig.tight_layout()
    png = args.out / "teacher_strikes.png"
    fd, tmp = tempfile.mkstemp(dir=args.out, prefix=".teacher_strikes.", suffix=".png")
    os.close(fd)
    fig.savefig(tmp, dpi=130)
    plt.close(fig)
    os.chmod(tmp, 0o644)
    os.replace(tmp, png)
    (args.out / "teacher_summary.json").write_text(json.dumps(rows, indent=2) + "\n")
    written = [png.name] + ([] if args.no_gif else [f"teacher_{n}.gif" for n in layouts])
    print(f"wrote {', '.join(written)} to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
