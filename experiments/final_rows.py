"""The last evaluation of each seed of run folders, read from their metrics.csv and timings.csv
alone (no replay), as a markdown table: the issue's targets per seed.

    python experiments/final_rows.py RUN_DIR [RUN_DIR ...]

Columns: env steps and episodes; `validation` and `evaluation` (optimality_validation and
optimality_random: the mean return over the shipped oracle's on the first 64 validation and
evaluation layouts); goals from those 64 evaluation layouts and from all 256; the fixed layouts'
optimality and goals; `fall`, the largest fall of the evaluation optimality over the last
quarter of the run's evaluations, relative to the best before it in that quarter; the env steps
at which the validation curve first reached 0.95; the training wall time (the chunks' seconds
summed, compiles included; all seeds of a folder train together).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from gdqn_jax import runs


def rows_of(run: Path) -> list[list[str]]:
    metrics = runs.read_csv(run / "metrics.csv")
    wall = sum(float(t["chunk_seconds"]) for t in runs.read_csv(run / "timings.csv")
               if t["chunk_seconds"])
    out = []
    for seed in sorted({r["seed"] for r in metrics}, key=int):
        mine = [r for r in metrics if r["seed"] == seed]
        last = mine[-1]
        opt = np.asarray([float(r["optimality_random"]) for r in mine])
        quarter = opt[len(opt) * 3 // 4:]
        fall = float(np.max(np.maximum.accumulate(quarter) - quarter)
                     / np.max(quarter)) if len(quarter) else 0.0
        reached = next((r["env_steps"] for r in mine
                        if float(r.get("optimality_validation") or "nan") >= 0.95), "never")
        fixed = " / ".join(f"{float(last[f'optimality_{n}']):.3f}"
                           for n in ("left", "middle", "right"))
        goals = sum(int(float(last[f"eval_{n}_goal"])) for n in ("left", "middle", "right"))
        out.append([str(run), seed, last["env_steps"], last["episodes"],
                    f"{float(last['optimality_validation']):.3f}",
                    f"{float(last['optimality_random']):.3f}",
                    f"{float(last['eval_oracle_set_goal_rate']):.2f}",
                    f"{float(last['eval_random_goal_rate']):.3f}",
                    f"{fixed} ({goals}/3)", f"{fall:.3f}", reached, f"{wall:.0f}"])
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+")
    args = ap.parse_args(argv)
    head = ["run", "seed", "env steps", "episodes", "validation", "evaluation", "goals (64)",
            "goals (256)", "fixed L / M / R (goals)", "fall", "0.95 on validation at",
            "train s"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for run in args.runs:
        for row in rows_of(Path(run)):
            print("| " + " | ".join(row) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
