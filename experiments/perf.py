"""Where the trainers' time goes (docs/performance.md), one subcommand each:

    taskset -c 0 python experiments/perf.py trainer [--steps 3000] [--repeats 3]
    taskset -c 0 python experiments/perf.py advice [--chunk-steps 16000] [--acting-only]

`trainer`: a one-seed GDQN trainer chunk (the paper's network, batch and buffer) by part, each
part timed alone in the same process as a `lax.scan` of `--steps` steps; one JSON line of
microseconds per step:

- ``trainer``: `run_chunk` itself, past learning_starts (every step learns);
- ``acting``: the same chunk with learning never starting: act, env step with auto-reset,
  the buffer insert and the bookkeeping;
- ``env``: the env step with auto-reset alone (the teacher's action);
- ``insert``: the replay buffer's insert of one transition alone;
- ``update``: the bare update on a sampled minibatch (`gdqn-jax bench`'s ceiling);
- ``sample``: the minibatch sampling alone.

`trainer - acting` is what learning costs inside the trainer; against `update`, the rest is
the learning gate and the target schedule.

`advice`: the advice recipe's trainer (16 tables, the teacher's action as an input, the aimed
teacher) compiled, warmed up once and run `--repeats` times: env steps/s (best of the repeats)
and, timed alone, the aim search run twice per table step (what searching at every step rather
than once per episode would cost). Run either under `taskset -c N` for one quiet core; to
compare with an older revision, run the same file with that revision's package first on
PYTHONPATH (a `git worktree` of it).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys

import jax
import jax.numpy as jnp

import gdqn_jax
from gdqn_jax.agents.gdqn import TrainConfig, make_hparams, make_train
from gdqn_jax.bench.common import best_seconds


def cmd_trainer(args) -> int:
    from gdqn_jax.agents import replay
    from gdqn_jax.bench.ceiling import make_update, random_transitions
    from gdqn_jax.bench.common import BenchConfig
    from gdqn_jax.env import step_autoreset
    from gdqn_jax.teachers import teacher_action

    n = args.steps
    env, params = gdqn_jax.make()
    hp = make_hparams("gdqn")
    rows = {}
    for name, starts in (("trainer", 1_000), ("acting", 10 ** 9)):
        cfg = TrainConfig.from_settings(chunk_steps=n, total_steps=n * 10, learning_starts=starts)
        trainer = make_train(cfg, env, params)
        ts = jax.jit(trainer.init)(jax.random.key(0), hp)
        chunk = jax.jit(trainer.run_chunk)
        ts, _ = chunk(ts, hp)  # past learning_starts
        rows[name] = best_seconds(lambda t, chunk=chunk: chunk(t, hp)[1], ts,
                                  repeats=args.repeats)
    _, state = env.reset(jax.random.key(1), params)

    @jax.jit
    def env_steps(state):
        def body(s, k):
            _, s, _, _, _, _ = step_autoreset(env, k, s, teacher_action(s, params), params)
            return s, None
        return jax.lax.scan(body, state, jax.random.split(jax.random.key(2), n))[0]

    rows["env"] = best_seconds(env_steps, state, repeats=args.repeats)
    bench = BenchConfig()
    buffer = replay.make_replay(bench.buffer_size, bench.batch_size)
    example = jax.tree.map(lambda x: x[0], random_transitions(jax.random.key(0), 1))
    buf = jax.jit(lambda key: buffer.add_batch(
        buffer.init(example), random_transitions(key, bench.buffer_size)))(jax.random.key(1))
    items = random_transitions(jax.random.key(3), n)

    @jax.jit
    def inserts(buf):
        return jax.lax.scan(lambda b, t: (buffer.add(b, t), None), buf, items)[0]

    rows["insert"] = best_seconds(inserts, buf, repeats=args.repeats)

    @jax.jit
    def samples(buf):
        def body(acc, k):
            return acc + jnp.sum(buffer.sample(buf, k).reward), None
        return jax.lax.scan(body, jnp.float32(0), jax.random.split(jax.random.key(4), n))[0]

    rows["sample"] = best_seconds(samples, buf, repeats=args.repeats)
    init, update, _ = make_update(dataclasses.replace(bench))
    carry = (*init(jax.random.key(5)), jax.random.key(6))

    @jax.jit
    def updates(carry):
        def body(c, _):
            p, t, o, key = c
            key, k = jax.random.split(key)
            p, o, loss = update(p, t, o, buffer.sample(buf, k))
            return (p, t, o, key), loss
        return jax.lax.scan(body, carry, None, length=n)[0]

    rows["update"] = best_seconds(updates, carry, repeats=args.repeats)
    us = {k: round(v / n * 1e6, 1) for k, v in rows.items()}
    print(json.dumps({"us_per_step": us, "steps": n, "jax": jax.__version__}))
    return 0


def advice_recipe() -> dict:
    """The advice recipe's option set, under its name or its earlier one (`striker`)."""
    from gdqn_jax.agents.option_sets import option_set

    try:
        return option_set("advice")
    except (KeyError, ValueError, SystemExit):
        return option_set("striker")


def cmd_advice(args) -> int:
    from gdqn_jax.teachers import aimed

    recipe = advice_recipe()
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
        "chunk_env_steps": args.chunk_steps, "acting_only": args.acting_only,
        "chunk_s": round(chunk_s, 3), "env_steps_per_s": round(args.chunk_steps / chunk_s),
        "two_searches_per_table_step_s": round(search_s, 3), "package": gdqn_jax.__file__,
        "jax": jax.__version__, "device": jax.devices()[0].device_kind,
    }))
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="\n".join(__doc__.splitlines()[1:]))
    sub = p.add_subparsers(dest="command", required=True)
    t = sub.add_parser("trainer", help="a one-seed GDQN trainer chunk, by part")
    t.add_argument("--steps", type=int, default=3000)
    t.add_argument("--repeats", type=int, default=3)
    t.set_defaults(cmd=cmd_trainer)
    a = sub.add_parser("advice", help="the advice recipe's env steps/s and the aim search's "
                                      "share of it")
    a.add_argument("--chunk-steps", type=int, default=16_000)
    a.add_argument("--repeats", type=int, default=3)
    a.add_argument("--acting-only", action="store_true",
                   help="learning never starts: the tables' acting, env steps and stores alone")
    a.set_defaults(cmd=cmd_advice)
    args = p.parse_args(argv)
    return args.cmd(args)


if __name__ == "__main__":
    sys.exit(main())
