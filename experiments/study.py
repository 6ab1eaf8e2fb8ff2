"""The learning study's measurements (docs/notes/learning-study.md), one subcommand each:

    python experiments/study.py score RUN [RUN ...] --out results/study.json
    python experiments/study.py final-rows RUN [RUN ...]
    python experiments/study.py table runs/study [--layout left] [--markdown]
    python experiments/study.py agreement RUN [RUN ...] [--seed S] [--markdown]
    python experiments/study.py buffer-agreement RUN [RUN ...]
    python experiments/study.py failures RUN [RUN ...] [--seed S] [--markdown]
    python experiments/study.py discounted [--run DIR ...] [--markdown]
    python experiments/study.py teacher [--goal-bonus 100]
    python experiments/study.py representation --features raw|geom|aim
    python experiments/study.py aim-map [--run RUN] --out results/aim_map.json
    python experiments/study.py aim-offsets layouts|pucks
    python experiments/study.py runup-slack layouts|fly SEED|fit
    python experiments/study.py aim-margin pucks KEY|layouts SPLIT
    python experiments/study.py aim-precision --variants WIDTHS:PUCKS:STEPS[:sym],...
    python experiments/study.py oracle-gap [--seeds 3]
    python experiments/study.py ruler [--files fixed eval validation] [--run RUN] [--write]

`python experiments/study.py SUBCOMMAND --help` says what each measures. The layout sets, the
scorer, the run-folder loader and the teachers are experiments/_common.py's; the tables are the
package's writer's (`gdqn_jax.reproduce`). Settings are chosen on the validation layouts; the
evaluation layouts are for reporting after the choice.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from _common import (
    FIXED,
    TEACHER_BONUS,
    aimed_teacher,
    chunk_seconds,
    fly,
    layout_sets,
    markdown,
    oracle_layouts,
    path_agreement,
    play_sets,
    records,
    rollouts,
    run_config,
    run_driver,
    run_policies,
    seed_metrics,
    set_oracles,
    teacher_aims,
    write_json,
)

import gdqn_jax
from gdqn_jax.agents import learned_aim as la
from gdqn_jax.env.rollout import OnState
from gdqn_jax.env.state import observation
from gdqn_jax.teachers import aimed, aimed_teacher_action, teacher_action

SUBCOMMANDS: dict[str, tuple] = {}  # name -> (add_arguments, run, one-line help)


def subcommand(name: str, help: str):
    def register(fn):
        SUBCOMMANDS[name] = (getattr(fn, "arguments", lambda p: None), fn, help)
        return fn
    return register


def arguments(add):
    def attach(fn):
        fn.arguments = add
        return fn
    return attach


# ==============================================================================================
# trained runs on the layout sets


def _own_path_agreement(env, params, policy, teacher, xy) -> float:
    """The fraction of the policy's own greedy steps from the layouts `xy` on which its action
    is the teacher's in that state (DAgger's measure: where it goes, not where the teacher
    would have gone)."""
    _, same, live = path_agreement(env, params, policy, teacher, xy)
    return float(np.sum(same & live) / np.sum(live))


def _score_row(played, teacher, oracles) -> dict[str, float]:
    row = {}
    for name in ("validation", "evaluation", "beyond"):
        row[f"{name}_return"] = float(played[name]["ret"].mean())
        row[f"{name}_goal_rate"] = float(played[name]["goal"].mean())
    for name in ("validation", "evaluation"):
        row[f"{name}_optimality"] = row[f"{name}_return"] / oracles[name]
    row["beyond_vs_teacher"] = row["beyond_return"] / float(teacher["beyond"]["ret"].mean())
    fixed = played["fixed"]["ret"] / oracles["fixed"]
    row.update({f"optimality_{n}": float(v) for n, v in zip(FIXED, fixed, strict=True)})
    row["fixed_goals"] = int(played["fixed"]["goal"].sum())
    return row


def time_to(run: Path, seed: int, target: float = 0.95):
    """(env steps, wall seconds, curve) at which the seed's validation curve (metrics.csv's
    optimality_validation) first reaches `target`; the seconds are the run's chunk times summed
    to that chunk (all of its seeds train together). (None, None, "validation"): never;
    (None, None, "-"): the run has no validation curve (trained without validation layouts):
    the evaluation curve is reported, never used to choose, so it is not read instead."""
    rows = seed_metrics(run).get(seed, [])
    if not (rows and rows[0].get("optimality_validation")):
        return None, None, "-"
    wall = chunk_seconds(run)
    for r in rows:
        if float(r["optimality_validation"] or "nan") >= target:
            step = int(r["env_steps"])
            return step, sum(s for k, s in wall.items() if k <= step), "validation"
    return None, None, "validation"


def _score_args(p):
    p.add_argument("runs", nargs="*", help="run folders (every seed of each is scored)")
    p.add_argument("--out", required=True)
    p.add_argument("--controllers-only", action="store_true",
                   help="score only the learned-aim runs' controllers (their aim network is "
                        "fitted when the run starts and then frozen, so a one-chunk run of a "
                        "seed holds the full run's)")


@subcommand("score", "trained strikers and the aimed teacher alone on the validation, "
                     "evaluation, beyond and fixed layouts")
@arguments(_score_args)
def cmd_score(args) -> int:
    """Score trained strikers, and the aimed teacher alone, on the study's layout sets: the
    validation set (against the shipped validation oracle), the evaluation set (against the
    evaluation oracle, the `optimality_random` of metrics.csv), the three fixed layouts, and 256
    layouts beyond both (against the teacher alone: `beyond_vs_teacher`). Each row also gives
    when the run's validation curve first reached 0.95, and `agreement`: the fraction of the
    policy's own steps on the validation layouts where it takes its teacher's action (the
    teacher with the run's aim_search and aim_margin). A learned-aim run also gets a row for
    its aim network's controller (`play --controller`)."""
    from gdqn_jax.policy import controller_policy

    if shipped_oracle_missing():
        return 2
    env, params = gdqn_jax.make()
    sets = layout_sets(params)
    oracles = set_oracles()

    def teacher_of(config):  # (aim_search, aim_margin) of a run's config
        return (config.get("aim_search", "grid"),
                float(config.get("aim_margin", aimed.AIM_MARGIN)))

    def teacher_name(k):
        extra = "" if k[0] == "grid" else f", aim_search={k[0]}"
        extra += "" if k[1] == aimed.AIM_MARGIN else f", aim_margin={k[1]:g}"
        return f"teacher alone (aimed, goal bonus 100{extra})"

    configs = {run: run_config(run) for run in args.runs}
    default = ("grid", aimed.AIM_MARGIN)
    searches = [default] + sorted({teacher_of(c["config"]) for c in configs.values()} -
                                  {default})
    policies = {k: aimed_teacher(params, search=k[0], margin=k[1]) for k in searches}
    teachers = {k: play_sets(env, params, policies[k], sets) for k in searches}
    # every run is measured against the teacher that trained it; the "beyond" ratio is always
    # against the first row's teacher, the default one's
    teacher = teachers[default]
    rows = [{"run": teacher_name(k), "seed": None, **_score_row(teachers[k], teacher, oracles)}
            for k in searches]
    for run in args.runs:
        config = configs[run]["config"]
        own = policies[teacher_of(config)]
        refined = bool(config.get("aim_refine"))
        for seed, pol in run_policies(run):
            ctl = (controller_policy(pol).grid_act
                   if config.get("features") == "learned_aim" else None)
            if not args.controllers_only:
                played = play_sets(env, params, pol.grid_act, sets)
                steps, wall, curve = time_to(Path(run), seed)
                rows.append({"run": str(run), "seed": seed,
                             **_score_row(played, teacher, oracles),
                             # its teacher: the refined controller, in an aim_refine run
                             "agreement": _own_path_agreement(env, params, pol.grid_act,
                                                              ctl if refined else own,
                                                              sets["validation"]),
                             "steps_to_0.95": steps, "seconds_to_0.95": wall, "curve": curve})
            if ctl is not None:
                who = "the refined controller" if refined else "its aim network's controller"
                rows.append({"run": f"{run} ({who})", "seed": seed,
                             **_score_row(play_sets(env, params, ctl, sets), teacher, oracles)})
    write_json(args.out, rows)
    cols = ["run", "seed", "validation_optimality", "evaluation_optimality",
            "evaluation_goal_rate", "beyond_vs_teacher", "optimality_left", "optimality_middle",
            "optimality_right", "fixed_goals", "agreement", "steps_to_0.95", "seconds_to_0.95",
            "curve"]
    print(records(cols, [{c: r.get(c, "") for c in cols} for r in rows], True))
    return 0


def shipped_oracle_missing() -> bool:
    from gdqn_jax.oracle.results import shipped_oracle

    if shipped_oracle("paper", "validation") is None:
        print("no shipped validation oracle (gdqn_jax/oracle/data/paper_validation.json)",
              file=sys.stderr)
        return True
    return False


def _runs_args(p):
    p.add_argument("runs", nargs="+")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--markdown", action="store_true")


@subcommand("agreement", "how often a striker takes the aimed teacher's action, on its own "
                         "path and on the teacher's")
@arguments(_runs_args)
def cmd_agreement(args) -> int:
    """On each of the first 64 evaluation layouts (those of the shipped random-layout oracle),
    two greedy episodes, the learner's and the teacher's (with the run's own aim_goal_bonus);
    along each, the steps on which the learner's action is the teacher's. Agreement on the
    teacher's path says how well the labels were fitted; on the learner's own, how far it drifts
    from them where it acts. The strike's puck speed and the episode's steps say where the
    return goes."""
    layouts, best = oracle_layouts("evaluation")
    rows = []
    for run in args.runs:
        pol = gdqn_jax.load_policy(run, seed=args.seed)
        bonus = float(run_config(run)["config"].get("aim_goal_bonus", 0))
        env, params = pol.env, pol.env_params
        teacher = OnState(lambda s, b=bonus, p=params: aimed_teacher_action(s, p, b))
        row = {"run": run, "goal_bonus": bonus}
        for who, actor, other in (("learner", pol.act, teacher), ("teacher", teacher, pol.act)):
            out, same, live = path_agreement(env, params, actor, other, layouts)
            traj = out.trajectory
            speed = np.max(np.linalg.norm(np.asarray(traj.info["puck_vel_after"]), axis=-1)
                           * (np.asarray(traj.info["strike"]) & live), axis=1)
            row[f"{who}_optimality"] = float(np.asarray(out.ret).mean() / best.mean())
            row[f"{who}_goal_rate"] = float(np.asarray(out.goal).mean())
            row[f"{who}_steps"] = float(live.sum(1).mean())
            row[f"{who}_strike_speed"] = float(speed[speed > 0].mean())
            row[f"agree_on_{who}_path"] = float((same & live).sum() / live.sum())
        rows.append(row)
    print(records(list(rows[0]), rows, args.markdown))
    return 0


KINDS = ("goal", "miss", "wall", "stall")


@subcommand("failures", "each layout's outcome (goal, miss, wall hit, stall) and its return "
                        "over the oracle's")
@arguments(_runs_args)
def cmd_failures(args) -> int:
    """The greedy policy of each run folder and the aimed teacher on the first 64 evaluation
    layouts, each layout sorted by its outcome: a goal, a strike that misses, a wall hit (the
    episode ends with no strike) or a stall (the time limit); per kind, how many layouts and the
    mean return over the oracle's there (a few catastrophic failures, or strikes a little weak
    everywhere?)."""
    env, params = gdqn_jax.make(preset="paper")
    layouts, best = oracle_layouts("evaluation")

    def row(name, act, env, params):
        roll = rollouts(env, params, act, layouts)
        ret, goal, strike, steps = (np.asarray(roll.ret), np.asarray(roll.goal),
                                    np.asarray(roll.strike), np.asarray(roll.steps))
        kind = np.where(goal, 0, np.where(strike, 1, np.where(
            steps >= int(params.max_steps_in_episode), 3, 2)))
        ratio = ret / best
        out = {"policy": name, "optimality": float(ret.mean() / best.mean()),
               "median": float(np.median(ratio)), "steps": float(steps.mean())}
        for i, k in enumerate(KINDS):
            sel = kind == i
            out[k] = int(sel.sum())
            out[f"{k}_ratio"] = float(ratio[sel].mean()) if sel.any() else float("nan")
        return out

    rows = [row("aimed teacher", OnState(lambda s: aimed_teacher_action(s, params)), env,
                params)]
    for run in args.runs:
        pol = gdqn_jax.load_policy(run, seed=args.seed)
        rows.append(row(run, pol.act, pol.env, pol.env_params))
    cols = ["policy", "optimality", "median", "steps"]
    cols += [c for k in KINDS for c in (k, f"{k}_ratio")]
    print(records(cols, rows, args.markdown))
    return 0


def _folders_args(p):
    p.add_argument("runs", nargs="+")


@subcommand("buffer-agreement", "how often the final network takes the label of the states in "
                                "its final replay buffer")
@arguments(_folders_args)
def cmd_buffer_agreement(args) -> int:
    """For each seed of each run folder trained with imitation=every: the fraction of the states
    in its final replay buffer (the learner's own and the guided ones, each stored with the
    teacher's action as its label) where the final network's greedy action is that label.
    Against `agreement` (on the policy's own episodes), it tells a network that cannot fit its
    labels from one whose fit does not carry to the states it reaches."""
    from gdqn_jax import runs
    from gdqn_jax.agents.features import obs_scale
    from gdqn_jax.runner import RunSpec, build

    rows = []
    for run in args.runs:
        spec = RunSpec.from_json(run_config(run))
        if spec.config.guidance.imitation != "every":
            imitation = spec.config.guidance.imitation
            raise SystemExit(f"{run}: trained with imitation={imitation!r}; its "
                             "buffer holds no label for every state")
        prog = build(spec)
        ts, _ = runs.load_checkpoint(run, prog["init"](prog["keys"], prog["hparams"]))
        scale = obs_scale(prog["env_params"])
        greedy = jax.jit(lambda p, o, prog=prog: jnp.argmax(prog["trainer"].q_values(p, o), -1))
        for b, (_, seed) in enumerate(spec.batch):
            one = jax.tree.map(lambda x, b=b: x[b], ts)
            n = int(one.buffer.size)
            data = one.buffer.data
            obs = data.obs[:n, :8] * scale  # the stored features begin with obs / obs_scale
            same = np.asarray(greedy(one.params, obs)) == np.asarray(data.teacher[:n])
            rows.append([run, str(seed), f"{float(same.mean()):.3f}", f"{n:,}"])
    print(markdown(["run", "seed", "agreement", "states"], rows))
    return 0


def _num(row: dict, key: str, digits: int) -> str:
    """A metrics.csv value to `digits` decimals; "-" where the run does not write it (a run
    trained without the validation layouts has no optimality_validation)."""
    value = row.get(key) or ""
    return f"{float(value):.{digits}f}" if value else "-"


@subcommand("final-rows", "the last evaluation of each seed, from metrics.csv and timings.csv "
                          "alone")
@arguments(_folders_args)
def cmd_final_rows(args) -> int:
    """The last evaluation of each seed of run folders, read from their metrics.csv and
    timings.csv alone (no replay): env steps and episodes; `validation` and `evaluation`
    (optimality_validation and optimality_random over the shipped oracle's 64 layouts); goals
    from those 64 evaluation layouts and from all 256; the fixed layouts' optimality and goals;
    `fall`, the largest fall of the validation optimality over the last quarter of the run's
    evaluations, relative to the best before it in that quarter ("-" for a run without a
    validation curve: the evaluation curve is not read instead); the env steps at which the
    validation curve first reached 0.95 ("-": no validation curve); the training wall time
    (the chunks' seconds summed, compiles included; all seeds of a folder train together)."""
    head = ["run", "seed", "env steps", "episodes", "validation", "evaluation", "goals (64)",
            "goals (256)", "fixed L / M / R (goals)", "fall (validation)",
            "0.95 on validation at",
            "train s"]
    body = []
    for run in args.runs:
        wall = sum(chunk_seconds(run).values())
        for seed, mine in seed_metrics(run).items():
            last = mine[-1]
            fall, reached = "-", "-"
            if mine[0].get("optimality_validation"):
                opt = np.asarray([float(r["optimality_validation"]) for r in mine])
                quarter = opt[len(opt) * 3 // 4:]
                worst = np.max(np.maximum.accumulate(quarter) - quarter)
                fall = f"{float(worst / np.max(quarter)):.3f}"
                reached = next((r["env_steps"] for r in mine
                                if float(r["optimality_validation"]) >= 0.95), "never")
            fixed = " / ".join(f"{float(last[f'optimality_{n}']):.3f}" for n in FIXED)
            goals = sum(int(float(last[f"eval_{n}_goal"])) for n in FIXED)
            body.append([str(run), str(seed), last["env_steps"], last["episodes"],
                         _num(last, "optimality_validation", 3),
                         _num(last, "optimality_random", 3),
                         _num(last, "eval_oracle_set_goal_rate", 2),
                         _num(last, "eval_random_goal_rate", 3),
                         f"{fixed} ({goals}/3)", fall, reached, f"{wall:.0f}"])
    print(markdown(head, body))
    return 0


def _table_args(p):
    p.add_argument("root", help="a folder of run folders (runs/study)")
    p.add_argument("--layout", default="left", help="left, middle, right, fixed or random")
    p.add_argument("--markdown", action="store_true")


@subcommand("table", "the study's run folders under a root: one row per folder and seed")
@arguments(_table_args)
def cmd_table(args) -> int:
    """One row per run folder under ROOT and seed: env steps, episodes and updates at the end;
    the final and best return and optimality on `--layout` (left, middle, right, `fixed` for
    their mean, or `random` over the evaluation oracle's 64-layout mean, an estimate of the 256
    layouts'); the fraction of the last quarter's evaluations that scored a goal there; the
    largest fall of the validation return over the last quarter relative to its return at the
    quarter's start (a stable learner's stays under 5%; nan for a run without validation
    layouts: the stability figure never reads the evaluation curve); the strike's steps at the
    end."""
    from gdqn_jax.oracle import shipped_best_returns

    best = shipped_best_returns("paper", "fixed")
    layout = args.layout
    ref = {"fixed": np.mean(list(best.values())),
           "random": set_oracles()["evaluation"]}.get(layout, best.get(layout))

    def ret(r):
        if layout == "fixed":
            return np.mean([float(r[f"eval_{n}_return"]) for n in best])
        return float(r[f"eval_{layout}_return"])

    def goal(r):
        if layout == "fixed":
            return np.mean([float(r[f"eval_{n}_goal"]) for n in best])
        return float(r["eval_random_goal_rate"] if layout == "random" else r[f"eval_{layout}_goal"])

    cols = ["run", "seed", "env_steps", "episodes", "updates", "final", "best", "final_opt",
            "best_opt", "goal_last_quarter", "validation_drop_last_quarter", "steps"]
    rows = []
    for folder in sorted(Path(args.root).iterdir()):
        if not (folder / "metrics.csv").is_file():
            continue
        for seed, all_rows in seed_metrics(folder).items():
            mine = [r for r in all_rows if r["train_return"] != ""]
            if len(mine) < 2:
                continue
            rets = np.array([ret(r) for r in mine])
            quarter = mine[len(mine) * 3 // 4:]
            q = np.array([float(r.get("eval_validation_return") or "nan") for r in quarter])
            drop = float(np.max(np.maximum.accumulate(q) - q) / max(abs(q[0]), 1e-9))
            steps_col = ("eval_random_steps" if layout in ("random", "fixed")
                         else f"eval_{layout}_steps")
            last = mine[-1]
            rows.append({"run": folder.name, "seed": seed, "env_steps": int(last["env_steps"]),
                         "episodes": int(last["episodes"]), "updates": int(last["updates"]),
                         "final": rets[-1], "best": rets.max(),
                         "final_opt": rets[-1] / ref if ref else float("nan"),
                         "best_opt": rets.max() / ref if ref else float("nan"),
                         "goal_last_quarter": float(np.mean([goal(r) for r in quarter])),
                         "validation_drop_last_quarter": drop,
                         "steps": float(last[steps_col])})
    print(records(cols, rows, args.markdown))
    return 0


# ==============================================================================================
# the teachers


GAMMAS = (1.0, 0.99, 0.999)


def _discounted_args(p):
    p.add_argument("--run", action="append", default=[], help="a run folder (repeatable)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--markdown", action="store_true")


@subcommand("discounted", "the discounted return of the strikes on the fixed layouts, at "
                          "gamma 1, 0.99 and 0.999")
@arguments(_discounted_args)
def cmd_discounted(args) -> int:
    """The credit-assignment table: G_gamma = sum_t gamma^t r_t from the first step, on the three
    fixed layouts, for the paper's teacher, the oracle's plan, the aimed teacher and the greedy
    policy of each --run (its last checkpoint), at gamma = 1 (the score), 0.99 (this project's
    default) and 0.999 (the authors'). A learner that maximises G_gamma prefers the oracle's
    slower strike only where its G_gamma is larger."""
    from gdqn_jax.oracle import replay, shipped_oracle_plans
    from gdqn_jax.policy import play
    from gdqn_jax.wrappers.render import play_episode

    env, params = gdqn_jax.make()
    learned = {f"learned ({run}, seed {args.seed})": gdqn_jax.load_policy(run, seed=args.seed)
               for run in args.run}
    cols = ["layout", "policy", "steps", "goal", *(f"G at {g:g}" for g in GAMMAS)]
    rows = []
    for name, entry in shipped_oracle_plans("paper").items():
        xy = entry["puck_xy"]
        episodes = {
            "teacher (Section 4.5)": play_episode(env, params, xy,
                                                  lambda s: teacher_action(s, params)),
            "oracle plan": replay(params, xy, entry["actions"]),
            "aimed teacher": play_episode(env, params, xy,
                                          lambda s: aimed_teacher_action(s, params)),
            **{who: play(policy, xy).episode for who, policy in learned.items()},
        }
        for who, ep in episodes.items():
            rewards = np.asarray(ep.rewards, np.float64)
            g = [f"{np.sum(rewards * gamma ** np.arange(len(rewards))):.1f}" for gamma in GAMMAS]
            rows.append(dict(zip(cols, [name, who, ep.steps, ep.goal, *g], strict=True)))
    print(records(cols, rows, args.markdown))
    return 0


def _teacher_args(p):
    p.add_argument("--preset", default="paper")
    p.add_argument("--num-layouts", type=int, default=256)
    p.add_argument("--seed", type=int, default=2024)
    p.add_argument("--goal-bonus", type=float, default=100.0,
                   help="also play the aimed teacher preferring goals by this much (0: not)")
    p.add_argument("--out", default=None, help="write the numbers as JSON here")


@subcommand("teacher", "the aimed teacher against the naive one (Section 4.5) and the oracle")
@arguments(_teacher_args)
def cmd_teacher(args) -> int:
    """Each teacher (the naive one, the aimed one, and the aimed one with a goal bonus) from the
    three fixed layouts (return, steps, goal) and from the trainer's random evaluation layouts
    (mean return, goal rate, strike rate), next to the shipped oracle's fixed-layout returns."""
    from gdqn_jax.evaluate import make_eval_set
    from gdqn_jax.oracle import entries, shipped_oracle

    jnp.zeros(())  # initialise the backend before timing
    env, params = gdqn_jax.make("AirHockeyStrike-v0", preset=args.preset)
    eval_set = make_eval_set(env, params, args.preset, args.num_layouts, args.seed)
    data = shipped_oracle(args.preset, "fixed")
    oracle = {} if data is None else entries(data)
    policies = {"naive": OnState(lambda s: teacher_action(s, params)),
                "aimed": OnState(lambda s: aimed_teacher_action(s, params))}
    if args.goal_bonus:
        policies["aimed+goal"] = OnState(lambda s: aimed_teacher_action(s, params,
                                                                            args.goal_bonus))
    result: dict = {"preset": args.preset, "num_layouts": args.num_layouts, "seed": args.seed,
                    "teachers": {}}
    for name, policy in policies.items():
        t0 = time.perf_counter()
        fix = jax.device_get(rollouts(env, params, policy, eval_set.fixed_layouts))
        rnd = jax.device_get(rollouts(env, params, policy, eval_set.random_layouts))
        row = {"seconds": round(time.perf_counter() - t0, 1)}
        for i, lay in enumerate(FIXED):
            row[lay] = {"return": float(fix.ret[i]), "steps": int(fix.steps[i]),
                        "goal": bool(fix.goal[i])}
        row["random"] = {"mean_return": float(np.mean(rnd.ret)),
                         "goal_rate": float(np.mean(rnd.goal)),
                         "strike_rate": float(np.mean(rnd.strike)),
                         "mean_steps": float(np.mean(rnd.steps)),
                         "min_return": float(np.min(rnd.ret))}
        result["teachers"][name] = row
    if oracle:
        result["oracle"] = {lay: {"return": oracle[lay]["best_return"],
                                  "steps": oracle[lay]["steps"], "goal": oracle[lay]["goal"]}
                            for lay in FIXED}
    table = dict(result["teachers"])
    if oracle:
        table["oracle"] = result["oracle"]
    cols = ["who", *(f"{lay} return / steps / goal" for lay in FIXED), "random return",
            "random goals", "random strikes"]
    body = []
    for name, row in table.items():
        cells = [f"{row[lay]['return']:.1f} / {row[lay]['steps']} / "
                 f"{'goal' if row[lay]['goal'] else 'miss'}" for lay in FIXED]
        rnd = row.get("random")
        tail = ([f"{rnd['mean_return']:.1f}", f"{rnd['goal_rate']:.3f}",
                 f"{rnd['strike_rate']:.3f}"] if rnd else ["", "", ""])
        body.append([name, *cells, *tail])
    print(markdown(cols, body))
    if oracle:
        for name in [n for n in result["teachers"] if n.startswith("aimed")]:
            ratio = {lay: result["teachers"][name][lay]["return"] / oracle[lay]["best_return"]
                     for lay in FIXED}
            result[f"{name}_over_oracle"] = ratio
            print(f"{name} / oracle: " + "  ".join(f"{k} {v:.3f}" for k, v in ratio.items()))
    if args.out:
        write_json(args.out, result)
    return 0


def _representation_args(p):
    from gdqn_jax.agents.features import FEATURES

    p.add_argument("--features", choices=FEATURES, default="raw")
    p.add_argument("--rounds", type=int, default=8)
    p.add_argument("--tables", type=int, default=512)
    p.add_argument("--updates", type=int, default=4000)
    p.add_argument("--batch", type=int, default=512)
    p.add_argument("--hidden", default="256,256")
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None)


@subcommand("representation", "DAgger on the aimed teacher per input: can the network hold "
                              "the aimed strike?")
@arguments(_representation_args)
def cmd_representation(args) -> int:
    """Is the Q-network's input the wall across layouts? Refuted if a network fed the raw
    observation, trained by DAgger (Ross et al. 2011) to copy the aimed teacher on the states
    its own greedy policy visits, reaches >= 0.9 of the oracle on the evaluation layouts. Each
    round rolls out the current greedy policy (round 0: the teacher) from `--tables` random
    layouts, labels every state with the teacher's action, appends them to the data and takes
    `--updates` Adam steps of cross-entropy. The score is the greedy policy's mean return on the
    first 64 evaluation layouts over the oracle's (as `optimality_random`); `below_half` counts
    the layouts under half the oracle's return there, `median_ratio` is the median ratio."""
    import optax

    from gdqn_jax.agents.features import make_features
    from gdqn_jax.agents.networks import MLP
    from gdqn_jax.env import NUM_ACTIONS, StrikeEnv, make_params
    from gdqn_jax.env.rollout import rollout
    from gdqn_jax.env.state import sample_layout
    from gdqn_jax.evaluate import make_eval_set

    env, params = StrikeEnv(), make_params("paper")
    feats = make_features(args.features, params)
    net = MLP(tuple(int(h) for h in args.hidden.split(",")), NUM_ACTIONS)
    key = jax.random.key(args.seed)
    pkey, key = jax.random.split(key)
    net_params = net.init(pkey, feats(jnp.zeros(8)))
    opt = optax.adam(args.lr)
    opt_state = opt.init(net_params)
    max_steps = int(params.max_steps_in_episode)
    teacher = OnState(lambda s: aimed_teacher_action(s, params))
    q = lambda p, obs: net.apply(p, feats(obs))  # noqa: E731

    @jax.jit
    def collect(net_params, key, use_teacher):
        layouts = jax.vmap(sample_layout, in_axes=(0, None))(
            jax.random.split(key, args.tables), params)
        act = lambda obs: jnp.where(use_teacher, teacher(obs),  # noqa: E731
                                    jnp.argmax(q(net_params, obs)))

        def episode(xy):
            traj = rollout(env, params, xy, act, max_steps, record=True).trajectory
            obs = jax.vmap(observation)(jax.tree.map(lambda x: x[:-1], traj.states))
            return obs, jax.vmap(teacher)(obs), traj.live

        return jax.vmap(episode)(layouts)

    @jax.jit
    def train(net_params, opt_state, obs, labels, key):
        def loss(p, o, y):
            return optax.softmax_cross_entropy_with_integer_labels(net.apply(p, o), y).mean()

        def body(carry, k):
            p, s = carry
            idx = jax.random.randint(k, (args.batch,), 0, obs.shape[0])
            value, g = jax.value_and_grad(loss)(p, obs[idx], labels[idx])
            up, s = opt.update(g, s, p)
            return (optax.apply_updates(p, up), s), value

        (p, s), ls = jax.lax.scan(body, (net_params, opt_state),
                                  jax.random.split(key, args.updates))
        acc = jnp.mean(jnp.argmax(net.apply(p, obs[:20000]), -1) == labels[:20000])
        return p, s, ls[-100:].mean(), acc

    eval_set = make_eval_set(env, params, "paper", 256, 2024)
    _, best = oracle_layouts("evaluation")
    k, oracle_mean = len(best), float(np.mean(best))

    @jax.jit
    def evaluate(net_params):
        act = lambda obs: jnp.argmax(q(net_params, obs))  # noqa: E731
        roll = jax.vmap(lambda xy: rollout(env, params, xy, act, max_steps))
        rnd, fix = roll(eval_set.random_layouts[:k]), roll(eval_set.fixed_layouts)
        return rnd.ret, rnd.goal.mean(), fix.ret

    data_o, data_y, rows = [], [], []
    t0 = time.time()
    for r in range(args.rounds):
        key, ck, tk = jax.random.split(key, 3)
        obs, labels, live = collect(net_params, ck, jnp.bool_(r == 0))
        live = np.asarray(live).reshape(-1)
        data_o.append(np.asarray(obs).reshape(-1, 8)[live])
        data_y.append(np.asarray(labels).reshape(-1)[live])
        all_o, all_y = jnp.asarray(np.concatenate(data_o)), jnp.asarray(np.concatenate(data_y))
        net_params, opt_state, loss, acc = train(net_params, opt_state, jax.jit(feats)(all_o),
                                                 all_y, tk)
        rets, goal, fix = evaluate(net_params)
        rets = np.asarray(rets)
        ret, ratio = rets.mean(), rets / best
        row = dict(round=r, data=int(all_o.shape[0]), loss=float(loss), train_acc=float(acc),
                   random_return=float(ret), optimality_random=float(ret) / oracle_mean,
                   goal_rate=float(goal), below_half=int(np.sum(ratio < 0.5)),
                   median_ratio=float(np.median(ratio)), fixed=[round(float(x), 1) for x in fix],
                   seconds=round(time.time() - t0, 1))
        rows.append(row)
        print(json.dumps(row), flush=True)
    if args.out:
        write_json(args.out, dict(args={k: v for k, v in vars(args).items() if k != "cmd"},
                                  rows=rows))
    return 0


# ==============================================================================================
# the aim


NUDGES = np.asarray([(0.15, 0.0), (-0.15, 0.0), (0.0, 0.15), (0.0, -0.15)], np.float32)


def _aim_map_args(p):
    p.add_argument("--run", help="a learned_aim run folder: its aim networks and policies")
    p.add_argument("--png")
    p.add_argument("--out", required=True)


@subcommand("aim-map", "the aimed teacher's aim as a function of the puck, and how well the "
                       "learned aim holds it")
@arguments(_aim_map_args)
def cmd_aim_map(args) -> int:
    """`flips`: the fraction of the 256 layouts beyond both sets whose aim turns by more than 20
    degrees when the puck moves by 0.15 in x or y, per search; the teacher alone (goal bonus 100)
    with each search on the validation, evaluation and beyond layouts; the learned aim of a
    `learned_aim.fit_aim` fit (or with --run, each seed's aim network): its error against the
    per-mode search, the fraction of pucks put in another mode, the teacher's controller flying
    it; with --run, the policy over the teacher on the beyond layouts, split by the teacher's aim
    being steady there or not; --png: the two searches' aim maps over the spawn box."""
    env, params = gdqn_jax.make()
    sets = {k: v for k, v in layout_sets(params).items() if k != "fixed"}

    def search(kind):
        return jax.jit(jax.vmap(lambda p: aimed.aim(p, params, TEACHER_BONUS, kind)))

    def unsteady(aim_fn, xy):
        th = np.degrees(np.asarray(aim_fn(jnp.asarray(xy))))
        moved = np.stack([np.degrees(np.asarray(aim_fn(jnp.asarray(xy + d)))) for d in NUDGES])
        return np.abs(moved - th).max(0) > 20.0

    def learned(aim_params):
        def one(p):
            obs = jnp.zeros(8).at[4].set(p[0]).at[6].set(p[1])
            x = la.puck_input(obs, params)
            return la.aim_of(*la.AimNet().apply({"params": aim_params}, x))
        return jax.jit(jax.vmap(one))

    out: dict = {"flips": {}, "teacher": {}}
    for kind in aimed.AIM_SEARCHES:
        out["flips"][kind] = float(unsteady(search(kind), sets["beyond"]).mean())
        played = play_sets(env, params, aimed_teacher(params, search=kind), sets)
        out["teacher"][kind] = {n: {"return": float(v["ret"].mean()),
                                    "goal_rate": float(v["goal"].mean())}
                                for n, v in played.items()}
    nets = {}
    if args.run:
        for seed, pol in run_policies(args.run):
            nets[f"seed {seed}"] = (pol.params["params"]["aim"], pol)
    else:
        w0 = la.AimNet().init(jax.random.key(0), jnp.zeros(2))["params"]
        t0 = time.perf_counter()
        fit = jax.jit(lambda w: la.fit_aim(jax.random.key(1), w, params, TEACHER_BONUS, "modes"))
        w = jax.block_until_ready(fit(w0))
        out["fit_seconds_with_compile"] = time.perf_counter() - t0
        nets["fit"] = (w, None)
    modes = search("modes")
    steady = ~unsteady(modes, sets["beyond"]) if args.run else None
    grid_steady = ~unsteady(search("grid"), sets["beyond"]) if args.run else None
    teacher_modes = play_sets(env, params, aimed_teacher(params, search="modes"), sets)
    out["learned"] = {}
    for name, (w, pol) in nets.items():
        aim_fn = learned(w)
        row = {}
        for s in ("validation", "beyond"):
            xy = jnp.asarray(sets[s])
            th, ref = np.asarray(aim_fn(xy)), np.asarray(modes(xy))
            mode = lambda t, xy=xy: np.asarray(jax.vmap(  # noqa: E731
                lambda p, a: aimed.strike_mode(p, a, params))(xy, jnp.asarray(t)))
            err = np.degrees(np.abs(th - ref))
            row[s] = {"median_error_deg": float(np.median(err)),
                      "p90_error_deg": float(np.percentile(err, 90)),
                      "other_mode": float(np.mean(mode(th) != mode(ref)))}
        flown = play_sets(env, params, aimed_teacher(
            params, aim_of=lambda puck, f=aim_fn: f(puck[None])[0]), sets)
        row["teacher_flying_it"] = {n: float(v["ret"].mean()) for n, v in flown.items()}
        if pol is not None:
            ratio = play_sets(env, params, pol.grid_act, {"beyond": sets["beyond"]})[
                "beyond"]["ret"] / teacher_modes["beyond"]["ret"]
            row["policy_over_teacher_beyond"] = {
                "all": float(ratio.mean()), "aim_steady": float(ratio[steady].mean()),
                "aim_unsteady": float(ratio[~steady].mean()),
                "grid_aim_unsteady": float(ratio[~grid_steady].mean())}
        out["learned"][name] = row
    if args.png:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        xs = np.linspace(params.spawn_x_lo, params.spawn_x_hi, 53)
        ys = np.linspace(params.spawn_y_lo, params.spawn_y_hi, 51)
        grid = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1).reshape(-1, 2).astype(np.float32)
        fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
        for ax, kind in zip(axes, aimed.AIM_SEARCHES, strict=True):
            th = np.degrees(np.asarray(search(kind)(jnp.asarray(grid)))).reshape(53, 51)
            im = ax.imshow(th.T, origin="lower", cmap="coolwarm", vmin=-45, vmax=45,
                           extent=[xs[0], xs[-1], ys[0], ys[-1]])
            ax.set_title(f"aim_search={kind}")
            ax.set_xlabel("puck x")
        axes[0].set_ylabel("puck y")
        fig.colorbar(im, ax=axes, label="aim (contact normal), degrees")
        fig.savefig(args.png, dpi=90)
    write_json(args.out, out)
    print(json.dumps(out, indent=1))
    return 0


def _flown_offsets(pucks, theta, offsets, params, goals=False):
    """[N, K] returns of the controller flying theta + each offset, and with `goals` [N, K]
    whether each ended in a goal (flown again with a goal bonus of 1: the difference)."""
    run = jax.jit(la.flown_returns)
    ret = np.asarray(run(pucks, theta, offsets, params))
    if not goals:
        return ret, None
    return ret, np.asarray(run(pucks, theta, offsets, params, 1.0)) - ret > 0.5


def _best_by_window(ret, window):
    worst = np.asarray(la.window_min(jnp.asarray(ret), window))
    centre = ret.shape[1] // 2
    pick = worst.argmax(1)
    return np.where(worst[np.arange(len(ret)), pick] > worst[:, centre], pick, centre)


def _adam(loss, init, steps, n):
    import optax

    opt = optax.adam(optax.cosine_decay_schedule(la.FIT_LR, steps))

    @jax.jit
    def go(w):
        def step(carry, k):
            w, s = carry
            g = jax.grad(loss)(w, jax.random.randint(k, (la.FIT_BATCH,), 0, n))
            u, s = opt.update(g, s, w)
            return (optax.apply_updates(w, u), s), None

        keys = jax.random.split(jax.random.key(1), steps)
        return jax.lax.scan(step, (w, opt.init(w)), keys)[0][0]

    return go(init)


def _arrival_phases(pucks, theta, params):
    """[N, 6]: sin and cos of the fractional step at which each axis's run-up from rest at its
    start reaches the contact point, and the run-up room per axis (over 10)."""

    def one(p, t):
        n, c, sign, start, room, inside = aimed.plan_axes(p, t, params)
        lo, hi = aimed._axis_box(params, 0.0)
        back = jnp.where(sign > 0, lo, -hi)
        tau = jax.vmap(aimed.run_up, in_axes=(0, None, 0, 0, None))(
            sign * start, 0.0, sign * c, back - 1.0, params)[0]
        phase = 2 * jnp.pi * (tau / params.dt - jnp.floor(tau / params.dt))
        return jnp.concatenate([jnp.sin(phase), jnp.cos(phase), room / 10.0])

    return jax.jit(jax.vmap(one))(jnp.asarray(pucks), jnp.asarray(theta))


def _other_side(p, side, chunk=1024):
    """The fraction of pucks p [N, 2] whose nearest other puck has the opposite sign of `side`
    (pucks with side 0, or whose neighbour's is 0, left out)."""
    near = np.empty(len(p), int)
    for i in range(0, len(p), chunk):
        d = ((p[i:i + chunk, None, :] - p[None, :, :]) ** 2).sum(-1)
        d[np.arange(d.shape[0]), np.arange(i, i + d.shape[0])] = np.inf
        near[i:i + chunk] = d.argmin(1)
    both = (side != 0) & (side[near] != 0)
    return float(np.mean(side[both] != side[near][both]))


def _aim_offsets_args(p):
    sub = p.add_subparsers(dest="what", required=True)
    lay = sub.add_parser("layouts", help="the teacher's aim turned by each offset, on the "
                                         "validation layouts")
    lay.add_argument("--span", type=float, default=3.0)
    lay.add_argument("--num", type=int, default=61)
    puc = sub.add_parser("pucks", help="the offset learned from spawn-box pucks, held out")
    puc.add_argument("--pucks", type=int, default=16384)
    puc.add_argument("--parts", default="abcd", help="which fits to run (letters of a-d)")


@subcommand("aim-offsets", "how much the aimed teacher leaves on the table, and how much of it "
                           "a smooth function of the puck learns")
@arguments(_aim_offsets_args)
def cmd_aim_offsets(args) -> int:
    """`layouts`: on the 64 validation layouts, the per-mode teacher's aim turned by each of
    `num` offsets over +-`span` degrees is flown by its controller (no learning): the teacher's
    own return, the best offset's per layout, and the best by its worst return within +-w grid
    steps, each over the validation oracle's return, with its goal rate. `pucks`: two sets of
    spawn-box pucks (keys 7 and 8) flown at the refinement's offsets; an aim is fitted on the
    first and scored on the second by the flown return at its nearest grid offset, over the
    teacher's: (a) regression of the aim network onto each puck's best offset by its worst
    return within +-w steps; (b) the offset network maximising the interpolated flown returns;
    (c) the same with the run-up's arrival phases as inputs too; (d) the mean offset of 4 offset
    networks, each fitted on its own 4,096 pucks."""
    _, params = gdqn_jax.make()
    (_offsets_layouts if args.what == "layouts" else _offsets_pucks)(args, params)
    return 0


def _offsets_layouts(args, params):
    xy, best = oracle_layouts("validation")
    oracle = best.mean()
    offsets = jnp.asarray(np.deg2rad(np.linspace(-args.span, args.span, args.num)), jnp.float32)
    ret, goal = _flown_offsets(xy, teacher_aims(xy, params), offsets, params, goals=True)
    rows = np.arange(len(ret))
    step = 2 * args.span / (args.num - 1)
    print(f"teacher: {ret[:, args.num // 2].mean() / oracle:.4f}, goals "
          f"{goal[:, args.num // 2].mean():.3f}")
    print(f"best offset per layout: {ret.max(1).mean() / oracle:.4f}, goals "
          f"{goal[rows, ret.argmax(1)].mean():.3f}")
    for w in (1, 2, 3, 4):
        pick = _best_by_window(ret, w)
        print(f"best by its worst within +-{w * step:.1f} deg: "
              f"{ret[rows, pick].mean() / oracle:.4f}, goals {goal[rows, pick].mean():.3f}, "
              f"mean |offset| {np.rad2deg(np.abs(np.asarray(offsets)[pick])).mean():.2f} deg")


class _OffsetOf(la.OffsetNet):
    """OffsetNet on any inputs."""


def _offsets_pucks(args, params):
    import optax

    lo, hi = la._spawn_box(params)
    offsets = jnp.asarray(la.REFINE_OFFSETS)
    grid = np.asarray(la.REFINE_OFFSETS)
    sets = []
    for key in (7, 8):
        p = jax.random.uniform(jax.random.key(key), (args.pucks, 2), minval=lo, maxval=hi)
        t0 = time.perf_counter()
        theta = teacher_aims(p, params)
        ret, _ = _flown_offsets(p, theta, offsets, params)
        print(f"set {key}: {args.pucks} pucks x {len(grid)} offsets flown in "
              f"{time.perf_counter() - t0:.0f} s")
        sets.append((p, np.asarray(theta), ret))
    (pa, ta, ra), (pb, tb, rb) = sets
    centre = len(grid) // 2

    def on(r, offset):  # the flown return at the nearest grid offset, over the teacher's
        idx = np.clip(np.round(offset / la.REFINE_STEP).astype(int) + centre, 0, len(grid) - 1)
        return r[np.arange(len(r)), idx].mean() / r[:, centre].mean()

    def held_out(offset_b):
        return on(rb, offset_b)

    for w in (0, 1, 2):
        pick = _best_by_window(ra, w)
        print(f"exact per puck, window {w}: "
              f"{ra[np.arange(len(ra)), pick].mean() / ra[:, centre].mean():.4f}")
    xa, xb = la.scaled_pucks(pa, params), la.scaled_pucks(pb, params)
    for w in ((1, 2, 3) if "a" in args.parts else ()):  # (a) regression onto the refined aims
        target = jnp.asarray(ta + grid[_best_by_window(ra, w)])
        mode = jax.vmap(lambda q, t: aimed.strike_mode(q, t, params))(pa, target)
        net = la.AimNet()

        def loss(v, i, net=net, target=target, mode=mode):
            logits, angles = net.apply({"params": v}, xa[i])
            ce = optax.softmax_cross_entropy_with_integer_labels(logits, mode[i])
            return jnp.mean(ce + la.ANGLE_WEIGHT * (la._angle_of(angles, mode[i]) - target[i]) ** 2)

        v = _adam(loss, net.init(jax.random.key(0), jnp.zeros(2))["params"], la.FIT_STEPS,
                  len(pa))
        aim_a, aim_b = (np.asarray(la.aim_of(*net.apply({"params": v}, x))) for x in (xa, xb))
        print(f"(a) regression onto the best by window {w}: held out {held_out(aim_b - tb):.4f}"
              f", on its own pucks {on(ra, aim_a - ta):.4f}")
        if w == 1:
            side = np.sign(grid[_best_by_window(ra, w)])
            print(f"    pucks whose nearest neighbour's best offset (window {w}) lies on the "
                  f"other side: {_other_side(np.asarray(pa), side):.3f}")
    for n in (args.pucks, 8192, 4096):  # (b) the offset network on the flown returns
        if n > args.pucks or "b" not in args.parts:
            continue
        for w in (0, 1, 2):
            score = la.window_min(jnp.asarray(ra[:n]), w)
            net = la.OffsetNet()

            def loss(v, i, net=net, score=score):
                return -jnp.mean(la.interpolated_return(score[i], net.apply({"params": v}, xa[i]),
                                                        offsets))

            v = _adam(loss, net.init(jax.random.key(0), jnp.zeros(2))["params"],
                      la.REFINE_STEPS, n)
            off_b = np.asarray(net.apply({"params": v}, xb))
            print(f"(b) offset network, {n} pucks, window {w}: held out {held_out(off_b):.4f}")
    if "c" in args.parts:  # (c) with the arrival phases as inputs too, window 1
        fa = jnp.concatenate([xa, _arrival_phases(pa, ta, params)], -1)
        fb = jnp.concatenate([xb, _arrival_phases(pb, tb, params)], -1)
        score = la.window_min(jnp.asarray(ra), 1)
        net = _OffsetOf()

        def loss_c(v, i):
            return -jnp.mean(la.interpolated_return(score[i], net.apply({"params": v}, fa[i]),
                                                    offsets))

        v = _adam(loss_c, net.init(jax.random.key(0), fa[:1])["params"], la.REFINE_STEPS,
                  len(pa))
        off_b = np.asarray(net.apply({"params": v}, fb))
        print(f"(c) offset network with the arrival phases, window 1: held out "
              f"{held_out(off_b):.4f}")
    if "d" in args.parts:  # (d) bagging: the mean of 4 offset networks on disjoint pucks
        score = la.window_min(jnp.asarray(ra), 1)
        means = []
        for i in range(4):
            part = slice(4096 * i, 4096 * (i + 1))
            net = la.OffsetNet()

            def loss_d(v, j, net=net, s=score[part], x=xa[part]):
                return -jnp.mean(la.interpolated_return(s[j], net.apply({"params": v}, x[j]),
                                                        offsets))

            v = _adam(loss_d, net.init(jax.random.key(i), jnp.zeros(2))["params"],
                      la.REFINE_STEPS, 4096)
            means.append(np.asarray(net.apply({"params": v}, xb)))
        print(f"(d) single networks: {', '.join(f'{held_out(m):.4f}' for m in means)}; "
              f"their mean offset: held out {held_out(np.mean(means, 0)):.4f}")


SLACKS = (0.25, 0.0, 0.1, 0.5)  # the teacher's first


def _fly_slack(pucks, slack, params):
    """(returns, goals) [N, K] of the slack's teacher flying its own aim turned by each of the
    refinement's offsets, and its aims [N]. The module constant is set before the search and the
    controller are traced (their unjitted bodies, so that each value traces anew)."""
    aimed.RUNUP_SLACK = slack
    offsets = jnp.asarray(la.REFINE_OFFSETS)
    theta = jax.jit(jax.vmap(lambda p: aimed.aim.__wrapped__(p, params, TEACHER_BONUS,
                                                             "modes")))(pucks)

    def one(puck, th):
        def body(c):
            state, _, ret, _ = c
            ix, iy, _ = aimed.aimed_accel_levels.__wrapped__(state, params, 0.0, th)
            accel = aimed.grid_levels(params)[jnp.stack([ix, iy])]
            state, r, term, trunc, info = la.transition(state, accel, params)
            return state, term | trunc, ret + r, info["goal"]

        init = (la.state_at(params, puck), jnp.bool_(False), jnp.float32(0), jnp.bool_(False))
        _, _, ret, goal = jax.lax.while_loop(lambda c: ~c[1], body, init)
        return ret, goal

    run = jax.jit(lambda ps, ts: jax.lax.map(
        lambda a: jax.vmap(lambda o: one(a[0], a[1] + o))(offsets), (ps, ts), batch_size=16))
    ret, goal = run(pucks, theta)
    aimed.RUNUP_SLACK = SLACKS[0]
    return np.asarray(ret), np.asarray(goal), np.asarray(theta)


def _window(r, w=1):
    return np.asarray(la.window_min(jnp.asarray(r), w))


def _runup_slack_args(p):
    p.add_argument("part", choices=["layouts", "fly", "fit"])
    p.add_argument("seed", nargs="?", type=int, default=7)
    p.add_argument("--pucks", type=int, default=4096)
    p.add_argument("--dir", type=Path, default=Path("runs/runup-slack"))


@subcommand("runup-slack", "does the run-up's slack, chosen per puck, add to the refined aim?")
@arguments(_runup_slack_args)
def cmd_runup_slack(args) -> int:
    """The aimed teacher's controller arms a run-up that reaches its speed `aimed.RUNUP_SLACK`
    steps at v_max before the contact (0.25); each value is a teacher of its own. `layouts`: on
    the 64 validation layouts, each slack's teacher flown at the refinement's 25 offsets around
    its own aim: its return, the best slack per layout at offset 0, and the best (slack, offset)
    by its worst return within +-0.1 degrees, over the validation oracle's. `fly SEED`: 4,096
    spawn-box pucks (key SEED) flown likewise per slack, saved under --dir (about 4 minutes on
    one core). `fit`: on the pucks of key 7, an offset network per slack, a chooser of the slack
    and a nearest-neighbour vote, scored on the pucks of key 8 over the teacher's."""
    args.dir.mkdir(parents=True, exist_ok=True)
    params = gdqn_jax.make()[1]
    {"layouts": _slack_layouts, "fly": _slack_fly, "fit": _slack_fit}[args.part](args, params)
    return 0


def _slack_layouts(args, params):
    xy, best = oracle_layouts("validation")
    oracle = best.mean()
    ret = np.stack([_fly_slack(xy, s, params)[0] for s in SLACKS])  # [S, L, K]
    centre, rows = ret.shape[2] // 2, np.arange(ret.shape[1])
    for s, r in zip(SLACKS, ret, strict=True):
        pick = _window(r).argmax(1)
        print(f"slack {s}: teacher {r[:, centre].mean() / oracle:.4f}, best offset by its worst "
              f"within +-0.1 deg {r[rows, pick].mean() / oracle:.4f}")
    print(f"best slack per layout at offset 0: {ret[:, :, centre].max(0).mean() / oracle:.4f}")
    flat = ret.transpose(1, 0, 2).reshape(len(rows), -1)
    pick = _window(ret).transpose(1, 0, 2).reshape(len(rows), -1).argmax(1)
    print(f"best (slack, offset) by its worst within +-0.1 deg: "
          f"{flat[rows, pick].mean() / oracle:.4f}")


def _slack_fly(args, params):
    pucks = la.spawn_pucks(jax.random.key(args.seed), args.pucks, params)
    out = {"pucks": np.asarray(pucks)}
    for s in SLACKS:
        out[f"ret{s}"], out[f"goal{s}"], _ = _fly_slack(pucks, s, params)
        print(f"key {args.seed}, slack {s}: teacher {out[f'ret{s}'][:, 12].mean():.2f}",
              flush=True)
    np.savez(args.dir / f"slack-pucks-{args.seed}.npz", **out)


def _slack_fit(args, params):
    import flax.linen as nn

    class Chooser(nn.Module):
        @nn.compact
        def __call__(self, x):
            for size in la.AIM_HIDDEN:
                x = nn.relu(nn.Dense(size)(x))
            return nn.Dense(len(SLACKS))(x)

    a, b = (np.load(args.dir / f"slack-pucks-{k}.npz") for k in (7, 8))
    ra, rb = (np.stack([d[f"ret{s}"] for s in SLACKS]) for d in (a, b))  # [S, N, K]
    ga = np.stack([a[f"goal{s}"] for s in SLACKS])
    xa, xb = (la.scaled_pucks(jnp.asarray(d["pucks"]), params) for d in (a, b))
    n, offsets = len(xa), jnp.asarray(la.REFINE_OFFSETS)
    rows, teacher = np.arange(n), rb[0, :, 12].mean()
    net = la.OffsetNet()
    grid = lambda o: np.asarray(jnp.clip(  # noqa: E731
        jnp.round((o - offsets[0]) / (offsets[1] - offsets[0])), 0, len(offsets) - 1)).astype(int)
    values, kb = [], []
    for i, s in enumerate(SLACKS):
        score = jnp.asarray(_window(ra[i] + TEACHER_BONUS * ga[i], la.REFINE_WINDOW))

        def loss(w, j, score=score):
            return -jnp.mean(la.interpolated_return(score[j], net.apply({"params": w}, xa[j]),
                                                    offsets))

        w = jax.jit(lambda k, w, loss=loss: la.adam_fit(k, w, loss, la.REFINE_STEPS, n))(
            jax.random.key(100 + i), net.init(jax.random.key(i), xa[:1])["params"])
        values.append(la.interpolated_return(score, net.apply({"params": w}, xa), offsets))
        kb.append(grid(net.apply({"params": w}, xb)))
        print(f"slack {s}: teacher {rb[i, :, 12].mean() / teacher:.4f}, its offset network "
              f"held out {rb[i, rows, kb[i]].mean() / teacher:.4f}")
    values, kb = np.stack(values, 1), np.stack(kb)  # [N, S], [S, N]

    def scored(pick):
        return rb[pick, rows, kb[pick, rows]].mean() / teacher

    best = np.max(np.stack([rb[i, rows, kb[i]] for i in range(len(SLACKS))]), 0)
    print(f"the best slack per puck at its fitted offset (a ceiling): {best.mean() / teacher:.4f}")
    chooser = Chooser()
    v = jnp.asarray(values)

    def closs(w, j):
        return -jnp.mean(jnp.sum(jax.nn.softmax(chooser.apply({"params": w}, xa[j])) * v[j], -1))

    w = jax.jit(lambda k, w: la.adam_fit(k, w, closs, la.REFINE_STEPS, n))(
        jax.random.key(10), chooser.init(jax.random.key(9), xa[:1])["params"])
    pick = np.asarray(jnp.argmax(chooser.apply({"params": w}, xb), -1))
    print(f"chooser: {scored(pick):.4f}, picks {np.bincount(pick, minlength=len(SLACKS))}")
    xa_, xb_ = np.asarray(xa), np.asarray(xb)
    near = np.argsort(((xb_[:, None] - xa_[None]) ** 2).sum(-1), 1)
    for k in (1, 16, 64):
        pick = values[near[:, :k]].mean(1).argmax(1)
        print(f"nearest-neighbour vote, k = {k}: {scored(pick):.4f}, "
              f"picks {np.bincount(pick, minlength=len(SLACKS))}")


MARGINS = "0.012,0.009,0.006,0.005,0.004,0.003,0.0025,0.002,0.0015"


def _aim_margin_args(p):
    p.add_argument("what", choices=("pucks", "layouts"))
    p.add_argument("arg", help="pucks: the spawn-box key; layouts: validation or evaluation")
    p.add_argument("--margins", default=MARGINS)
    p.add_argument("--num", type=int, default=4096, help="pucks: how many")


@subcommand("aim-margin", "the aimed teacher's margin: how wide a window of contact normals its "
                          "search keeps paying")
@arguments(_aim_margin_args)
def cmd_aim_margin(args) -> int:
    """The search keeps the angle whose worst score within +-AIM_MARGIN rad (0.012) is the best.
    Each margin is a teacher of its own (TrainConfig.aim_margin): per-mode search, goal bonus
    100, its controller flying the aim. `pucks KEY`: 4,096 spawn-box pucks (never the layout
    sets), each margin's mean flown return over the teacher's at its own margin, and its goal
    rate. `layouts SPLIT`: the 64 layouts of the split (validation, evaluation) over the oracle,
    the three fixed layouts over theirs, and the 256 beyond both over the default teacher."""
    _, params = gdqn_jax.make()
    margins = [float(m) for m in args.margins.split(",")]

    def flown(pucks, margin):
        return fly(pucks, teacher_aims(pucks, params, margin), params)

    if args.what == "pucks":
        pucks = la.spawn_pucks(jax.random.key(int(args.arg)), args.num, params)
        base, _ = flown(pucks, aimed.AIM_MARGIN)
        print(f"{args.num} spawn-box pucks (key {args.arg}); the teacher's mean return "
              f"{base.mean():.2f} at margin {aimed.AIM_MARGIN}")
        body = []
        for m in margins:
            ret, goal = flown(pucks, m)
            body.append([f"{m:g}", f"{ret.mean() / base.mean():.4f}", f"{goal.mean():.3f}"])
        print(markdown(["margin (rad)", "over the teacher", "goals"], body))
        return 0
    from gdqn_jax.oracle.results import eval_layouts

    xy, best = oracle_layouts(args.arg)
    fxy, fbest = oracle_layouts("fixed")
    beyond = jnp.asarray(list(eval_layouts(params, 256, 256, 2026).values()), jnp.float32)
    base_beyond, _ = flown(beyond, aimed.AIM_MARGIN)
    body = []
    for m in margins:
        ret, goal = flown(xy, m)
        fret, fgoal = flown(fxy, m)
        bret, bgoal = flown(beyond, m)
        fixed_txt = " / ".join(f"{r:.3f}" for r in fret / fbest)
        body.append([f"{m:g}", f"{ret.mean() / best.mean():.4f}", f"{goal.mean():.2f}",
                     f"{fixed_txt} ({int(fgoal.sum())}/3)",
                     f"{bret.mean() / base_beyond.mean():.4f}", f"{bgoal.mean():.2f}"])
    print(markdown(["margin (rad)", f"{args.arg} / oracle", "goals", "fixed L / M / R / oracle",
                    "beyond / teacher", "beyond goals"], body))
    return 0


def _aim_precision_args(p):
    p.add_argument("--variants", required=True,
                   help="WIDTHS:PUCKS:STEPS[:sym],... (the trainer's: 64x64x64:16384:4000)")
    p.add_argument("--keys", default="0,1")
    p.add_argument("--margin", type=float, default=0.003)
    p.add_argument("--split", choices=("validation", "evaluation"), default="validation")


@subcommand("aim-precision", "how precisely the learned aim must hold the narrow teacher's")
@arguments(_aim_precision_args)
def cmd_aim_precision(args) -> int:
    """Each variant (`learned_aim.fit_aim`'s network widths, num_pucks and steps, and `sym` for
    the mirror-symmetric network) is fitted from each of --keys to the striker's teacher
    (per-mode search, goal bonus 100, margin --margin). Per variant and key: the aim's error
    against the teacher's on the split's 64 layouts (median and 90th percentile in degrees, and
    the fraction put in another strike mode), and the teacher's controller flying the fitted aim
    on them and on the three fixed layouts: the mean return over the split's oracle, the goal
    rate, and each fixed layout's return over the default teacher's (margin 0.012) there."""
    _, params = gdqn_jax.make()
    xy, best = oracle_layouts(args.split)
    fxy, _ = oracle_layouts("fixed")
    base_fixed, _ = fly(fxy, teacher_aims(fxy, params, aimed.AIM_MARGIN), params)
    th_teacher = teacher_aims(xy, params, args.margin)
    ret, goal = fly(xy, th_teacher, params)
    mode_teacher = jax.vmap(lambda p, t: aimed.strike_mode(p, t, params))(xy, th_teacher)
    tf, _ = fly(fxy, teacher_aims(fxy, params, args.margin), params)
    print(f"teacher alone, margin {args.margin:g}: {args.split} {ret.mean() / best.mean():.4f}, "
          f"goals {goal.mean():.3f}, fixed / default teacher "
          + " / ".join(f"{v:.3f}" for v in tf / base_fixed))
    body = []
    for spec in args.variants.split(","):
        widths, num, steps, *sym = spec.split(":")
        sym = sym == ["sym"]
        hidden = tuple(int(w) for w in widths.split("x"))
        rows = []
        for k in (int(k) for k in args.keys.split(",")):
            init_key, fit_key = jax.random.split(jax.random.key(k))
            w = la.AimNet(hidden, sym).init(init_key, jnp.zeros(2))["params"]
            t0 = time.perf_counter()
            fit = partial(la.fit_aim, params=params, goal_bonus=TEACHER_BONUS, search="modes",
                          margin=args.margin, num_pucks=int(num), steps=int(steps),
                          symmetric=sym)
            w = jax.block_until_ready(jax.jit(lambda w, key, fit=fit: fit(key, w))(w, fit_key))
            secs = time.perf_counter() - t0
            th = la.fitted_aim(w, xy, params, symmetric=sym)
            err = np.degrees(np.abs(np.asarray(th - th_teacher)))
            mode = jax.vmap(lambda p, t: aimed.strike_mode(p, t, params))(xy, th)
            ret, goal = fly(xy, th, params)
            fr, _ = fly(fxy, la.fitted_aim(w, fxy, params, symmetric=sym), params)
            rows.append((ret.mean() / best.mean(), goal.mean(), fr / base_fixed))
            same = np.asarray(mode) == np.asarray(mode_teacher)
            body.append([spec, str(k), f"{rows[-1][0]:.4f}", f"{rows[-1][1]:.3f}",
                         " / ".join(f"{v:.3f}" for v in rows[-1][2]),
                         f"{np.median(err[same]):.3f}, {np.percentile(err[same], 90):.3f}",
                         f"{1 - same.mean():.3f}", f"{secs:.0f}"])
            print(f"{spec} key {k}: {rows[-1][0]:.4f}", flush=True)
        body.append([spec, "mean", f"{np.mean([r[0] for r in rows]):.4f}",
                     f"{np.mean([r[1] for r in rows]):.3f}",
                     f"{sum(bool(np.all(r[2] >= 1.0)) for r in rows)}/{len(rows)} keys all >= 1",
                     "", "", ""])
    print(markdown(["variant", "key", f"{args.split} / oracle", "goals",
                    "fixed / default teacher", "aim error median, p90 (deg)", "other mode",
                    "fit s"], body))
    return 0


# ==============================================================================================
# the oracle


COARSE_BLOCK, COARSE_BLOCKS = 10, 4


def _exhaustive_coarse(env, params, puck_xy, block: int, blocks: int):
    """The best of all 25^blocks plans that hold each action `block` steps (then coast)."""
    from gdqn_jax.env.rollout import NO_OP, rollout_plan

    horizon = int(params.max_steps_in_episode)
    rest = np.stack(np.meshgrid(*[np.arange(25)] * (blocks - 1), indexing="ij"), -1)
    rest = jnp.asarray(rest.reshape(-1, blocks - 1), jnp.int32)

    @jax.jit
    def chunk(first):
        d = jnp.concatenate([jnp.full((rest.shape[0], 1), first, jnp.int32), rest], axis=1)
        plans = jnp.repeat(d, block, axis=1)
        plans = jnp.concatenate(
            [plans, jnp.full((plans.shape[0], horizon - block * blocks), NO_OP, jnp.int32)], 1)
        out = jax.vmap(lambda p: rollout_plan(env, params, puck_xy, p))(plans)
        i = jnp.argmax(out.ret)
        return out.ret[i], d[i], out.steps[i], out.goal[i]

    best = None
    for first in range(25):
        ret, d, steps, goal = jax.device_get(chunk(jnp.int32(first)))
        if best is None or float(ret) > best["best_return"]:
            best = {"best_return": float(ret), "blocks": d.tolist(), "steps": int(steps),
                    "goal": bool(goal)}
    best["plans"] = 25**blocks
    return best


def _run_planner(env, params, xy, config, seed: int):
    from gdqn_jax.oracle import make_planner

    planner = make_planner(env, params, config)
    p = jax.tree.map(jnp.asarray, params)
    t0 = time.perf_counter()
    compiled = planner.compiled(jax.random.key(seed), p, xy.shape[0])
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    out = jax.device_get(compiled(jax.random.key(seed), p, xy))
    return {"best_return": np.asarray(out.best_return, np.float64).tolist(),
            "steps": np.asarray(out.steps).tolist(), "goal": np.asarray(out.goal).tolist(),
            "wall_s": time.perf_counter() - t0, "compile_s": compile_s,
            "env_steps_per_layout": config.env_steps_per_layout(planner.max_steps)}


# the teachers whose recorded strikes can beat the oracle's: (aim search, aim margin), all with
# the goal bonus of 100; the narrow teacher (aim_margin 0.003) is what the narrow-aim
# controller copies
RULER_TEACHERS = tuple((search, margin) for search in ("grid", "modes")
                       for margin in (aimed.AIM_MARGIN, 0.003))


def _ruler_args(p):
    p.add_argument("--files", nargs="+", default=["fixed", "eval", "validation"],
                   help="the paper preset's shipped oracle files (their kinds)")
    p.add_argument("--run", action="append", default=[],
                   help="a learned-aim run folder: its seeds' controllers' strikes too")
    p.add_argument("--write", action="store_true",
                   help="re-search each layout a strike beats, seeded with those strikes, and "
                        "write the shipped file")


def _recorded_plans(env, params, xy, act) -> tuple[np.ndarray, np.ndarray]:
    """(returns [L], plans [L, H]): a grid policy's greedy episodes from the layouts, and its
    recorded actions as open-loop plans (the env is deterministic: each replays its episode)."""
    from gdqn_jax.env.rollout import NO_OP, live_actions, rollout, rollout_plan

    def one(p):
        plan = live_actions(rollout(env, params, p, act, record=True), NO_OP)
        return rollout_plan(env, params, p, plan).ret, plan

    ret, plans = jax.jit(lambda xs: jax.lax.map(one, xs, batch_size=16))(jnp.asarray(xy))
    return np.asarray(ret), np.asarray(plans)


@subcommand("ruler", "strikes that beat the shipped oracle, and the oracle re-searched with them")
@arguments(_ruler_args)
def cmd_ruler(args) -> int:
    """The oracle is the ruler of every optimality, so no policy may beat it. On each shipped
    oracle file's layouts, the aimed teachers of RULER_TEACHERS (and each --run's controllers)
    play their greedy episodes; a layout where one scores above the file's best_return is
    listed, and with --write re-searched by the file's own search with every such strike as a
    fixed candidate (`oracle.reseed`), and the file rewritten."""
    from gdqn_jax.oracle import reseed, shipped_oracle
    from gdqn_jax.oracle import write_json as write_oracle_json
    from gdqn_jax.policy import controller_policy

    env, params = gdqn_jax.make(preset="paper")
    actors = [(f"aimed teacher (goal bonus {TEACHER_BONUS:g}, aim_search={search}, "
               f"aim_margin={margin:g})",
               OnState(lambda s, a=search, m=margin: aimed_teacher_action(
                   s, params, TEACHER_BONUS, search=a, margin=m)))
              for search, margin in RULER_TEACHERS]
    for run in args.run:
        option_set = run_config(run).get("option_set") or "a learned-aim run"
        for seed, pol in run_policies(run):
            actors.append((f"{option_set} controller (play --controller), seed {seed}",
                           controller_policy(pol).grid_act))
    rows = []
    for kind in args.files:
        data = shipped_oracle("paper", kind)
        xy = np.float32([e["puck_xy"] for e in data["layouts"]])
        names = [e["name"] for e in data["layouts"]]
        best = np.asarray([e["best_return"] for e in data["layouts"]])
        better: dict[str, list] = {}
        for label, act in actors:
            ret, plans = _recorded_plans(env, params, xy, act)
            for i in np.flatnonzero(ret > best):
                better.setdefault(names[i], []).append((label, plans[i]))
                rows.append({"file": kind, "layout": names[i], "by": label,
                             "return": float(ret[i]), "oracle": float(best[i]),
                             "ratio": float(ret[i] / best[i])})
        if args.write and better:
            new = reseed(data, {n: [(lab, a.tolist()) for lab, a in v]
                                for n, v in better.items()},
                         progress=lambda i, n, k=kind: print(f"{k}: {i}/{n} re-searched",
                                                             flush=True))
            path = Path(gdqn_jax.oracle.__file__).parent / "data" / f"paper_{kind}.json"
            write_oracle_json(new, path)
            after = {e["name"]: e["best_return"] for e in new["layouts"]}
            for r in rows:
                if r["file"] == kind:
                    r["new_oracle"] = float(after[r["layout"]])
    cols = ["file", "layout", "by", "return", "oracle", "ratio", "new_oracle"]
    print(records(cols, [{c: r.get(c, "") for c in cols} for r in rows], True))
    return 0


def _oracle_gap_args(p):
    p.add_argument("--preset", default="paper", choices=("paper", "si"))
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--out", default=None, help="write the measurements as JSON here")
    p.add_argument("--quick", action="store_true", help="small budgets (a smoke run)")
    p.add_argument("--skip-exhaustive", action="store_true")
    p.add_argument("--only-coarse", action="store_true", help="stop after the coarse problem")


@subcommand("oracle-gap", "how close the oracle is to the true optimum on the fixed layouts")
@arguments(_oracle_gap_args)
def cmd_oracle_gap(args) -> int:
    """1. A coarse problem solved exactly: each grid action held for 10 steps, 4 such blocks
    (25^4 = 390,625 plans, all rolled out), against the planner restricted to it. 2. The full
    problem: the default planner over several seeds against a search about 10x larger, and
    against a plain per-step CEM warm-started from the teacher with the default's budget. 3. The
    upper bound of `gdqn_jax.oracle.bound` (a relaxation: the true optimum lies between the best
    plan found and it)."""
    from gdqn_jax.oracle import OracleConfig, strike_upper_bound
    from gdqn_jax.oracle import write_json as write_oracle_json

    if args.seeds < 1:
        raise SystemExit("--seeds must be >= 1")
    env, params = gdqn_jax.make("AirHockeyStrike-v0", preset=args.preset)
    layouts = gdqn_jax.fixed_layouts(args.preset)
    names = list(layouts)
    xy = jnp.asarray([layouts[n] for n in names], jnp.float32)
    horizon = int(params.max_steps_in_episode)
    default = OracleConfig()
    if args.quick:
        default = dataclasses.replace(default, samples=128, restarts=3, profile_iterations=8,
                                      polish=8)
    # about 10x the default's env steps: twice the restarts and samples, 2.5x the rounds
    large = dataclasses.replace(
        default, restarts=2 * default.restarts, samples=2 * default.samples,
        profile_iterations=int(2.5 * default.profile_iterations),
        polish=int(2.5 * default.polish), iterations=int(2.5 * default.iterations))
    # a plain per-step CEM warm-started from the teacher, about the default's budget in env
    # steps: what the profile stage and the polish add
    rounds = default.restarts * (default.profile_iterations + default.iterations + default.polish)
    cem_only = dataclasses.replace(default, restarts=1, profile_iterations=0, polish=0,
                                   iterations=rounds // 2, samples=2 * default.samples,
                                   smoothing=0.3)
    coarse = dataclasses.replace(default, block=COARSE_BLOCK, horizon=COARSE_BLOCK * COARSE_BLOCKS)
    # the default's budget is about as many plans as the coarse problem has; this one draws a
    # tenth of them (9 restarts x 35 rounds x 130 candidates = 41k of 391k)
    coarse_small = dataclasses.replace(coarse, samples=128, profile_iterations=15, polish=20)
    report = {"preset": args.preset, "layouts": names, "configs": {
        "default": dataclasses.asdict(default), "large": dataclasses.asdict(large),
        "cem_only": dataclasses.asdict(cem_only), "coarse": dataclasses.asdict(coarse),
        "coarse_small": dataclasses.asdict(coarse_small)}}

    def say(msg):
        print(msg, flush=True)

    bounds = jax.device_get(jax.jit(jax.vmap(
        lambda p: strike_upper_bound(params, p, horizon)))(xy))
    report["upper_bound"] = np.asarray(bounds.value, np.float64).tolist()
    # the strike's reward alone (no time penalty): the bound's time term assumes the earliest
    # possible strike, which the fast strikes cannot make, so this part is the tighter check
    no_time = params.replace(time_penalty=jnp.zeros_like(params.time_penalty))
    terminal = jax.device_get(jax.jit(jax.vmap(
        lambda p: strike_upper_bound(no_time, p, horizon)))(xy))
    report["terminal_upper_bound"] = np.asarray(terminal.value, np.float64).tolist()
    r_time = float(params.time_penalty)
    say("upper bound: " + ", ".join(f"{n} {b:.2f}" for n, b in zip(names, bounds.value,
                                                                        strict=True)))
    if not args.skip_exhaustive:
        t0 = time.perf_counter()
        exact = [_exhaustive_coarse(env, params, xy[i], COARSE_BLOCK, COARSE_BLOCKS)
                 for i in range(len(names))]
        report["coarse_exhaustive"] = exact
        report["coarse_exhaustive_s"] = time.perf_counter() - t0
        for label, config in (("coarse_planner", coarse), ("coarse_small", coarse_small)):
            found_runs = [_run_planner(env, params, xy, config, s) for s in range(args.seeds)]
            report[label] = found_runs
            plans = found_runs[0]["env_steps_per_layout"] // horizon
            for i, n in enumerate(names):
                found = [r["best_return"][i] for r in found_runs]
                gap = exact[i]["best_return"] - min(found)
                say(f"{label} {n:>6}: exhaustive {exact[i]['best_return']:.3f} "
                    f"({exact[i]['plans']} plans), planner ({plans} plans scored) min/max over "
                    f"{args.seeds} seeds {min(found):.3f}/{max(found):.3f}, worst gap {gap:.3f}")
        if args.only_coarse:
            if args.out:
                write_oracle_json(report, args.out)
            return 0
    for label, config, seeds in (("default", default, args.seeds), ("large", large, 1),
                                 ("cem_only", cem_only, args.seeds)):
        found_runs = [_run_planner(env, params, xy, config, s) for s in range(seeds)]
        report[label] = found_runs
        for i, n in enumerate(names):
            found = [r["best_return"][i] for r in found_runs]
            say(f"{label:>8} {n:>6}: mean {np.mean(found):.2f} min {min(found):.2f} "
                f"max {max(found):.2f}  ({found_runs[0]['wall_s'] / len(names):.1f} s and "
                f"{found_runs[0]['env_steps_per_layout'] / 1e6:.1f}M env steps per layout)")
    summary = {}
    for i, n in enumerate(names):
        d = [r["best_return"][i] for r in report["default"]]
        all_runs = [*report["default"], *report["large"], *report["cem_only"]]
        j = int(np.argmax([r["best_return"][i] for r in all_runs]))
        best_known = all_runs[j]["best_return"][i]
        best_terminal = best_known + r_time * all_runs[j]["steps"][i]
        summary[n] = s = {
            "default_mean": float(np.mean(d)), "default_min": float(min(d)),
            "large": report["large"][0]["best_return"][i], "best_known": best_known,
            "upper_bound": report["upper_bound"][i],
            "gap_default_to_best_known_pct": 100 * (best_known - float(np.mean(d))) / best_known,
            "gap_best_known_to_bound_pct": 100 * (report["upper_bound"][i] - best_known)
            / report["upper_bound"][i],
            "cem_only_mean": float(np.mean([r["best_return"][i] for r in report["cem_only"]])),
            "best_known_steps": all_runs[j]["steps"][i],
            "best_known_terminal_reward": best_terminal,
            "terminal_upper_bound": report["terminal_upper_bound"][i],
            "gap_terminal_to_bound_pct": 100 * (report["terminal_upper_bound"][i] - best_terminal)
            / report["terminal_upper_bound"][i],
        }
        say(f"{n:>6}: default {s['default_mean']:.2f} (min {s['default_min']:.2f}), large "
            f"{s['large']:.2f}, per-step CEM {s['cem_only_mean']:.2f}, bound "
            f"{s['upper_bound']:.2f} | default is {s['gap_default_to_best_known_pct']:.2f}% "
            f"below the best known; the best known is within "
            f"{s['gap_best_known_to_bound_pct']:.2f}% of the bound, its strike's reward "
            f"{s['best_known_terminal_reward']:.2f} (in {s['best_known_steps']} steps) within "
            f"{s['gap_terminal_to_bound_pct']:.2f}% of the strike-reward bound "
            f"{s['terminal_upper_bound']:.2f}")
    report["summary"] = summary
    report["device"] = str(jax.devices()[0].device_kind)
    if args.out:
        write_oracle_json(report, args.out)
        say(f"-> {args.out}")
    return 0


# ==============================================================================================


def main(argv=None) -> int:
    return run_driver(__doc__, SUBCOMMANDS, argv)


if __name__ == "__main__":
    sys.exit(main())
