"""Env stepping speed alone: the `env` part of `gdqn-jax bench` (see gdqn_jax/bench.py).

    python experiments/bench_env.py [--batches 1,64,1024,16384,65536] [--budget 2000000]
                                    [--gym-steps 2000] [--out FILE.json]

The JAX env under jit(vmap) in a scan against the Gymnasium face one step at a time, both in this
one run, compile time apart from run time. `gdqn-jax bench --only env` gives the same figures
inside the full report.
"""

from __future__ import annotations

import argparse

from gdqn_jax import bench


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--batches", default="1,64,1024,16384,65536")
    parser.add_argument("--budget", type=int, default=bench.BenchConfig.env_step_budget,
                        help="env steps per timed call; steps = budget / layouts")
    parser.add_argument("--gym-steps", type=int, default=bench.BenchConfig.gym_steps)
    parser.add_argument("--preset", default="paper")
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    cfg = bench.BenchConfig(env_batches=tuple(int(b) for b in args.batches.split(",")),
                            env_step_budget=args.budget, gym_steps=args.gym_steps,
                            preset=args.preset)
    results = {"machine": bench.machine(), "versions": bench.package_versions(),
               "env": bench.bench_env(cfg)}
    ratio = bench.compute_ratios({"env": results["env"]})["env_vmapped_over_gym"]
    results["env_vmapped_over_gym"] = ratio
    print(f"best vmapped / gymnasium: {ratio:,.0f}x")
    if args.out:
        from gdqn_jax.runs import write_json

        write_json(args.out, results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
