"""Tabulate the learning study's run folders: one row per run folder and seed.

    python experiments/study_table.py runs/study [--layout left] [--markdown]

Columns: env steps, episodes and updates at the end; the final and best return and optimality on
`--layout` (left, middle, right, or `fixed` for their mean, or `random`); the fraction of the last
quarter's evaluations that scored a goal there; the largest fall over the last quarter relative to
the return at its start (a stable learner's stays under 5%); the strike's steps at the end.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

from gdqn_jax.oracle import shipped_best_returns, shipped_oracle, summary
from gdqn_jax.reproduce import cell, markdown


def oracle_random() -> float:
    """The oracle's mean best return on the first 64 random evaluation layouts: the ruler of the
    random-layout optimality here (the mean over all 256 is not known; this is an estimate)."""
    return summary(shipped_oracle("paper", "eval"))["best_return"]


def summarize(rows: list[dict], layout: str, best: dict[str, float]) -> dict:
    def ret(r):
        if layout == "fixed":
            return np.mean([float(r[f"eval_{n}_return"]) for n in best])
        return float(r[f"eval_{layout}_return"])

    def goal(r):
        if layout == "fixed":
            return np.mean([float(r[f"eval_{n}_goal"]) for n in best])
        if layout == "random":
            return float(r["eval_random_goal_rate"])
        return float(r[f"eval_{layout}_goal"])

    ref = {"fixed": np.mean(list(best.values())), "random": oracle_random()}.get(
        layout, best.get(layout))
    rets = np.array([ret(r) for r in rows])
    quarter = rows[len(rows) * 3 // 4:]
    q = np.array([ret(r) for r in quarter])
    drop = float(np.max(np.maximum.accumulate(q) - q) / max(abs(q[0]), 1e-9)) if len(q) else 0.0
    steps_col = "eval_random_steps" if layout in ("random", "fixed") else f"eval_{layout}_steps"
    last = rows[-1]
    return {
        "env_steps": int(last["env_steps"]), "episodes": int(last["episodes"]),
        "updates": int(last["updates"]), "final": rets[-1], "best": rets.max(),
        "final_opt": rets[-1] / ref if ref else float("nan"),
        "best_opt": rets.max() / ref if ref else float("nan"),
        "goal_last_quarter": float(np.mean([goal(r) for r in quarter])),
        "drop_last_quarter": drop, "steps": float(last[steps_col]),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("root")
    ap.add_argument("--layout", default="left")
    ap.add_argument("--markdown", action="store_true")
    args = ap.parse_args()
    best = shipped_best_returns("paper", "fixed")
    head = ["run", "seed", "env_steps", "episodes", "updates", "final", "best", "final_opt",
            "best_opt", "goal_last_quarter", "drop_last_quarter", "steps"]
    lines = []
    for folder in sorted(Path(args.root).iterdir()):
        path = folder / "metrics.csv"
        if not path.is_file():
            continue
        rows = list(csv.DictReader(path.open()))
        for seed in sorted({r["seed"] for r in rows}):
            mine = [r for r in rows if r["seed"] == seed and r["train_return"] != ""]
            if len(mine) < 2:
                continue
            s = summarize(mine, args.layout, best)
            lines.append([folder.name, seed, *(s[h] for h in head[2:])])
    if args.markdown:
        print(markdown(head, [[cell(v) for v in line] for line in lines]))
    else:
        print(" ".join(f"{h:>12}" for h in head))
        for line in lines:
            print(" ".join(f"{cell(v):>12}" for v in line))


if __name__ == "__main__":
    main()
