"""Figures of the oracle's strikes: the profile plot of every layout in an oracle file, the
search's convergence, and a GIF of the left layout's strike.

    python experiments/plot_oracle.py --oracle runs/oracle.json --out runs/oracle_figs
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from gdqn_jax.env.params import make_params
from gdqn_jax.oracle import plot_profile, read_oracle, replay
from gdqn_jax.wrappers import render


def write_strike_gif(rep, params, path) -> Path:
    """The replayed strike as a GIF at real time, drawn as every episode is (`env.render`)."""
    return render.write_gif(render.episode_frames(params, rep), path, fps=1.0 / float(params.dt))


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
        strike = (rep.strike_pos, rep.strike_vel) if rep.strike else None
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
