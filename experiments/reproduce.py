"""Run the paper's experiments and draw their figures: the driver behind the make targets.

    python experiments/reproduce.py run fig-ddqn [fig-all ablations sweep-core] [--quick]
    python experiments/reproduce.py plot fig-ddqn [...]      # figures from the results folders
    python experiments/reproduce.py summary                  # results/summary.md
    python experiments/reproduce.py all [--quick]            # every run, figure and the summary
    python experiments/reproduce.py plan [--quick]           # what each target trains

Each experiment is gdqn_jax/configs/experiments/<name>.json (sweeps: its sweeps/<NAME>.json,
named sweep-NAME). A run is one vmapped program (points x seeds) writing one run folder under
RESULTS/<name>/; re-running an interrupted target resumes each run from its checkpoint and skips
finished ones. --quick shrinks every run to a smoke check and defaults RESULTS to results/quick.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path

from gdqn_jax.reproduce import (
    EXPERIMENTS_DIR,
    ExperimentError,
    load_experiment,
    run_experiment,
    write_summary,
)

ALL = ("fig-ddqn", "fig-all", "ablations", "ablations-striker", "sweep-core")


def _names(names):
    return [n.replace("sweep:", "sweep-") for n in (names or ALL)]


def cmd_run(args) -> None:
    exps = [load_experiment(n, quick=args.quick) for n in _names(args.names)]  # all valid first
    for exp in exps:
        t0 = time.perf_counter()
        run_experiment(exp, args.results, progress=not args.no_progress)
        print(f"[{exp.name}] done in {time.perf_counter() - t0:.0f} s")


def cmd_plot(args) -> None:
    from figures import plot_experiment  # beside this script: on sys.path as it runs

    for name in _names(args.names):
        plot_experiment(args.results, name, Path(args.oracle) if args.oracle else None)


def cmd_summary(args) -> None:
    print(f"wrote {write_summary(args.results)}")


# Env steps per second of a whole vmapped batch, measured on a 2-core CPU (jax 0.10, other jobs
# running): GDQN/DDQN ~1,500 for one seed, ~4,500 from 3 seeds up; DDPG (two networks, two
# updates a step) ~2,600 at 5 seeds. `plan` estimates a target's time from them.
SATURATED_RATE = {"gdqn": 4500.0, "ddqn": 4500.0, "ddpg": 2600.0}


def estimate_seconds(algo: str, batch: int, steps: int) -> float:
    rate = SATURATED_RATE[algo] * min(1.0, batch / 3.0)
    return batch * steps / rate + 30.0  # + compilation


def cmd_plan(args) -> None:
    total, seconds = 0, 0.0
    for name in _names(args.names):
        exp = load_experiment(name, quick=args.quick)
        for run in exp.runs:
            spec = run.spec()
            b = len(spec.batch)
            steps = spec.config.loop.total_steps
            est = estimate_seconds(run.algo, b, steps)
            total += b * steps
            seconds += est
            print(f"{exp.name:>14}/{run.dir:<5} {run.algo:>5}: {len(spec.points)} point(s) x "
                  f"{len(spec.seeds)} seed(s) = {b:>2} runs x {steps:,} steps = "
                  f"{b * steps:>10,} env steps, ~{est / 60:.0f} min")
    print(f"total {total:,} env steps, ~{seconds / 60:.0f} min at the measured rates (slower "
          "when other jobs share the CPU)")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("command", choices=["run", "plot", "summary", "all", "plan"])
    parser.add_argument("names", nargs="*", help=f"experiments (default: {' '.join(ALL)}); "
                        f"definitions in {EXPERIMENTS_DIR}")
    parser.add_argument("--quick", action="store_true", help="a smoke run of every experiment")
    parser.add_argument("--results", default=None,
                        help="results root (default: results, or results/quick with --quick)")
    parser.add_argument("--oracle", default=None)
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    # A terminated driver unwinds like an interrupted one, so the session's wall time is kept.
    signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum))
    if args.results is None:
        args.results = "results/quick" if args.quick else "results"
    try:
        if args.command in ("run", "all"):
            cmd_run(args)
        if args.command in ("plot", "all"):
            cmd_plot(args)
        if args.command in ("summary", "all"):
            cmd_summary(args)
        if args.command == "plan":
            cmd_plan(args)
    except ExperimentError as err:
        print(f"reproduce: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
