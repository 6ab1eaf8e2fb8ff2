"""The `gdqn-jax` command line: argument parsing and dispatch only.

    gdqn-jax train [--algo gdqn|ddqn] [--preset paper|si] [--seed S] [--num-seeds N]
                   [--total-steps N] [--set name=value ...] [--out DIR]
    gdqn-jax train --resume DIR [--total-steps N]
    gdqn-jax eval DIR
    gdqn-jax migrate DIR                  # rewrite an older checkpoint in the current format
    gdqn-jax play DIR|FILE [--seed S] [--point P] [--layout left|middle|right|x,y] [--gif FILE]
    gdqn-jax export DIR [--seed S] [--point P] [--out FILE]   # the policy without its buffer
    gdqn-jax oracle --layouts fixed|random --out FILE.json
    gdqn-jax bench [--out FILE.json] [--quick] [--only PARTS]
    gdqn-jax settings [--algo A]          # (or --help-settings) every name --set takes

Bad input exits with status 2 and a message naming what was wrong, before anything is written.
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import itertools
import re
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp

import gdqn_jax
from gdqn_jax import plots, runs, skill_values, sweep, threads, tracking
from gdqn_jax.agents import config as settings
from gdqn_jax.agents import option_sets
from gdqn_jax.agents.common import make_env
from gdqn_jax.agents.gdqn import TrainConfig
from gdqn_jax.agents.option_sets import option_set
from gdqn_jax.agents.registry import algo_module
from gdqn_jax.baselines import reference_lines
from gdqn_jax.env import fixed_layouts
from gdqn_jax.env.params import FIELD_NAMES, EnvParams, make_params
from gdqn_jax.env.strike import StrikeEnv
from gdqn_jax.env.tasks import TASKS, task_overrides
from gdqn_jax.oracle import load_oracle
from gdqn_jax.oracle import main as oracle_main
from gdqn_jax.policy import check_layout, controller_policy, export_policy, load_policy, play
from gdqn_jax.runner import (
    NonFiniteLoss,
    RunSpec,
    build,
    default_oracle,
    default_oracle_random,
    default_oracle_validation,
    final_table,
    metric_rows,
    train_run,
)

EXIT_USAGE = 2


class UsageError(ValueError):
    pass


def _parse_sets(items: list[str]) -> dict[str, str]:
    out = {}
    for item in items:
        if "=" not in item:
            raise UsageError(f"--set {item!r}: expected name=value")
        name, value = item.split("=", 1)
        name = name.strip().replace("-", "_")
        if not name:
            raise UsageError(f"--set {item!r}: empty name")
        out[name] = value.strip()
    return out


def _number(name: str, text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise UsageError(f"--set {name}={text!r}: not a number") from None


def split_sets(sets: dict[str, str], algo: str = "gdqn"):
    """Sort --set names into traced hyper-parameters (comma lists make a grid), env params and
    static settings (a flat name or GROUP.NAME). Unknown and retired names are an error."""
    HPARAM_NAMES = algo_module(algo).HPARAM_NAMES  # noqa: N806

    plain = settings.TrainConfig()
    hp, env, cfg = {}, {}, {}
    for name, text in sets.items():
        group, _, field = name.rpartition(".")
        if name in HPARAM_NAMES or name == "distill_steps":  # (the latter read by its caller)
            hp[name] = [_number(name, t) for t in text.split(",")]
        elif name in FIELD_NAMES:
            env[name] = _number(name, text)
        elif field in settings.SETTINGS and group in ("", settings.SETTINGS[field]):
            default = getattr(getattr(plain, settings.SETTINGS[field]), field)
            if isinstance(default, str):
                cfg[field] = text
            elif isinstance(default, bool):
                if text not in ("0", "1"):
                    raise UsageError(f"--set {name}={text!r}: must be 0 or 1")
                cfg[field] = text == "1"
            elif isinstance(default, tuple):
                cfg[field] = tuple(int(t) for t in text.split(","))
            elif isinstance(default, float):
                cfg[field] = _number(name, text)
            else:
                value = _number(name, text)
                if value != int(value):
                    raise UsageError(f"--set {name}={text!r}: must be an integer")
                cfg[field] = int(value)
        elif name in settings.RETIRED:
            raise UsageError(f"--set {settings.retired_message(name)}")
        else:
            raise UsageError(
                f"--set {name}: unknown name; hyper-parameters: {sorted(HPARAM_NAMES)}; "
                f"env parameters: {sorted(FIELD_NAMES)}; settings: {sorted(settings.SETTINGS)} "
                f"(or GROUP.NAME; `gdqn-jax settings` lists them all)"
            )
    names = sorted(hp)
    points = [dict(zip(names, combo, strict=True))
              for combo in itertools.product(*(hp[n] for n in names))]
    return points or [{}], env, cfg


def apply_option_set(name: str, algo: str, points, env, cfg):
    """The option set `name` under the --set values (which win where both give a name)."""
    try:
        base = option_set(name, algo)
    except ValueError as err:
        raise UsageError(str(err)) from None
    sets = {k: str(v) for k, v in {**base["hparams"], **base["config"], **base["env"]}.items()}
    if "hidden" in base["config"] and not isinstance(base["config"]["hidden"], str):
        sets["hidden"] = ",".join(str(h) for h in base["config"]["hidden"])
    try:
        b_points, b_env, b_cfg = split_sets(sets, algo)
    except UsageError as err:
        raise UsageError(f"--hparams {name!r}: {err}") from None
    return ([{**b_points[0], **p} for p in points], {**b_env, **env}, {**b_cfg, **cfg})


def _threads(spec) -> None:
    """Lay the run out on this process's cores before JAX's backend starts (gdqn_jax.threads)."""
    print(f"threading: {threads.configure(len(spec.batch))}", file=sys.stderr)


def cmd_train(args) -> int:
    backends = _log_backends(args)
    if args.resume:
        folder = Path(args.resume)
        if not (folder / "config.json").is_file() or not (folder / runs.CHECKPOINT).is_file():
            raise UsageError(f"--resume {folder}: not a run folder (no config.json/checkpoint)")
        spec = RunSpec.from_json(runs.read_json(folder / "config.json"))
        _threads(spec)
        if args.total_steps is not None:
            spec.config = spec.config.with_settings(total_steps=args.total_steps)
            spec.config.validate()
        out, resume = folder, True
    else:
        spec = spec_from_args(args)
        out = Path(args.out or f"runs/{spec.config.algo}-{spec.config.preset}-s{args.seed}")
        if (out / runs.CHECKPOINT).exists():
            raise UsageError(f"--out {out}: already holds a run; use --resume {out} or a new --out")
        resume = False
    result = _train(spec, out, resume, not args.no_progress, backends, group=out)
    finish(spec, out, result, gif=not args.no_gif, plot=not args.no_plot)
    return 0


def _log_backends(args) -> tuple[str, ...]:
    """The --log backends, checked (known, installed) before anything is written."""
    if not args.log:
        return ()
    return tracking.parse_backends(args.log)


def _train(spec, out: Path, resume: bool, progress: bool, backends: tuple[str, ...],
           group: Path):
    """train_run, with the run logs of `backends` (gdqn_jax.tracking) fed every evaluation's
    rows and closed however the run ends."""
    if not backends:
        return train_run(spec, out, resume=resume, progress=progress)
    logs = tracking.RunLogs(backends, out, tracking.group_name(group))
    try:
        if resume:  # a tracker that cannot start fails now, not after the first chunk
            logs.open()
        result = train_run(spec, out, resume=resume, progress=progress, on_rows=logs)
    except BaseException:
        logs.close(failed=True)
        raise
    logs.close()
    print(f"run logs: {tracking.describe(backends, out)}")
    return result


def spec_from_args(args, part_index: int = 0, part_count: int = 1):
    """A validated RunSpec from the train flags (ValueError naming what is wrong)."""
    points, env, cfg = split_sets(_parse_sets(args.set), args.algo)
    set_name = getattr(args, "hparams", None)
    if set_name:
        set_name, note = option_sets.renamed(set_name)
        if note:
            print(note, file=sys.stderr)
        points, env, cfg = apply_option_set(set_name, args.algo, points, env, cfg)
    if getattr(args, "task", None):
        env = {**task_overrides(args.task, args.preset), **env}
    make_hparams = algo_module(args.algo).make_hparams
    if args.num_seeds < 1:
        raise UsageError(f"--num-seeds {args.num_seeds}: must be at least 1")
    config = TrainConfig.from_settings(cfg, algo=args.algo, preset=args.preset,
                                       env_overrides=tuple(sorted(env.items())))
    if args.total_steps is not None:
        config = config.with_settings(total_steps=args.total_steps)
    points, loss = settings.read_distill_steps(points, config.loop.total_steps)
    if loss:  # the old spelling of a run with no TD term
        print(f"note: distill_steps beyond the run is loss={loss!r} now", file=sys.stderr)
        config = config.with_settings(loss=loss)
    config.validate()
    # before the first array: JAX's CPU backend starts with the threading chosen here
    full = len(points) * args.num_seeds
    print(f"threading: {threads.configure(len(range(part_index, full, part_count)))}",
          file=sys.stderr)
    gdqn_jax.make(preset=config.preset, **env)  # validates the env overrides
    make_env(config)  # and the goal distribution against the preset
    for p in points:
        make_hparams(config.algo, **p)
    seeds = list(range(args.seed, args.seed + args.num_seeds))
    if getattr(args, "oracle", None):
        try:
            table = load_oracle(args.oracle)
            oracle = {n: float(table[n]) for n in ("left", "middle", "right")}
        except (OSError, KeyError, TypeError, ValueError) as err:
            raise UsageError(f"--oracle {args.oracle}: no fixed-layout oracle ({err})") from None
    else:
        oracle = default_oracle(config)
    spec = RunSpec(config, points, seeds, part_index, part_count, oracle,
                   set_name, default_oracle_random(config),
                   default_oracle_validation(config))
    if not spec.batch:
        raise UsageError(f"--process-id {part_index}: no sweep element for this process "
                         f"({len(spec.full_batch)} elements over {part_count} processes)")
    return spec


def cmd_sweep(args) -> int:
    """A sweep, possibly one process of several; resumes a part that has a checkpoint."""
    backends = _log_backends(args)
    if args.merge:
        rows = sweep.merge(args.merge)
        print(f"merged {len(rows)} rows into {Path(args.merge) / 'metrics.csv'}")
        return 0
    if not args.out:
        raise UsageError("--out DIR is required for a sweep")
    n, i, coordinator = sweep.process_from_env(args.num_processes, args.process_id,
                                               args.coordinator)
    # JAX's runtime must start before any array exists; then validate, before anything is written
    sweep.distributed_init(coordinator, n, i)
    spec = spec_from_args(args, i, n)
    out = sweep.part_dir(args.out, i, n) if n > 1 else Path(args.out)
    resume = (out / runs.CHECKPOINT).exists()
    if resume:  # an interrupted sweep goes on from its checkpoint, to the steps asked for now
        saved = RunSpec.from_json(runs.read_json(out / "config.json"))
        saved.config = saved.config.with_settings(total_steps=spec.config.loop.total_steps)
        spec = saved
    result = _train(spec, out, resume, not args.no_progress, backends, group=Path(args.out))
    if n == 1:
        finish(spec, out, result, gif=not args.no_gif, plot=not args.no_plot)
    else:
        print(f"process {i} of {n} wrote {out}; join the parts with: gdqn-jax sweep --merge "
              f"{args.out}")
    return 0


def finish(spec, out: Path, result, gif: bool = True, plot: bool = True) -> None:
    """The run folder's figure, the GIF of the learned strike and the printed table."""
    rows = runs.read_csv(out / "metrics.csv")
    if plot:
        config = spec.config
        labels = plots.point_labels(spec.points,
                                    plots.option_set_name(spec.option_set) or config.algo)
        oracle, teacher = reference_lines(spec, result["program"])
        plots.plot_curves(rows, out / "curves.png", labels=labels, oracle=oracle,
                          teacher=teacher,
                          title=plots.run_title(config.algo, config.preset, spec.option_set))
    if gif:
        _learned_gif(result, out)
    print(final_table(rows, spec))
    print(f"run folder: {out}")


def _learned_gif(result, out: Path) -> None:
    """The first batch element's greedy strike from the left layout, as a GIF."""
    try:
        from gdqn_jax.wrappers import render
    except ImportError:
        return
    prog = result["program"]
    params = jax.tree.map(lambda x: x[0], result["state"].policy_params)
    trainer = prog["trainer"]
    env, env_params = prog["env"], prog["env_params"]
    left = prog["eval_set"].fixed_layouts[0]
    greedy = jax.jit(lambda obs: trainer.policy(params, obs))
    if hasattr(env_params, "goals"):  # a goal run strikes at the centre, straight (y_g = 0)
        env, env_params = StrikeEnv(env.preset), env_params.env
        greedy = jax.jit(lambda obs: trainer.policy(params, jnp.concatenate([obs, jnp.zeros(2)])))
    if trainer.continuous:  # a continuous policy is drawn through the nearest grid action
        greedy = jax.jit(lambda obs: env.project(trainer.policy(params, obs), env_params))
    policy = lambda state: greedy(env.observation(state))  # traced: the rollout is one program
    frames = render.rollout_frames(env, env_params, tuple(map(float, left)), policy)
    render.write_gif(frames, out / "strike_left.gif")


def cmd_eval(args) -> int:
    folder = Path(args.dir)
    if not (folder / "config.json").is_file():
        raise UsageError(f"{folder}: not a run folder (no config.json)")
    spec = RunSpec.from_json(runs.read_json(folder / "config.json"))
    prog = build(spec)
    template = prog["init"](prog["keys"], prog["hparams"])
    ts, meta = runs.load_checkpoint(folder, template)
    rows = metric_rows(spec, ts, None, prog["evaluate"](ts.policy_params))
    jax.block_until_ready(ts)
    print(f"checkpoint at env step {meta['env_steps']}")
    print(final_table(rows, spec))
    return 0


def cmd_migrate(args) -> int:
    """Rewrite the checkpoint of a run folder (or of each part of a sweep folder) in the current
    format, keeping the old file beside it."""
    folder = Path(args.dir)
    folders = [folder] if (folder / runs.CHECKPOINT).is_file() else sorted(
        p.parent for p in folder.glob(f"part-*-of-*/{runs.CHECKPOINT}"))
    if not folders:
        raise UsageError(f"{folder}: not a run folder (no {runs.CHECKPOINT}, no sweep parts)")
    for f in folders:  # every file checked before any is rewritten
        why = runs.format_refusal(f / runs.CHECKPOINT, runs.checkpoint_format(f))
        if why:
            raise runs.RunFolderError(why)
    for f in folders:
        old, new = runs.migrate_checkpoint(f)
        if old == new:
            print(f"{f / runs.CHECKPOINT}: already format {new}, nothing to do")
        else:
            print(f"{f / runs.CHECKPOINT}: format {old} -> {new} (the old file kept as "
                  f"checkpoint.format{old}.msgpack)")
    return 0


def parse_layout(text: str) -> tuple[str, tuple[float, float] | None]:
    """--layout: a fixed layout's name (its point comes with the run's preset) or x,y."""
    if text in ("left", "middle", "right"):
        return text, None
    parts = text.split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        xy = (float(parts[0]), float(parts[1]))
    except ValueError:
        raise UsageError(f"--layout {text!r}: expected left, middle, right or x,y (two numbers)"
                         ) from None
    return text, xy


def cmd_play(args) -> int:
    """The greedy policy of one seed of a run from a layout: its return, steps and goal, and
    with --gif the strike drawn. Everything is checked before anything is written."""
    name, xy = parse_layout(args.layout)
    if args.gif is not None and not args.gif.lower().endswith(".gif"):
        raise UsageError(f"--gif {args.gif!r}: the file name must end in .gif")
    policy = load_policy(args.dir, seed=args.seed, point=args.point)
    if args.controller:
        try:
            policy = controller_policy(policy)
        except ValueError as err:
            raise UsageError(f"--controller: {err}") from None
    if xy is None:
        xy = fixed_layouts(policy.preset)[name]
    try:
        xy = check_layout(xy, policy.env_params)
    except ValueError as err:
        raise UsageError(f"--layout {args.layout}: {err}") from None
    played = play(policy, xy)
    who = ""
    if args.controller:
        refined = "aim_offset" in policy.params.get("params", {})
        who = ", the refined controller" if refined else ", its learned aim's controller"
    print(f"{policy.folder}: {policy.algo}{who}, point {policy.point}, seed {policy.seed}, "
          f"checkpoint at env step {policy.env_steps}")
    yes = lambda b: "yes" if b else "no"
    print(f"layout {name} ({xy[0]:g}, {xy[1]:g}): return {played.ret:.4f}, steps {played.steps}, "
          f"goal {yes(played.goal)} (strike {yes(played.strike)}, wall {yes(played.wall)})")
    if args.gif is not None:
        from gdqn_jax.wrappers import render

        frames = render.episode_frames(policy.env_params, played.episode)
        path = render.write_gif(frames, args.gif, fps=1.0 / float(policy.env_params.dt))
        print(f"wrote {path}")
    return 0


def cmd_export(args) -> int:
    """One element's policy of a run folder as a small file (gdqn_jax.export)."""
    path, policy = export_policy(args.dir, args.out, seed=args.seed, point=args.point)
    print(f"wrote {path} ({path.stat().st_size:,} bytes): {policy.algo}, point {policy.point}, "
          f"seed {policy.seed}, env step {policy.env_steps}; play it with gdqn-jax play {path}")
    return 0


def cmd_skill_values(args) -> int:
    """Fit a goal run's value head (gdqn_jax.skill_values) and keep it beside its checkpoint,
    where load_policy reads it and choose_skill ranks the goals by it."""
    if (args.pucks is not None and args.pucks < 1) or args.steps < 1 or args.k < 1:
        raise UsageError(f"--pucks {args.pucks}, --steps {args.steps} and --k {args.k}: each "
                         f"must be >= 1")
    if not Path(args.dir).is_dir():
        raise UsageError(f"{args.dir}: not a run folder (the value head is kept beside a run's "
                         f"checkpoint)")
    policy = load_policy(args.dir, seed=args.seed, point=args.point, with_values=False)
    if not hasattr(policy.env_params, "goals"):
        raise UsageError(f"{args.dir}: not a goal-conditioned run (TrainConfig.goals); only a "
                         f"goal run chooses skills")
    t0 = time.perf_counter()
    values = jax.block_until_ready(skill_values.fit_skill_values(
        policy, jax.random.key(args.key), num_pucks=args.pucks, steps=args.steps,
        kind=args.kind, k=args.k))
    seconds = time.perf_counter() - t0
    pucks = skill_values.default_pucks(args.kind) if args.pucks is None else args.pucks
    path = skill_values.save_skill_values(values, policy, {
        "kind": args.kind, "key": args.key, "pucks": pucks, "steps": args.steps, "k": args.k,
        "seconds": round(seconds, 1)})
    print(f"wrote {path}: the value head ({args.kind}) of point {policy.point}, seed "
          f"{policy.seed} at env step {policy.env_steps} ({pucks} pucks x "
          f"{int(values.goals.shape[0])} goals flown, {seconds:.0f} s); "
          f"choose_skill(load_policy({str(args.dir)!r}), obs) ranks by it")
    return 0


def _field_meanings(cls) -> dict[str, str]:
    """A dataclass's field comments (the trailing one, else the lines above), by name."""
    out, above = {}, []
    for line in inspect.getsource(cls).splitlines():
        text = line.strip()
        field = re.match(r"(\w+): [\w.\[\], |]+(?:=.*?)?(?:#\s*(.*))?$", text)
        if text.startswith("#"):
            above.append(text.lstrip("# "))
        elif field and not text.startswith(("def ", "return ")):
            out[field.group(1)] = field.group(2) or " ".join(above)
            above = []
        else:
            above = []
    return out


def settings_rows(algo: str = "gdqn") -> list[tuple[str, str, str, str]]:
    """(name, group, default, meaning) of every name that --set takes: the static settings
    (grouped), the algorithm's traced hyper-parameters and the env's parameters."""
    module = algo_module(algo)
    rows = list(settings.describe())
    hp = module.make_hparams(algo)
    meaning = _field_meanings(type(hp))
    rows += [(n, "hparams", f"{float(getattr(hp, n)):g}", meaning.get(n, ""))
             for n in module.HPARAM_NAMES]
    env = make_params("paper")
    meaning = _field_meanings(EnvParams)
    rows += [(f.name, "env", f"{float(getattr(env, f.name)):g}", meaning.get(f.name, ""))
             for f in dataclasses.fields(EnvParams)]
    return rows


def cmd_settings(args) -> int:
    """Every name --set takes, with its group, default (the paper preset's, for the env) and
    meaning."""
    rows = settings_rows(args.algo)
    width = max(len(r[0]) for r in rows)
    for name, group, default, meaning in rows:
        print(f"{name:<{width}}  {group:<10}  {default:<18}  {meaning}")
    return 0


def cmd_oracle(argv) -> int:
    return oracle_main(argv)


def cmd_bench(argv) -> int:
    from gdqn_jax import bench

    return bench.main(argv)


def _train_flags(t) -> None:
    t.add_argument("--algo", choices=["gdqn", "ddqn", "ddpg"], default="gdqn")
    t.add_argument("--preset", choices=["paper", "si"], default="paper")
    t.add_argument("--task", choices=sorted(TASKS), default=None,
                   help="a named task (gdqn_jax.env.tasks): strike (the default, the puck at "
                        "rest), moving, randomized; its env values go under --set's")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--num-seeds", type=int, default=1)
    t.add_argument("--total-steps", type=int, default=None)
    t.add_argument("--hparams", default=None, metavar="NAME|FILE.json",
                   help="a named option set (paper, authors, ...) or a JSON file of one; "
                        "--set values apply on top")
    t.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="a hyper-parameter (a comma list makes a grid), env or config value")
    t.add_argument("--out", default=None)
    t.add_argument("--oracle", default=None, metavar="FILE.json",
                   help="fixed-layout oracle for the optimality columns (default: the shipped "
                        "one for an unmodified preset)")
    t.add_argument("--no-progress", action="store_true")
    t.add_argument("--no-gif", action="store_true", help="no strike_left.gif of the learned strike")
    t.add_argument("--no-plot", action="store_true",
                   help="no curves.png (its teacher lines play the teacher on the evaluation set)")
    t.add_argument("--log", action="append", default=[], metavar="tensorboard|wandb",
                   help="also log each (point, seed) to TensorBoard or W&B (repeat or comma "
                        "list; needs the log extra: pip install -e '.[log]')")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="gdqn-jax", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    t = sub.add_parser("train", help="train GDQN/DDQN/DDPG (seeds and a hyper-parameter grid)")
    _train_flags(t)
    t.add_argument("--resume", default=None, metavar="DIR")
    w = sub.add_parser("sweep", help="a seeds x hyper-parameter sweep, one process of many")
    _train_flags(w)
    w.add_argument("--num-processes", type=int, default=None)
    w.add_argument("--process-id", type=int, default=None)
    w.add_argument("--coordinator", default=None, metavar="HOST:PORT")
    w.add_argument("--merge", default=None, metavar="DIR", help="join the parts of DIR")
    e = sub.add_parser("eval", help="re-evaluate the last checkpoint of a run folder")
    e.add_argument("dir")
    m = sub.add_parser("migrate", help="rewrite an older checkpoint in the current format")
    m.add_argument("dir")
    pl = sub.add_parser("play", help="play a run's greedy policy from a layout")
    pl.add_argument("dir", metavar="DIR|FILE", help="a run folder or an exported policy file")
    pl.add_argument("--seed", type=int, default=None, help="needed when the run has several")
    pl.add_argument("--point", type=int, default=None, help="needed when the run has several")
    pl.add_argument("--layout", default="left", metavar="left|middle|right|x,y",
                    help="a fixed layout or the puck's x,y (a negative x as --layout=-5,1)")
    pl.add_argument("--gif", default=None, metavar="FILE.gif", help="write the strike as a GIF")
    pl.add_argument("--controller", action="store_true",
                    help="a features=learned_aim run: play the teacher's controller flying "
                         "the run's learned aim (refined, in an aim_refine run) instead of its "
                         "Q-network")
    x = sub.add_parser("export", help="write one seed's policy (networks and config, no replay "
                                      "buffer) to a small file that load_policy and play take")
    x.add_argument("dir")
    x.add_argument("--seed", type=int, default=None, help="needed when the run has several")
    x.add_argument("--point", type=int, default=None, help="needed when the run has several")
    x.add_argument("--out", default=None, metavar="FILE",
                   help="the file to write (default: DIR/policy-point<P>-seed<S>.msgpack)")
    sv = sub.add_parser("skill-values", help="fit a goal run's value head, the skill chooser's "
                                             "ranking (kept beside its checkpoint)")
    sv.add_argument("dir")
    sv.add_argument("--seed", type=int, default=None, help="needed when the run has several")
    sv.add_argument("--point", type=int, default=None, help="needed when the run has several")
    sv.add_argument("--key", type=int, default=0, help="the key of the spawn-box pucks flown")
    sv.add_argument("--kind", choices=skill_values.VALUE_KINDS, default="memory",
                    help="memory: the flights kept, a puck's k nearest averaged (default); net: a "
                         "small network regressing them")
    sv.add_argument("--pucks", type=int, default=None,
                    help=f"pucks flown (default {skill_values.MEMORY_PUCKS} for the memory, "
                         f"{skill_values.VALUE_PUCKS} for the net)")
    sv.add_argument("--k", type=int, default=skill_values.MEMORY_K,
                    help="the memory's neighbours averaged")
    sv.add_argument("--steps", type=int, default=skill_values.VALUE_STEPS,
                    help="the net's Adam steps")
    st = sub.add_parser("settings", help="every name --set takes: its group, default and "
                                         "meaning")
    st.add_argument("--algo", default="gdqn", choices=["gdqn", "ddqn", "ddpg"])
    sub.add_parser("oracle", help="plan the best strike per layout", add_help=False)
    sub.add_parser("bench", help="the speed benchmarks, side by side", add_help=False)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--help-settings"]:
        argv = ["settings", *argv[1:]]
    if argv[:1] == ["oracle"]:
        try:
            return cmd_oracle(argv[1:])
        except UsageError as err:
            print(f"gdqn-jax oracle: error: {err}", file=sys.stderr)
            return EXIT_USAGE
    if argv[:1] == ["bench"]:
        try:
            return cmd_bench(argv[1:])
        except ValueError as err:
            print(f"gdqn-jax bench: error: {err}", file=sys.stderr)
            return EXIT_USAGE
    parser = build_parser()
    args = parser.parse_args(argv)
    commands = {"train": cmd_train, "eval": cmd_eval, "sweep": cmd_sweep,
                "migrate": cmd_migrate, "play": cmd_play, "export": cmd_export,
                "settings": cmd_settings, "skill-values": cmd_skill_values}
    try:
        return commands[args.command](args)
    except ValueError as err:  # UsageError, RunFolderError and the validators' errors
        print(f"gdqn-jax {args.command}: error: {err}", file=sys.stderr)
        return EXIT_USAGE
    except NonFiniteLoss as err:
        print(f"gdqn-jax {args.command}: stopped: {err}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
