"""Figures of the oracle's strikes: the profile plot of every layout in an oracle file, the
search's convergence, and a GIF of the left layout's strike.

    python experiments/plot_oracle.py --oracle runs/oracle.json --out runs/oracle_figs
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from gdqn_jax.env.params import make_params
from gdqn_jax.oracle import plot_profile, read_oracle, replay


def _episode_for_render(rep, params):
    """The render module's Episode from an oracle replay (grid or continuous actions)."""
    from gdqn_jax.env import render

    strike_pos = strike_vel = None
    if rep.strike:
        strike_pos = np.asarray(rep.states[-2].puck_pos, np.float64)
        strike_vel = np.asarray(rep.infos[-1]["puck_vel_after"], np.float64)
    last = rep.infos[-1] if rep.infos else {}
    return render.Episode(
        states=list(rep.states), actions=[a for a in rep.actions],
        rewards=[float(r) for r in rep.rewards],
        infos=[{k: np.asarray(v) for k, v in info.items()} for info in rep.infos],
        terminated=bool(last.get("strike", False) or last.get("wall", False)),
        truncated=rep.steps >= int(params.max_steps_in_episode),
        strike_pos=strike_pos, strike_vel=strike_vel,
    )


def write_strike_gif(rep, params, path) -> Path:
    """The strike as a GIF at real time: the render module's frames, or plain PIL ones."""
    try:
        from gdqn_jax.env import render
    except ImportError:
        render = None
    if render is not None:
        frames = render.episode_frames(params, _episode_for_render(rep, params))
        return render.write_gif(frames, path, fps=1.0 / float(params.dt))
    return _pil_gif(rep, params, path)


def _pil_gif(rep, params, path) -> Path:
    import os
    import tempfile

    from PIL import Image, ImageDraw

    scale = 12.0
    x0, x1, y = float(params.x_min), float(params.x_max), float(params.y_max)
    w, h = int((x1 - x0) * scale) + 20, int(2 * y * scale) + 20

    def px(p):
        return 10 + (p[0] - x0) * scale, 10 + (y - p[1]) * scale

    frames = []
    for s in rep.states:
        img = Image.new("RGB", (w, h), (235, 240, 245))
        d = ImageDraw.Draw(img)
        d.rectangle([10, 10, w - 10, h - 10], outline=(30, 50, 100), width=2)
        for pos, r, c in ((s.mallet_pos, float(params.mallet_radius), (40, 80, 200)),
                          (s.puck_pos, float(params.puck_radius), (20, 20, 20))):
            cx, cy = px(np.asarray(pos))
            d.ellipse([cx - r * scale, cy - r * scale, cx + r * scale, cy + r * scale], fill=c)
        frames.append(img)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    with os.fdopen(fd, "wb") as fh:
        frames[0].save(fh, format="GIF", save_all=True, append_images=frames[1:],
                       duration=int(1000 * float(params.dt)), loop=0)
    os.replace(tmp, path)
    return path


def plot_convergence(data, path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4), constrained_layout=True)
    for e in data["layouts"][:12]:
        (line,) = ax.plot(e["history"], label=e["name"])
        if "upper_bound" in e:
            ax.axhline(e["upper_bound"], color=line.get_color(), ls=":", lw=0.8)
        ax.axhline(e["teacher_return"], color=line.get_color(), ls="--", lw=0.8)
    s = data["settings"]
    start = 0
    for key, label in (("profile_iterations", "profile CEM"), ("iterations", "step CEM"),
                       ("polish", "polish")):
        rounds = int(s.get(key, 0))
        if rounds:
            if start:
                ax.axvline(start - 0.5, color="0.5", lw=0.6)
            ax.text(start + 0.5, ax.get_ylim()[0], label, fontsize=7, va="bottom", color="0.4")
        start += rounds
    ax.set_xlabel("round")
    ax.set_ylabel("best return (max over restarts)")
    ax.set_title("oracle search (dashed: teacher, dotted: upper bound)")
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--oracle", required=True, help="an oracle file (gdqn-jax oracle --out)")
    ap.add_argument("--out", required=True, help="folder for the figures")
    ap.add_argument("--gif", default="left", help="layout name for the GIF ('none' to skip)")
    ap.add_argument("--max-profiles", type=int, default=12)
    args = ap.parse_args(argv)
    try:
        data = read_oracle(args.oracle)
        params = make_params(data.get("preset", "paper"))
    except ValueError as err:
        print(f"plot_oracle: error: {err}", file=sys.stderr)
        return 2
    names = [e["name"] for e in data["layouts"]]
    if args.gif != "none" and args.gif not in names:
        print(f"plot_oracle: error: --gif {args.gif!r} is not a layout of the file ({names})",
              file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for e in data["layouts"][: args.max_profiles]:
        rep = replay(params, e["puck_xy"], e["actions"])
        strike = None
        if rep.strike:
            strike = (np.asarray(rep.states[-2].puck_pos),
                      np.asarray(rep.infos[-1]["puck_vel_after"]))
        title = (f"oracle, {e['name']} layout {tuple(e['puck_xy'])}: return {rep.ret:.1f} in "
                 f"{rep.steps} steps, goal {rep.goal} (teacher {e['teacher_return']:.1f})")
        path = plot_profile(rep.states, rep.actions, params, out / f"profile_{e['name']}.png",
                            title=title, strike=strike)
        print(path)
        if e["name"] == args.gif:
            print(write_strike_gif(rep, params, out / f"oracle_{e['name']}.gif"))
    print(plot_convergence(data, out / "convergence.png"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
