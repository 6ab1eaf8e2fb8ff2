"""The striker recipe's training speed, and the aim search's share of it.

    python experiments/bench_striker.py [--chunk-steps 16000] [--repeats 3] [--acting-only]

Builds the `striker` option set's trainer (16 tables, advice features, the aimed teacher),
compiles one chunk, runs it once to warm up and then `--repeats` times, and prints JSON: env
steps/s (best of the repeats) and, timed alone in the same process, the aim search run twice
per table step (for the observation's features and the next observation's: what searching at
every step rather than once per episode would cost) as a share of the chunk. Run it under
`taskset -c N` for one quiet core. To compare with an older revision, run the same file with
that revision's package first on PYTHONPATH (a `git worktree` of it).
"""

from __future__ import annotations

import argparse
import json

import jax

import gdqn_jax
from gdqn_jax.agents.gdqn import TrainConfig, make_hparams, make_train
from gdqn_jax.agents.option_sets import option_set
from gdqn_jax.bench.common import best_seconds
from gdqn_jax.teachers import aimed


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--chunk-steps", type=int, default=16_000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--acting-only", action="store_true",
                    help="learning never starts: the tables' acting, env steps and stores alone")
    args = ap.parse_args(argv)

    recipe = option_set("striker")
    env, params = gdqn_jax.make()
    cfg = TrainConfig.from_settings(recipe["config"], chunk_steps=args.chunk_steps,
                                    total_steps=args.chunk_steps * 10)
    if args.acting_only:
        cfg = cfg.with_settings(learning_starts=10 ** 9)
    hp = make_hparams("gdqn", **recipe["hparams"])
    trainer = make_train(cfg, env, params)
    ts = jax.jit(trainer.init)(jax.random.key(0), hp)
    chunk = jax.jit(trainer.run_chunk)
    ts, _ = chunk(ts, hp)  # compile, and leave learning_starts behind
    jax.block_until_ready(ts)
    state = {"ts": ts}

    def one_chunk():
        state["ts"], m = chunk(state["ts"], hp)
        return m

    chunk_s = best_seconds(one_chunk, repeats=args.repeats)

    # the search alone: 2 per table and scan step, on the tables' current pucks
    pucks = state["ts"].env_state.puck_pos
    bonus = cfg.guidance.aim_goal_bonus

    @jax.jit
    def searches(pucks):
        def body(p, _):
            a = jax.vmap(lambda q: aimed.aim(q, params, bonus))(p)
            b = jax.vmap(lambda q: aimed.aim(q, params, bonus))(p + 1e-3 * a[:, None])
            return p + 1e-6 * (a + b)[:, None], None
        return jax.lax.scan(body, pucks, None, length=cfg.scan_steps)[0]

    searches(pucks).block_until_ready()
    search_s = best_seconds(searches, pucks, repeats=args.repeats)
    print(json.dumps({
        "chunk_env_steps": args.chunk_steps,
        "acting_only": args.acting_only,
        "chunk_s": round(chunk_s, 3),
        "env_steps_per_s": round(args.chunk_steps / chunk_s),
        "two_searches_per_table_step_s": round(search_s, 3),
        "package": gdqn_jax.__file__,
        "jax": jax.__version__,
        "device": jax.devices()[0].device_kind,
    }))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
