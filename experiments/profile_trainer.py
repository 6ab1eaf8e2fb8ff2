"""Where a one-seed GDQN trainer chunk spends its time (the paper's network, batch and buffer).

    taskset -c 0 python experiments/profile_trainer.py [--steps 3000] [--repeats 3]

Times, in one process, jitted programs that each do one part of a trainer step as a `lax.scan`
of `--steps` steps, and prints one JSON line per part (microseconds per step) and a total:

- ``trainer``: `run_chunk` itself, past learning_starts (every step learns);
- ``acting``: the same chunk with learning never starting: act, env step with auto-reset,
  the buffer insert and the bookkeeping;
- ``env``: the env step with auto-reset alone (the teacher's action);
- ``insert``: the replay buffer's insert of one transition alone;
- ``update``: the bare update on a sampled minibatch (`gdqn-jax bench`'s ceiling);
- ``sample``: the minibatch sampling alone.

`trainer - acting` is what learning costs inside the trainer; against `update`, the rest is
the learning gate and the target schedule.
"""

from __future__ import annotations

import argparse
import dataclasses
import json

import jax
import jax.numpy as jnp

import gdqn_jax
from gdqn_jax.agents import replay
from gdqn_jax.agents.gdqn import TrainConfig, make_hparams, make_train
from gdqn_jax.bench.ceiling import make_update, random_transitions
from gdqn_jax.bench.common import BenchConfig, best_seconds
from gdqn_jax.env import step_autoreset
from gdqn_jax.teachers import teacher_action


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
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

    obs, state = env.reset(jax.random.key(1), params)

    @jax.jit
    def env_steps(state):
        def body(c, k):
            s = c
            a = teacher_action(s, params)
            _, s, _, _, _, _ = step_autoreset(env, k, s, a, params)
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


if __name__ == "__main__":
    raise SystemExit(main())
