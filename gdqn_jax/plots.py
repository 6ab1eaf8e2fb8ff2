"""Figures from metrics rows (host side; reads only results, never trains)."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np

PANELS = (
    ("eval_random_return", "random"),
    ("eval_left_return", "left"),
    ("eval_middle_return", "middle"),
    ("eval_right_return", "right"),
    ("mean_q", "average value (mean max Q)"),
)


def _series(rows, key, group_key):
    """{group: (steps [T], values [S, T])} with seeds aligned on env_steps."""
    by = defaultdict(lambda: defaultdict(dict))
    for r in rows:
        by[group_key(r)][int(r["seed"])][int(r["env_steps"])] = float(r[key])
    out = {}
    for g, seeds in by.items():
        steps = sorted(set.intersection(*(set(v) for v in seeds.values())))
        out[g] = (np.asarray(steps), np.asarray([[v[t] for t in steps] for v in seeds.values()]))
    return out


def plot_curves(rows, path, *, labels=None, title=None, oracle=None, formats=("png",)):
    """The paper's five panels (random, left, middle, right, average value) against env steps:
    the mean over seeds as a line, the min-max over seeds as a band, one colour per group.

    rows: metrics rows (dicts); groups are `labels[row['point']]` or the row's 'label' column.
    oracle: optional {panel key: score} drawn as dashed lines (the planner's best returns)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def group_key(r):
        if "label" in r and r["label"] not in ("", None):
            return r["label"]
        p = int(r.get("point", 0))
        return labels[p] if labels else f"point {p}"

    fig, axes = plt.subplots(2, 3, figsize=(15, 8))
    for ax, (key, name) in zip(axes.flat, PANELS, strict=False):
        # groups in the order they first appear (the order of the sweep's points)
        for i, (g, (steps, vals)) in enumerate(_series(rows, key, group_key).items()):
            colour = f"C{i}"
            mean = vals.mean(axis=0)
            ax.plot(steps, mean, color=colour, label=f"{g} (n={len(vals)})")
            if len(vals) > 1:
                ax.fill_between(steps, vals.min(axis=0), vals.max(axis=0), color=colour,
                                alpha=0.2, lw=0)
        if oracle and key in oracle:
            ax.axhline(oracle[key], color="k", ls="--", lw=1, label="oracle")
        ax.set_title(name)
        ax.set_xlabel("env steps")
        ax.set_ylabel("mean max Q" if key == "mean_q" else "return")
        ax.grid(alpha=0.3)
    axes.flat[0].legend(fontsize=8)
    axes.flat[-1].axis("off")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    for fmt in formats:
        fig.savefig(path.with_suffix(f".{fmt}"), dpi=100)
    plt.close(fig)
