"""Figures from metrics rows (host side; reads only results, never trains)."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np

# The headline panel is the validation curve: settings and checkpoints are chosen on it. The
# evaluation layouts' curve is shown beside it, for reporting, never to choose.
HEADLINE = "eval_validation_return"
PANELS = (
    (HEADLINE, "validation layouts (the headline: choices read this curve)"),
    ("eval_random_return", "random evaluation layouts (reported, not used to choose)"),
    ("eval_left_return", "left"),
    ("eval_middle_return", "middle"),
    ("eval_right_return", "right"),
    ("mean_q", "average value (mean max Q)"),
)
NO_VALIDATION = ("no validation curve: the run was trained without validation layouts\n"
                 "(num_validation_layouts = 0); the evaluation curve is not shown in its place")


def _series(rows, key, group_key):
    """{group: (steps [T], values [S, T])} with seeds aligned on env_steps; rows without the
    column (a run without validation layouts has no validation curve) are left out."""
    by = defaultdict(lambda: defaultdict(dict))
    for r in rows:
        if r.get(key) in ("", None):
            continue
        by[group_key(r)][int(r["seed"])][int(r["env_steps"])] = float(r[key])
    out = {}
    for g, seeds in by.items():
        steps = sorted(set.intersection(*(set(v) for v in seeds.values())))
        out[g] = (np.asarray(steps), np.asarray([[v[t] for t in steps] for v in seeds.values()]))
    return out


def point_labels(points: list[dict], fallback: str) -> list[str]:
    """A legend name per sweep point: the hyper-parameters whose values differ between the
    points, or `fallback` (the option set's name, or the algorithm) where none differ."""
    names = sorted({k for p in points for k in p})
    varying = [k for k in names if len({p.get(k) for p in points}) > 1]
    if not varying:
        return [fallback] * len(points)
    return [", ".join(f"{k}={p[k]:g}" for k in varying if k in p) for p in points]


def option_set_name(option_set: str | None) -> str | None:
    """The name of a --hparams value: a named set as it is, a JSON file by its file name."""
    if not option_set:
        return None
    return Path(option_set).name if option_set.endswith(".json") else option_set


def run_title(algo: str, preset: str, option_set: str | None) -> str:
    """The figure's title: the algorithm, the option set (or the CLI's defaults), the preset."""
    name = option_set_name(option_set)
    return f"{algo}, {f'option set {name}' if name else 'the CLI defaults'}, {preset} preset"


def _line(value) -> tuple[float, str | None]:
    """A reference line given as a score or as (score, label)."""
    return (float(value[0]), value[1]) if isinstance(value, (tuple, list)) else (float(value), None)


def plot_curves(rows, path, *, labels=None, title=None, oracle=None, teacher=None,
                formats=("png",)):
    """`curves_figure` written to `path` in each of `formats` (the suffix replaced)."""
    fig = curves_figure(rows, labels=labels, title=title, oracle=oracle, teacher=teacher)
    import matplotlib.pyplot as plt  # after curves_figure chose the Agg backend

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    for fmt in formats:
        fig.savefig(path.with_suffix(f".{fmt}"), dpi=100)
    plt.close(fig)


def curves_figure(rows, *, labels=None, title=None, oracle=None, teacher=None):
    """Six panels against env steps: the headline, the validation layouts' return (a note in
    its place for a run without them: the evaluation curve never stands in), then the paper's
    five (the random evaluation layouts, left, middle, right, average value). The mean over
    seeds as a line, the min-max over seeds as a band, one colour per group, and the legend in
    the seventh cell.

    rows: metrics rows (dicts); groups are `labels[row['point']]` or the row's 'label' column.
    oracle, teacher: optional {panel key: score or (score, label)}, drawn as horizontal lines
    (dashed black: the planner's best returns; dotted grey: the teacher playing alone)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def group_key(r):
        if "label" in r and r["label"] not in ("", None):
            return r["label"]
        p = int(r.get("point", 0))
        return labels[p] if labels else f"point {p}"

    styles = ((oracle, "oracle", dict(color="k", ls="--", lw=1)),
              (teacher, "teacher alone", dict(color="0.45", ls=":", lw=1.5)))
    fig, axes = plt.subplots(2, 4, figsize=(20, 8))
    panels = list(PANELS)
    if rows and "mean_logit" in rows[0]:  # an imitation-only run's network outputs logits
        panels[-1] = ("mean_logit", "mean max logit (no values learnt)")
    # one colour per group for every panel: groups in the order they first appear (the order of
    # the sweep's points)
    colours = {}
    for r in rows:
        colours.setdefault(group_key(r), f"C{len(colours)}")
    for ax, (key, name) in zip(axes.flat, panels, strict=False):
        series = _series(rows, key, group_key)
        if key == HEADLINE and not series:
            ax.text(0.5, 0.5, NO_VALIDATION, ha="center", va="center", fontsize=8,
                    transform=ax.transAxes, wrap=True)
        for g, (steps, vals) in series.items():
            colour = colours[g]
            mean = vals.mean(axis=0)
            ax.plot(steps, mean, color=colour, label=f"{g} (n={len(vals)})")
            if len(vals) > 1:
                ax.fill_between(steps, vals.min(axis=0), vals.max(axis=0), color=colour,
                                alpha=0.2, lw=0)
        for lines, default, style in styles:
            if lines and key in lines:
                value, label = _line(lines[key])
                ax.axhline(value, label=label or default, **style)
        ax.set_title(name)
        ax.set_xlabel("env steps")
        ax.set_ylabel({"mean_q": "mean max Q", "mean_logit": "mean max logit"}.get(key, "return"))
        ax.grid(alpha=0.3)
    handles = {}
    for ax in axes.flat[:len(PANELS)]:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(lab, h)
    legend = axes.flat[len(PANELS)]
    legend.axis("off")
    for ax in axes.flat[len(PANELS) + 1:]:
        ax.axis("off")
    if handles:
        legend.legend(list(handles.values()), list(handles), loc="center", fontsize=9)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig
