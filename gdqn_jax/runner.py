"""The host side of a training run: chunks, progress, evaluation, metrics and checkpoints.

A batch of B = points x seeds runs as one vmapped program: `jit(vmap(run_chunk))` is compiled
once and called for every chunk. Between chunks the host evaluates, writes metrics.csv (only
quantities the seed determines), timings.csv (wall-clock, kept apart) and an atomic checkpoint.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.metadata
import platform
import time
from pathlib import Path
from typing import Any

import chex
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec
from tqdm.auto import tqdm

import gdqn_jax
from gdqn_jax import goal_eval, runs
from gdqn_jax.agents import gdqn
from gdqn_jax.agents.common import make_env
from gdqn_jax.agents.registry import algo_module, make_train
from gdqn_jax.env.params import make_params
from gdqn_jax.env.strike import StrikeEnv
from gdqn_jax.evaluate import FIXED_NAMES, make_eval_set, make_evaluate
from gdqn_jax.goal_eval import goal_columns, goal_oracle_means
from gdqn_jax.oracle.results import shipped_best_returns, shipped_oracle, summary
from gdqn_jax.runs import RunSpec  # its home was this module; still importable from here

METRIC_COLUMNS = [
    "point", "seed", "env_steps", "episodes", "updates", "train_return", "train_goal_rate",
    "loss", "epsilon", "target_period", "target_copies",
    "eval_random_return", "eval_random_goal_rate", "eval_random_strike_rate", "eval_random_steps",
    *[f"eval_{n}_{k}" for n in FIXED_NAMES for k in ("return", "goal", "strike", "steps")],
    "mean_q",
    *[f"optimality_{n}" for n in (*FIXED_NAMES, "mean")],
    # on the first K random evaluation layouts, which the shipped random-layout oracle planned
    "eval_oracle_set_return", "eval_oracle_set_goal_rate", "optimality_random",
    "oracle_random_goal_rate",
]
# with TrainConfig.num_validation_layouts > 0 only (`metric_columns`): the validation curve
VALIDATION_COLUMNS = ["eval_validation_return", "eval_validation_goal_rate",
                      "optimality_validation"]
TIMING_COLUMNS = ["env_steps", "chunk_seconds", "eval_seconds", "steps_per_second",
                  "compile_seconds"]
PACKAGES = ("jax", "jaxlib", "flax", "optax", "chex", "gymnasium", "numpy")


def value_column(config) -> str:
    """The name of the evaluation's mean network output: "mean_q" (mean max_a Q), or for a run
    whose network learns no values (guidance.loss == "imitation", a DAgger copy, whose outputs
    are logits) "mean_logit"."""
    return "mean_logit" if config.guidance.loss == "imitation" else "mean_q"


def metric_columns(config) -> list[str]:
    """The columns of a run's metrics.csv: METRIC_COLUMNS (with `value_column`'s name), then the
    validation curve's where the run plays the validation layouts (older runs' files keep their
    columns), then a goal run's per-skill ones (`goal_eval.goal_columns`)."""
    validation = config.evaluation.num_validation_layouts
    value = value_column(config)
    return ([value if c == "mean_q" else c for c in METRIC_COLUMNS]
            + (VALIDATION_COLUMNS if validation else [])
            + (goal_columns() if config.task.goals else []))


class NonFiniteLoss(RuntimeError):
    pass


def package_versions() -> dict[str, str]:
    out = {"python": platform.python_version(), "gdqn_jax": gdqn_jax.__version__}
    for name in PACKAGES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = "missing"
    return out


def stack_points(points: list):
    return jax.tree.map(lambda *xs: jnp.stack(xs), *points)


def build(spec: RunSpec):
    """The env, the trainer and the batched, compiled functions of a run."""
    config = spec.config
    env, env_params = make_env(config)
    trainer = make_train(config, env, env_params)
    eval_set = _eval_set(config.preset, tuple(tuple(kv) for kv in config.env_overrides),
                         config.evaluation.num_eval_layouts, config.evaluation.eval_seed,
                         config.evaluation.num_validation_layouts, config.task.history)
    oracle_count = int(spec.oracle_random["count"]) if spec.oracle_random else 0
    if config.task.goals:
        evaluate = _goal_run_evaluate(config, env_params, eval_set, trainer, oracle_count)
    else:
        evaluate = make_evaluate(env, env_params, eval_set, trainer.policy, trainer.value,
                                 trainer.continuous, oracle_count)
    hp_points = [algo_module(config.algo).make_hparams(config.algo, **p) for p in spec.points]
    batch = spec.batch
    if not batch:
        raise ValueError(f"process {spec.part_index} of {spec.part_count} owns no sweep element")
    hparams = stack_points([hp_points[p] for p, _ in batch])
    keys = jnp.stack([jax.random.key(s) for _, s in batch])
    sharding = batch_sharding(len(batch))
    if sharding is not None:
        hparams, keys = jax.device_put((hparams, keys), sharding)
    init = batched_init(trainer)
    if sharding is not None:  # every leaf on the batch axis, as each chunk returns it
        init = lambda k, hp, f=init: jax.device_put(f(k, hp), sharding)
    # The chunk must compile once per run: assert_max_traces turns a silent retrace into an error.
    # chex counts traces per wrapped function's code, so a new run in this process starts at 0.
    chex.clear_trace_counter()
    # A batch of one skips the vmap (its transposed matmuls are slower on a CPU); the numbers
    # are the same bits. The state is donated: the loop never reads a chunk's input again.
    traced = chex.assert_max_traces(trainer.run_chunk, n=1)
    if len(batch) == 1:
        one = lambda x: x[0]
        batched = lambda ts, hp: jax.tree.map(lambda x: x[None], traced(
            jax.tree.map(one, ts), jax.tree.map(one, hp)))
        run_chunk = jax.jit(batched, donate_argnums=0)
    else:
        run_chunk = jax.jit(jax.vmap(traced), donate_argnums=0)
    return dict(
        env=env,
        env_params=env_params,
        trainer=trainer,
        hparams=hparams,
        keys=keys,
        init=init,
        run_chunk=run_chunk,
        evaluate=jax.jit(jax.vmap(evaluate)),
        eval_set=eval_set,
    )


def _goal_run_evaluate(config, params, eval_set, trainer, oracle_count: int):
    """A goal run's evaluation: the striking env's columns at the fixed goal (direct, y_g = 0),
    and the per-skill columns over the goal sets (`goal_eval`)."""
    centre = jnp.zeros(2, jnp.float32)

    def with_centre(obs):
        return jnp.concatenate([obs, jnp.broadcast_to(centre, obs.shape[:-1] + (2,))], -1)

    base = make_evaluate(StrikeEnv(config.preset), params.env, eval_set,
                         lambda p, obs: trainer.policy(p, with_centre(obs)),
                         lambda p, obs: trainer.value(p, with_centre(obs)), False, oracle_count)
    reward = config.task.goal_reward
    goal_set = goal_eval.make_goal_eval_set(params.env, config.preset, not config.env_overrides,
                                            reward)
    goals = goal_eval.make_goal_evaluate(params.env, goal_set, trainer.policy, params.reward)
    return lambda net_params: {**base(net_params), **goals(net_params)}


@functools.lru_cache(maxsize=8)
def _eval_set(preset: str, env_overrides: tuple, num_layouts: int, seed: int,
              num_validation: int = 0, history: bool = False):
    """The evaluation set of a run, made once per process for each (preset, env, size, seed,
    validation size, history): the runs one process builds (a sweep's resumed parts, a test
    session) share it. Its arrays are never written to."""
    env, env_params = gdqn_jax.make(preset=preset, **dict(env_overrides))
    if history:  # its value sample is of the observations with their history
        env = StrikeEnv(env.preset, env.task, env.draws, history=True)
    return make_eval_set(env, env_params, preset, num_layouts, seed, num_validation)


def batched_init(trainer):
    """`init(keys [B], hparams [B, ...]) -> TrainState [B, ...]`, jitted: one element at a time
    (lax.map, not vmap). The same bits, as each element draws from its own key; a one-time
    program, so its run time does not matter, and under XLA's legacy CPU emitters (which the
    test suite uses) a vmapped parameter init compiles several times slower."""
    return jax.jit(lambda keys, hp: jax.lax.map(lambda a: trainer.init(*a), (keys, hp)))


def default_oracle(config: gdqn.TrainConfig) -> dict[str, float] | None:
    """The planner's best fixed-layout returns shipped for an unmodified preset
    (gdqn_jax/oracle/data/, written by `gdqn-jax oracle --layouts fixed`), else None: with env
    overrides the optimum moves, and only a new oracle run can say where."""
    # A longer episode cap cannot raise the optimum (the oracle's strikes end in under 60 steps
    # and every later step costs r_time), so the preset's oracle still holds for it.
    overrides = dict(config.env_overrides)
    cap = overrides.pop("max_steps_in_episode", None)
    if overrides or (cap is not None and cap < 150):
        return None
    table = shipped_best_returns(config.preset, "fixed")
    return {n: table[n] for n in FIXED_NAMES} if all(n in table for n in FIXED_NAMES) else None


def default_oracle_random(config: gdqn.TrainConfig) -> dict[str, float] | None:
    """The shipped oracle of the first random evaluation layouts (`gdqn-jax oracle --layouts
    eval`, gdqn_jax/oracle/data/PRESET_eval.json): {"count", "best_return", "goal_rate"}, for the
    default evaluation set (256 layouts from eval_seed 2024) of an unmodified preset, else None."""
    plain = gdqn.TrainConfig()
    if default_oracle(config) is None or (config.evaluation.num_eval_layouts,
                                          config.evaluation.eval_seed) != (
            plain.evaluation.num_eval_layouts, plain.evaluation.eval_seed):
        return None
    data = shipped_oracle(config.preset, "eval")
    return None if data is None else summary(data)


def default_oracle_validation(config: gdqn.TrainConfig) -> dict[str, float] | None:
    """The shipped validation oracle (gdqn_jax/oracle/data/PRESET_validation.json) over the run's
    first num_validation_layouts validation layouts: {"count", "best_return" (their mean),
    "goal_rate"}, for an unmodified preset whose file planned that many, else None."""
    count = config.evaluation.num_validation_layouts
    if not count or default_oracle(config) is None:
        return None
    data = shipped_oracle(config.preset, "validation")
    if data is None or len(data["layouts"]) < count:
        return None
    return summary({**data, "layouts": data["layouts"][:count]})


def batch_sharding(batch_size: int):
    """Split the leading (seeds x points) axis over this process's devices: a 1-D Mesh and a
    NamedSharding, so the same program uses every local GPU, or every forced host device on a
    CPU. None with one device, or when the batch does not divide evenly (then it runs whole)."""
    devices = jax.local_devices()
    if len(devices) < 2 or batch_size % len(devices):
        return None
    return NamedSharding(Mesh(np.asarray(devices), ("batch",)), PartitionSpec("batch"))


def metric_rows(spec: RunSpec, ts, chunk_metrics, evals) -> list[dict]:
    host = jax.device_get
    ev = {k: np.asarray(v) for k, v in host(evals).items()}
    cm = None if chunk_metrics is None else {k: np.asarray(v) for k, v in
                                             host(chunk_metrics)._asdict().items()}
    steps = np.asarray(host(ts.env_steps))
    episodes = np.asarray(host(ts.episodes))
    updates = np.asarray(host(ts.updates))
    goal_means = {}
    if spec.config.task.goals:
        goal_means = goal_oracle_means(make_params(spec.config.preset), spec.config.preset,
                                       not spec.config.env_overrides, spec.config.task.goal_reward)
    rows = []
    for b, (p, s) in enumerate(spec.batch):
        row = {"point": p, "seed": s, "env_steps": int(steps[b]), "episodes": int(episodes[b]),
               "updates": int(updates[b])}
        if cm is not None:
            row.update(train_return=cm["train_return"][b], train_goal_rate=cm["train_goal_rate"][b],
                       loss=cm["loss"][b], epsilon=cm["epsilon"][b],
                       target_period=cm["target_period"][b],
                       target_copies=int(cm["target_copies"][b]))
        row.update({k: v[b] for k, v in ev.items()})
        if "mean_q" in row:
            row[value_column(spec.config)] = row.pop("mean_q")
        if spec.oracle:
            ratios = [float(row[f"eval_{n}_return"]) / spec.oracle[n] for n in FIXED_NAMES]
            row.update({f"optimality_{n}": r for n, r in zip(FIXED_NAMES, ratios, strict=True)})
            row["optimality_mean"] = float(np.mean(ratios))
        if spec.oracle_random:
            row["optimality_random"] = (float(row["eval_oracle_set_return"])
                                        / spec.oracle_random["best_return"])
            row["oracle_random_goal_rate"] = spec.oracle_random["goal_rate"]
        if spec.oracle_validation and "eval_validation_return" in row:
            row["optimality_validation"] = (float(row["eval_validation_return"])
                                            / spec.oracle_validation["best_return"])
        for (split, skill), best in goal_means.items():
            tag = f"goal_{split}_{skill}"
            row[f"optimality_{tag}"] = float(row[f"return_{tag}"]) / best
        rows.append(row)
    return rows


def train_run(spec: RunSpec, out: Path | str, *, resume: bool = False, progress: bool = True,
              log=print, on_rows=None) -> dict[str, Any]:
    """Train (or resume) the run `spec` in folder `out`. Returns the final state and rows.

    on_rows(rows), if given, gets each evaluation's new rows once they are in metrics.csv (and,
    after a chunk, in the checkpoint): the run logs of `gdqn_jax.tracking`. It runs on the host
    and changes neither the program nor the files."""
    out = Path(out)
    prog = build(spec)
    template = prog["init"](prog["keys"], prog["hparams"])
    if resume:
        ts, meta = runs.load_checkpoint(out, template)
        # back onto the template's devices, so a sharded run resumes sharded; a leaf the template
        # leaves uncommitted stays uncommitted, so the chunk and the evaluation get the arguments
        # of a fresh run (a committed copy is another program: a second compile, same numbers)
        ts = jax.tree.map(lambda t, r: jax.device_put(r, t.sharding) if t.committed else r,
                          template, ts)
        rows = [r for r in runs.read_csv(out / "metrics.csv")
                if int(r["env_steps"]) <= meta["env_steps"]]
        timings = [r for r in runs.read_csv(out / "timings.csv")
                   if int(r["env_steps"]) <= meta["env_steps"]]
        done_steps = meta["env_steps"]
    else:
        ts = template
        rows = metric_rows(spec, ts, None, prog["evaluate"](ts.policy_params))
        timings, done_steps = [], 0
        runs.write_json(out / "config.json", {**spec.to_json(), "versions": package_versions(),
                                             "env_params": _env_params_json(prog["env_params"]),
                                             "hparams_resolved": _hparams_json(spec)})
        runs.write_csv(out / "metrics.csv", rows, metric_columns(spec.config))
        if on_rows is not None:
            on_rows(rows)
    config = spec.config
    if done_steps % config.loop.chunk_steps:
        raise runs.RunFolderError(f"checkpoint at step {done_steps} is not on a chunk boundary")
    remaining = (config.loop.total_steps - done_steps) // config.loop.chunk_steps
    bar = _progress(config.loop.total_steps, done_steps, progress)
    first = True
    for _ in range(max(remaining, 0)):
        t0 = time.perf_counter()
        new_ts, cm = prog["run_chunk"](ts, prog["hparams"])
        jax.block_until_ready(new_ts)
        t1 = time.perf_counter()
        bad = np.asarray(cm.first_bad_step)
        if np.any(bad >= 0):
            b = int(np.argmax(bad >= 0))
            p, s = spec.batch[b]
            raise NonFiniteLoss(
                f"non-finite loss at env step {int(bad[b])} (point {p}, seed {s}); the last good "
                f"checkpoint (step {done_steps}) is kept in {out}"
            )
        evals = prog["evaluate"](new_ts.policy_params)
        new_rows = metric_rows(spec, new_ts, cm, evals)
        t2 = time.perf_counter()
        ts = new_ts
        done_steps += config.loop.chunk_steps
        rows += new_rows
        timings.append({"env_steps": done_steps, "chunk_seconds": t1 - t0,
                        "eval_seconds": t2 - t1,
                        "steps_per_second": config.loop.chunk_steps * len(spec.batch) / (t1 - t0),
                        "compile_seconds": "first" if first else ""})
        first = False
        # metrics first, then the checkpoint: a resume trims rows past the checkpoint's step.
        runs.write_csv(out / "metrics.csv", rows, metric_columns(spec.config))
        runs.write_csv(out / "timings.csv", timings, TIMING_COLUMNS)
        runs.save_checkpoint(out, ts, {"env_steps": done_steps})
        if on_rows is not None:  # after the checkpoint: a resume never logs a row twice
            on_rows(new_rows)
        bar.update(config.loop.chunk_steps)
        bar.set_postfix(_postfix(new_rows, timings[-1]))
    bar.close()
    return {"state": ts, "rows": rows, "program": prog}


def _postfix(rows, timing) -> dict[str, str]:
    ret = np.mean([float(r["eval_random_return"]) for r in rows])
    goal = np.mean([float(r["eval_random_goal_rate"]) for r in rows])
    eps = np.mean([float(r["episodes"]) for r in rows])
    return {"episodes": f"{eps:.0f}", "sps": f"{timing['steps_per_second']:.0f}",
            "eval_ret": f"{ret:.1f}", "goal": f"{goal:.2f}"}


def _progress(total, initial, enabled):
    return tqdm(total=total, initial=initial, unit="step", disable=not enabled,
                desc="train", dynamic_ncols=True)


def _env_params_json(p) -> dict:
    """The env's params as JSON (a goal run's: the striking env's, and its goal distribution
    under "goals")."""
    if hasattr(p, "goals"):
        return {**_env_params_json(p.env), "goals": _env_params_json(p.goals)}
    return {k: np.asarray(getattr(p, k)).tolist() for k in (f.name for f in dataclasses.fields(p))}


def _hparams_json(spec: RunSpec) -> list[dict]:
    make_hparams = algo_module(spec.config.algo).make_hparams
    resolved = [make_hparams(spec.config.algo, **p) for p in spec.points]
    return [{k: float(v) for k, v in dataclasses.asdict(hp).items()} for hp in resolved]


def final_table(rows: list[dict], spec: RunSpec) -> str:
    """The last evaluation of each batch element as a text table."""
    last = {}
    for r in rows:
        last[(int(r["point"]), int(r["seed"]))] = r
    value = value_column(spec.config)
    head = f"{'point':>5} {'seed':>5} {'steps':>8} {'random':>8} {'goal%':>6} " + " ".join(
        f"{n:>8}" for n in FIXED_NAMES) + f" {value:>10} {'optimal':>8}"
    lines = [head]
    for (p, s), r in sorted(last.items()):
        fixed = " ".join(f"{float(r[f'eval_{n}_return']):8.1f}" for n in FIXED_NAMES)
        lines.append(
            f"{p:>5} {s:>5} {int(r['env_steps']):>8} {float(r['eval_random_return']):8.1f} "
            f"{100 * float(r['eval_random_goal_rate']):6.1f} {fixed} {float(r[value]):10.1f} "
            f"{_fmt_ratio(r.get('optimality_mean'))}"
        )
    if spec.oracle:
        lines.append("optimal: the mean over left, middle, right of the return over the oracle's ("
                     + ", ".join(f"{n} {spec.oracle[n]:.1f}" for n in FIXED_NAMES) + ")")
    return "\n".join(lines)


def _fmt_ratio(value) -> str:
    return f"{float(value):8.3f}" if value not in (None, "") else f"{'-':>8}"
