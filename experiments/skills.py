"""The goal-conditioned striker (docs/skills.md; docs/skills-results.md): its report, the seeds'
table, and the measurements behind the guide's choices, one subcommand each:

    python experiments/skills.py report runs/skills [--direct runs/train] [--split eval]
        [--straight gdqn_jax/oracle/data/paper_goals_straight_eval.json] [--out DIR]
    python experiments/skills.py table runs/skills-seeds/seed-*/report/report.json
    python experiments/skills.py straight-oracle --split eval --out FILE.json [--quick]
    python experiments/skills.py precision --straight FILE.json [--precision 0,20,60]
    python experiments/skills.py direct-paths validation|eval
    python experiments/skills.py values RUN [--pucks 2048 8192] [--symmetric]
    python experiments/skills.py aim [--split validation] [--keys 0 1]

`python experiments/skills.py SUBCOMMAND --help` says what each measures. Each cell of a skill
table: the mean return over the per-goal oracle's, the rate of goals scored with the goal's
skill, and the median |y* - y_g| over the pairs the oracle scores a goal on.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from _common import TEACHER_BONUS, markdown, oracle_layouts, run_driver

import gdqn_jax
from gdqn_jax import goal_eval
from gdqn_jax.env.goals import SKILLS, with_goal
from gdqn_jax.env.params import OBS_SIZE, make_params
from gdqn_jax.env.state import state_from_obs
from gdqn_jax.teachers import aimed, skill_teacher_action

DATA = Path(__file__).resolve().parents[1] / "gdqn_jax" / "oracle" / "data"
RATIO, MISS = 0.90, 0.5  # the targets: >= 0.90 of the oracle and a median miss <= 0.5

SUBCOMMANDS: dict[str, tuple] = {}


def subcommand(name: str, help: str, add):
    def register(fn):
        SUBCOMMANDS[name] = (add, fn, help)
        return fn
    return register


def skill_teacher(params, aim=None):
    """policy(obs [10]): the skill teacher (goal bonus 100, the recipe's); `aim(puck, goal) ->
    theta` gives the aim it flies (a learned one, another search) instead of `aimed.skill_aim`."""
    def act(obs):
        goal = obs[OBS_SIZE:]
        state = state_from_obs(obs[:OBS_SIZE])
        theta = None if aim is None else aim(state.puck_pos, goal)
        return skill_teacher_action(state, with_goal(params, goal), TEACHER_BONUS, theta)

    return act


def precision_aim(params, precision: float):
    """The skill teacher's search at another precision term (`aimed.SKILL_PRECISION`)."""
    return lambda puck, goal: aimed.skill_aim(puck, with_goal(params, goal), TEACHER_BONUS,
                                              precision)


def straight_pairs(path):
    """The direct pairs of a straight-shot oracle file: (entries, xy, goal asked (the direct
    skill), target scored (bank = STRAIGHT), the oracle's mean best return)."""
    data = json.loads(Path(path).read_text())["layouts"]
    xy = jnp.asarray([e["puck_xy"] for e in data], jnp.float32)
    scored = jnp.asarray([e["target"] for e in data], jnp.float32)
    return data, xy, scored.at[:, 1].set(0.0), scored, float(np.mean([e["best_return"]
                                                                       for e in data]))


def outcomes(params, policy, xy, goal, scored=None):
    return jax.jit(lambda a, b, c: goal_eval.pair_outcomes(params, policy, a, b, c))(
        xy, goal, scored)


# ==============================================================================================
# the report and the seeds' table


def _report_args(p):
    p.add_argument("run")
    p.add_argument("--direct", default=None, help="a run of the striking env (direct only)")
    p.add_argument("--split", choices=goal_eval.GOAL_SPLITS, default="eval")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--straight", default=None,
                   help="the straight-shot oracle of the direct pairs (`straight-oracle`): the "
                        "direct skill's second ruler")
    p.add_argument("--out", default=None, help="default: RUN/report")
    p.add_argument("--values-key", type=int, default=0,
                   help="the key of the fitted chooser's spawn-box pucks (skill_values)")


def _skill_table(names, outs, oracle, params) -> dict:
    rows = {}
    for skill in SKILLS:
        idx = np.asarray([i for i, n in enumerate(names) if n.endswith("/" + skill)])
        best = np.asarray([oracle[names[i]]["best_return"] for i in idx])
        scored = jnp.asarray([bool(oracle[names[i]]["goal"]) for i in idx])
        part = jax.tree.map(lambda x, idx=idx: x[idx], outs)
        m = {k: float(v) for k, v in goal_eval.group_metrics(part, scored, params.y_max).items()}
        m["optimality"] = float(np.mean(np.asarray(part["ret"]))) / float(np.mean(best))
        m["per_pair_min"] = float(np.min(np.asarray(part["ret"]) / best))
        rows[skill] = m
    return rows


def _oracle_rows(names, oracle, params) -> dict:
    rows = {}
    for skill in SKILLS:
        es = [oracle[n] for n in names if n.endswith("/" + skill)]
        dy = [abs(e["cross_y"] - e["target"][0]) if e["cross_y"] is not None else 2 * float(
            params.y_max) for e in es if e["goal"]]
        rows[skill] = {"return": float(np.mean([e["best_return"] for e in es])),
                       "success": float(np.mean([e["skill_goal"] for e in es])),
                       "dy": float(np.median(dy)) if dy else float("nan"), "optimality": 1.0}
    return rows


def _straight_rows(pol, params, path) -> dict:
    """The direct skill against the straight-shot oracle: the striker's and the skill teacher's
    episodes on its pairs, scored by the straight reward (no accuracy term after a side wall)."""
    data, xy, goal, scored, best = straight_pairs(path)
    rows = {}
    for who, policy in (("striker", pol.act), ("teacher", skill_teacher(params))):
        ret = float(np.mean(np.asarray(outcomes(params, policy, xy, goal, scored)["ret"])))
        rows[who] = {"return": ret, "optimality": ret / best}
    rows["oracle"] = {"return": best, "optimality": 1.0,
                      "skill_goal": float(np.mean([e["skill_goal"] for e in data])),
                      "count": len(data)}
    return rows


def _chooser_rows(pol, direct, params, n: int = 64, value: str = "q", values=None) -> dict:
    """The chooser's and the direct-only striker's episodes on the first n evaluation layouts,
    scored by the striking env's reward (and the chooser's under its own goal's)."""
    from gdqn_jax.env.rollout import record_plan
    from gdqn_jax.env.state import observation, state_at
    from gdqn_jax.oracle.results import eval_layouts
    from gdqn_jax.policy import choose_skill, play

    layouts = list(eval_layouts(params, n).values())
    choose = jax.jit(lambda obs: choose_skill(pol, obs, value=value, values=values))
    out = {"chooser": [], "chooser_own_goal": [], "chooser_goals": [], "skills": []}
    for xy in layouts:
        g = np.asarray(choose(observation(state_at(params, xy))))
        ep = play(pol, xy, goal=g)
        plain = record_plan(params, xy, ep.episode.actions)
        out["chooser"].append(plain.ret)
        out["chooser_own_goal"].append(ep.ret)
        out["chooser_goals"].append(plain.goal)
        out["skills"].append(SKILLS[[0.0, 1.0, -1.0].index(float(g[1]))])
    res = {"chooser_return": float(np.mean(out["chooser"])),
           "chooser_own_goal_return": float(np.mean(out["chooser_own_goal"])),
           "chooser_goal_rate": float(np.mean(out["chooser_goals"])),
           "chooser_skills": {s: out["skills"].count(s) for s in SKILLS}}
    if direct is not None:
        plays = [play(direct, xy) for xy in layouts]
        res["direct_return"] = float(np.mean([p.ret for p in plays]))
        res["direct_goal_rate"] = float(np.mean([p.goal for p in plays]))
    return res


def _crossings_figure(names, goal, outs, teacher, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(12, 4), sharey=True)
    for ax, skill in zip(axes, SKILLS, strict=True):
        idx = np.asarray([i for i, n in enumerate(names) if n.endswith("/" + skill)])
        yg = np.asarray(goal)[idx, 0]
        ax.plot([-1, 1], [-1, 1], color="0.7", lw=1, label="y* = y_g")
        ax.axhspan(-1, 1, color="#d8f0dc", zorder=0, label="scoring band")
        ax.scatter(yg, np.asarray(teacher["cross_y"])[idx], s=14, color="0.55", marker="x",
                   label="skill teacher alone")
        ok = np.asarray(outs["success"])[idx]
        y = np.asarray(outs["cross_y"])[idx]
        ax.scatter(yg[ok], y[ok], s=16, color="tab:blue", label="striker, skill goal")
        ax.scatter(yg[~ok], y[~ok], s=16, color="tab:red", label="striker, other")
        ax.set_title(skill)
        ax.set_xlabel("target y_g")
        ax.set_ylim(-9.5, 9.5)
    axes[0].set_ylabel("crossing y* on the goal line")
    axes[0].legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _bank_gif(pol, names, xy, goal, outs, path: Path) -> None:
    from gdqn_jax.policy import play
    from gdqn_jax.wrappers.render import episode_frames, write_gif

    ok = [i for i, n in enumerate(names) if n.endswith("/bank_plus") and bool(outs["success"][i])]
    if not ok:
        return
    g = np.asarray(goal[ok[0]])
    ep = play(pol, np.asarray(xy[ok[0]]), goal=g).episode
    write_gif(episode_frames(jax.device_get(with_goal(pol.env_params.env, jnp.asarray(g))), ep),
              path, fps=20)


def _report_markdown(r: dict) -> str:
    lines = [f"Goal-conditioned striker `{r['run']}` (seed {r['seed']}, {r['env_steps']:,} env "
             f"steps) on the {r['split']} pairs, {goal_eval.NUM_PER_SKILL} per skill.", ""]
    lines.append(markdown(["skill", "who", "return / oracle", "skill goals",
                           "median abs(y* - y_g)"],
                          [[skill, who, f"{m['optimality']:.3f} ({m['return']:.1f})",
                            f"{m['success']:.2f}", f"{m['dy']:.2f}"]
                           for skill in SKILLS for who in ("striker", "teacher", "oracle")
                           for m in (r[who][skill],)]))
    if "straight" in r:
        s = r["straight"]
        lines += ["", f"The direct skill against the straight-shot oracle ({s['oracle']['count']} "
                  f"pairs, mean {s['oracle']['return']:.1f}): striker "
                  f"{s['striker']['optimality']:.3f}, teacher {s['teacher']['optimality']:.3f}."]
    c = r["chooser"]
    lines += ["", f"Chooser on the first 64 evaluation layouts, scored by the striking env's "
              f"reward: return {c['chooser_return']:.1f}, goals {c['chooser_goal_rate']:.2f} "
              f"(under its own goals' rewards {c['chooser_own_goal_return']:.1f}); skills "
              f"chosen {c['chooser_skills']}."]
    if "direct_return" in c:
        lines.append(f"Direct-only striker on the same layouts: return {c['direct_return']:.1f}, "
                     f"goals {c['direct_goal_rate']:.2f}.")
    for key, what in (("chooser_rollout", "The rollout chooser (value='rollout')"),
                      ("chooser_fitted", "The fitted chooser (value='fitted', skill_values)")):
        if key in r:
            c = r[key]
            lines.append(f"{what}: return {c['chooser_return']:.1f}, goals "
                         f"{c['chooser_goal_rate']:.2f}; skills chosen {c['chooser_skills']}.")
    return "\n".join(lines)


@subcommand("report", "per skill: the striker, its teacher alone and the oracle; the chooser "
                      "against a direct-only striker", _report_args)
def cmd_report(args) -> int:
    """Per skill (the shipped goal oracle's pairs of the split): the striker, the skill teacher
    alone (goal bonus 100) and the oracle. The chooser (`policy.choose_skill`, 15 candidate
    goals; its q, rollout and fitted values) picks one goal per layout from its first
    observation; its episodes are scored by the striking env's own reward beside a direct-only
    striker's (--direct), on the first 64 evaluation layouts. Writes report.md, report.json,
    crossings.png and bank_plus.gif under --out."""
    from gdqn_jax.oracle.results import entries, goal_pairs
    from gdqn_jax.skill_values import fit_skill_values

    out = Path(args.out or Path(args.run) / "report")
    out.mkdir(parents=True, exist_ok=True)
    pol = gdqn_jax.load_policy(args.run, seed=args.seed)
    if not hasattr(pol.env_params, "goals"):
        raise SystemExit(f"{args.run}: not a goal run (TrainConfig.goals)")
    params = pol.env_params.env
    if pol.env_overrides:
        raise SystemExit("the shipped goal oracle holds for the unmodified preset only")
    oracle = entries(goal_eval.shipped_goal_oracle(pol.preset, args.split))
    layouts, goals = goal_pairs(params, args.split, goal_eval.NUM_PER_SKILL)
    names = list(layouts)
    xy = jnp.asarray([layouts[n] for n in names], jnp.float32)
    goal = jnp.asarray([goals[n] for n in names], jnp.float32)
    striker = outcomes(params, pol.act, xy, goal)
    teacher = outcomes(params, skill_teacher(params), xy, goal)
    report = {"run": str(args.run), "split": args.split, "seed": pol.seed,
              "env_steps": pol.env_steps,
              "striker": _skill_table(names, striker, oracle, params),
              "teacher": _skill_table(names, teacher, oracle, params),
              "oracle": _oracle_rows(names, oracle, params)}
    if args.straight:
        report["straight"] = _straight_rows(pol, params, args.straight)
    direct = gdqn_jax.load_policy(args.direct) if args.direct else None
    report["chooser"] = _chooser_rows(pol, direct, params)
    report["chooser_rollout"] = _chooser_rows(pol, direct, params, value="rollout")
    values = fit_skill_values(pol, jax.random.key(args.values_key))  # spawn-box pucks only
    report["chooser_fitted"] = _chooser_rows(pol, None, params, value="fitted", values=values)
    _crossings_figure(names, goal, striker, teacher, out / "crossings.png")
    _bank_gif(pol, names, xy, goal, striker, out / "bank_plus.gif")
    (out / "report.json").write_text(json.dumps(report, indent=1) + "\n")
    (out / "report.md").write_text(_report_markdown(report) + "\n")
    print(_report_markdown(report))
    return 0


def _table_args(p):
    p.add_argument("reports", nargs="+", help="report.json files (`report`)")


@subcommand("table", "the seeds' table, from each seed's report.json", _table_args)
def cmd_table(args) -> int:
    """Per skill: return over the per-goal oracle's, goals scored with the goal's skill, the
    median |y* - y_g|; the skill teacher alone and the oracle as rows; per seed whether it meets
    the targets (>= 0.90 of the oracle and a median miss <= 0.5, every skill); then the
    choosers."""
    reports = [json.loads(Path(p).read_text()) for p in args.reports]

    def cells(rows):
        return [f"{rows[s]['optimality']:.3f} / {rows[s]['success']:.2f} / {rows[s]['dy']:.2f}"
                for s in SKILLS]

    def meets(rows):
        ok = [rows[s]["optimality"] >= RATIO and rows[s]["dy"] <= MISS for s in SKILLS]
        return f"{sum(ok)} of {len(ok)} skills"

    t = reports[0]
    body = [["skill teacher alone", *cells(t["teacher"]), meets(t["teacher"])],
            ["oracle", *cells(t["oracle"]), ""]]
    body += [[f"seed {r['seed']} ({r['env_steps'] / 1e6:.2f}M)", *cells(r["striker"]),
              meets(r["striker"])] for r in reports]
    lines = [f"The {t['split']} pairs (64 per skill).", "",
             markdown(["row", *(f"{s}: ratio / goals / miss" for s in SKILLS), "targets"], body)]
    if all("straight" in r for r in reports):
        lines += ["", "The direct skill against the straight-shot oracle (no side wall before the "
                  f"line; {t['straight']['oracle']['count']} pairs): the skill teacher "
                  f"{t['straight']['teacher']['optimality']:.3f}, the seeds "
                  + ", ".join(f"{r['straight']['striker']['optimality']:.3f}" for r in reports)
                  + "."]
    body = []
    for r in reports:
        c = r["chooser"]
        body.append([str(r["seed"]), f"{c['chooser_return']:.1f} "
                     f"({c['chooser_own_goal_return']:.1f})", f"{c['chooser_goal_rate']:.2f}",
                     str(c["chooser_skills"]), f"{c.get('direct_return', float('nan')):.1f}",
                     f"{c.get('direct_goal_rate', float('nan')):.2f}"])
    lines += ["", markdown(["seed", "chooser return (own goals)", "chooser goals",
                            "skills chosen", "direct-only return", "direct-only goals"], body)]
    for key, name in (("chooser_rollout", "rollout"), ("chooser_fitted", "fitted")):
        if all(key in r for r in reports):
            lines += ["", markdown(
                ["seed", f"{name} chooser return", "goals", "skills chosen"],
                [[str(r["seed"]), f"{r[key]['chooser_return']:.1f}",
                  f"{r[key]['chooser_goal_rate']:.2f}", str(r[key]["chooser_skills"])]
                 for r in reports])]
    print("\n".join(lines))
    return 0


# ==============================================================================================
# the direct skill's rulers and teachers


def _straight_oracle_args(p):
    p.add_argument("--split", choices=("eval", "validation"), default="eval")
    p.add_argument("--num", type=int, default=64)
    p.add_argument("--out", required=True)
    p.add_argument("--start", type=int, default=0, help="plan the direct pairs [start, stop)")
    p.add_argument("--stop", type=int, default=None)
    p.add_argument("--quick", action="store_true",
                   help="a tenth of the search (3 restarts, 10 profile and 40 polish rounds of "
                        "256 plans): about 0.6 s a pair")


@subcommand("straight-oracle", "the direct skill's straight-shot oracle: no accuracy term "
                               "after a side wall", _straight_oracle_args)
def cmd_straight_oracle(args) -> int:
    """The planner's default search (the shipped goal oracle's) per (layout, target) of the
    direct pairs, under the reward with EnvParams.bank = STRAIGHT, which pays the accuracy term
    only when the puck touches no side wall before the line. The paper's direct reward pays it
    whatever the path, so the shipped oracle banks most of its direct shots; this is the ruler of
    a skill that must not. Writes an oracle file shaped as the shipped ones ("target" [y_g, 2])."""
    from gdqn_jax.env.rewards import STRAIGHT
    from gdqn_jax.oracle.planner import OracleConfig, make_planner
    from gdqn_jax.oracle.results import goal_pairs, replay, write_json
    from gdqn_jax.teachers import SkillTeacherEnv

    params = jax.tree.map(jnp.asarray, make_params("paper"))
    layouts, goals = goal_pairs(params, args.split, args.num)
    names = [n for n in layouts if n.endswith("/direct")][args.start:args.stop]
    config = OracleConfig(samples=256, profile_iterations=10, polish=40, restarts=3) \
        if args.quick else OracleConfig()
    planner = make_planner(SkillTeacherEnv("paper"), params, config)
    key = jax.random.key(0)
    compiled = planner.compiled(key, params, 1)
    found, t0 = [], time.perf_counter()
    for i, name in enumerate(names):
        target = np.float32([goals[name][0], STRAIGHT])
        p = with_goal(params, target)
        xy = np.float32(layouts[name])
        plan = jax.device_get(compiled(key, p, jnp.asarray(xy[None])))
        steps = int(plan.steps[0])
        actions = np.asarray(plan.actions[0])[:steps]
        ep = replay(p, xy, actions)
        wall = float(ep.infos[-1]["first_wall"]) if ep.strike else 0.0
        found.append({"name": name, "puck_xy": [float(v) for v in layouts[name]],
                      "best_return": ep.ret, "actions": actions.tolist(), "goal": ep.goal,
                      "strike": ep.strike, "steps": steps,
                      "teacher_return": float(plan.teacher_return[0]),
                      "target": [float(v) for v in target], "skill": "direct",
                      "cross_y": float(ep.infos[-1]["cross_y"]) if ep.strike else None,
                      "first_wall": wall, "skill_goal": bool(ep.goal and wall == 0.0)})
        print(f"{i + 1}/{len(names)} {name} best {ep.ret:.1f} teacher "
              f"{found[-1]['teacher_return']:.1f}", flush=True)
    write_json({"format": 1, "preset": "paper", "kind": "grid", "layouts": found,
                "settings": {**config.__dict__, "layouts": f"straight_{args.split}"},
                "timing": {"plan_s": round(time.perf_counter() - t0, 3)}}, args.out)
    return 0


def _precision_args(p):
    p.add_argument("--straight", required=True, help="a straight-shot oracle file")
    p.add_argument("--precision", default="0,20,60")
    p.add_argument("--per-pair", action="store_true",
                   help="also each precision's per-pair return over the oracle's: its "
                        "quantiles and its correlation with the puck's |y| and x")


@subcommand("precision", "the skill teacher's precision term against the straight-shot oracle",
            _precision_args)
def cmd_precision(args) -> int:
    """For each precision (`aimed.SKILL_PRECISION`), the skill teacher (goal bonus 100) flies
    the direct pairs of the straight-shot oracle file, scored by the straight reward (no
    accuracy term after a side wall), as `report --straight` scores them: the mean return over
    the oracle's, the rate of goals scored straight, and the median |y* - y_g| over the pairs
    the oracle scores straight."""
    params = make_params("paper")
    data, xy, goal, scored, best = straight_pairs(args.straight)
    straight = np.asarray([e["skill_goal"] for e in data])
    print(f"{len(data)} direct pairs; the oracle's mean return {best:.1f}, "
          f"scored straight on {straight.mean():.2f}")
    body = []
    for precision in (float(p) for p in args.precision.split(",")):
        out = outcomes(params, skill_teacher(params, precision_aim(params, precision)), xy, goal,
                       scored)
        ret = np.asarray(out["ret"])
        m = goal_eval.group_metrics(out, jnp.asarray(straight), params.y_max)
        body.append([f"{precision:g}", f"{ret.mean() / best:.3f}", f"{float(m['success']):.2f}",
                     f"{float(m['dy']):.2f}"])
        if args.per_pair:
            ratio = ret / np.asarray([e["best_return"] for e in data])
            q = np.quantile(ratio, [0.0, 0.1, 0.5, 0.9, 1.0])
            corr = [np.corrcoef(ratio, v)[0, 1] for v in (np.abs(np.asarray(xy[:, 1])),
                                                         np.asarray(xy[:, 0]))]
            body.append(["", f"per pair: min {q[0]:.3f}, p10 {q[1]:.3f}, median {q[2]:.3f}, "
                         f"p90 {q[3]:.3f}, max {q[4]:.3f}; correlation with |y| {corr[0]:.2f}, "
                         f"with x {corr[1]:.2f}", "", ""])
    print(markdown(["precision", "return / oracle", "goals scored straight", "median miss"],
                   body))
    return 0


def _any_path_aim(params, precision):
    """The best of the three strike modes' refined aims (as `aimed.aim(search="modes")`), each
    angle scored with the precision term (as `aimed.skill_aim`)."""
    def aim(puck, goal):
        gp = with_goal(params, goal)
        coarse = jnp.asarray(aimed.AIM_COARSE)
        worst = aimed._robust_scores(coarse, aimed.AIM_COARSE_STEP, puck, gp, TEACHER_BONUS,
                                     precision)
        mode = aimed.strike_mode(puck, coarse, gp)

        def refine(k):
            fine = coarse[jnp.argmax(jnp.where(mode == k, worst, -jnp.inf))] + jnp.asarray(
                aimed.AIM_FINE)
            score = aimed._robust_scores(fine, aimed.AIM_FINE_STEP, puck, gp, TEACHER_BONUS,
                                         precision)
            return fine[jnp.argmax(score)], jnp.max(score)

        angles, scores = jax.vmap(refine)(jnp.arange(3))
        return angles[jnp.argmax(scores)]

    return aim


def _direct_paths_args(p):
    p.add_argument("split", choices=("validation", "eval"))
    p.add_argument("--precision", default="60,20")


@subcommand("direct-paths", "the direct skill's teacher held to the straight path against one "
                            "free to bank", _direct_paths_args)
def cmd_direct_paths(args) -> int:
    """On the direct pairs of the shipped per-goal oracle: the skill teacher restricted to the
    straight path (`aimed.skill_aim`, the skills recipe's) against one free to bank (the best of
    the three strike modes, each refined, under the same precision term). The paper's reward
    pays a direct target's accuracy term whatever the puck's path; a goal scored *with the
    direct skill* touches no side wall before the line (`goals.skill_success`)."""
    params = make_params("paper")
    data = [e for e in json.loads((DATA / f"paper_goals_{args.split}.json").read_text())
            ["layouts"] if e["skill"] == "direct"]
    xy = jnp.asarray([e["puck_xy"] for e in data], jnp.float32)
    goal = jnp.asarray([e["target"] for e in data], jnp.float32)
    best = float(np.mean([e["best_return"] for e in data]))
    scored = np.asarray([e["goal"] for e in data])
    print(f"{len(data)} direct pairs ({args.split}); the oracle's mean return {best:.1f}")
    body = []
    for any_path in (False, True):
        for precision in (float(p) for p in args.precision.split(",")):
            aim = (_any_path_aim if any_path else precision_aim)(params, precision)
            out = outcomes(params, skill_teacher(params, aim), xy, goal)
            dy = np.where(scored, np.asarray(out["dy"]), np.nan)
            body.append(["free to bank" if any_path else "straight (skill_aim)",
                         f"{precision:g}", f"{float(np.mean(out['ret'])) / best:.3f}",
                         f"{float(np.mean(out['success'])):.2f}", f"{np.nanmedian(dy):.2f}"])
    print(markdown(["teacher", "precision", "return / oracle", "goals with the skill",
                    "median miss"], body))
    return 0


# ==============================================================================================
# the chooser's values and the learned aim


def _cached(path: Path, compute):
    """The flights at `path` (.npy), flown and written the first time."""
    if path.exists():
        return np.load(path)
    out = np.asarray(compute())
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npy")
    np.save(tmp, out)
    tmp.replace(path)
    return out


def _print_aim_asymmetry(pol, val, goals, flip):
    """How far the run's learned aim, and the skill teacher's searched aim, are from mirror
    symmetry on the validation layouts: |aim(puck, goal) + aim(mirrored puck, mirrored goal)|
    over every (layout, candidate goal) pair (a mirror negates the aim's angle)."""
    from gdqn_jax.agents import skills

    params = pol.env_params.env
    aim_w = pol.params["params"]["aim"]
    symmetric = bool(pol.config.network.aim_symmetric)

    def learned(puck, goal):
        return skills.fitted_goal_aim(aim_w, puck, goal, params, symmetric)

    def searched(puck, goal):
        return aimed.skill_aim(puck, with_goal(params, goal),
                               float(pol.config.guidance.aim_goal_bonus))

    for name, f in (("learned aim", learned), ("skill teacher's aim", searched)):
        grid = jax.jit(jax.vmap(jax.vmap(f, (None, 0)), (0, None)))
        gap = np.rad2deg(np.abs(np.asarray(grid(val, goals))
                                + np.asarray(grid(val * flip, -goals))))
        print(f"  the {name}'s asymmetry: median {np.median(gap):.3f} deg, p90 "
              f"{np.percentile(gap, 90):.3f}, max {gap.max():.3f}")


def _values_args(p):
    p.add_argument("run")
    p.add_argument("--pucks", type=int, nargs="+", default=[2048, 8192])
    p.add_argument("--ensemble", type=int, default=0)
    p.add_argument("--margins", type=float, nargs="*", default=[])
    p.add_argument("--no-softmax", action="store_true")
    p.add_argument("--symmetric", action="store_true")


@subcommand("values", "which fit of the chooser's value head ranks the goals best, on the "
                      "validation layouts", _values_args)
def cmd_values(args) -> int:
    """The greedy episode towards each of the 15 candidate goals is flown from each of the 64
    validation layouts (what the rollout chooser computes at decision time); each fit's choice
    is scored by the flown return of the goal it picks, beside the best goal's and the direct
    goal at the centre's. The fits: mean squared error on N spawn-box pucks, and a softmax over
    the goals ascending the expected flown return. `--ensemble K` adds the mean of K fits;
    `--margins` prefers the direct goal at the centre by that much predicted return;
    `--symmetric` adds two mirror-symmetric fits ("augmented" and "equivariant"), flies the
    mirrored validation layouts and prints how far the learned and the searched aim are from
    symmetric. The flights are kept under RUN/values-study/ and read back by a later call."""
    from gdqn_jax import skill_values as sv
    from gdqn_jax.agents.learned_aim import adam_fit, scaled_pucks, spawn_pucks
    from gdqn_jax.policy import candidate_goals

    pol = gdqn_jax.load_policy(args.run)
    params = pol.env_params.env
    goals = candidate_goals(params)
    fly = jax.jit(lambda p: sv.flown_skill_returns(pol, p, goals))
    val, _ = oracle_layouts("validation")
    cache = Path(args.run) / "values-study"
    flown_val = _cached(cache / "flown-validation.npy", lambda: fly(val))  # [64, G]
    rows = np.arange(len(val))
    direct = int(np.flatnonzero((np.asarray(goals) == [0.0, 0.0]).all(1))[0])
    print(f"{args.run} (seed {pol.seed}), validation layouts: rollout chooser "
          f"{flown_val.max(1).mean():.1f}, direct at the centre {flown_val[:, direct].mean():.1f}")
    n_max = max(args.pucks)
    pucks = spawn_pucks(jax.random.key(0), n_max, params)
    flown = jnp.asarray(_cached(cache / f"flown-pucks-{n_max}.npy", lambda: fly(pucks)))
    flown = flown / sv.VALUE_SCALE  # the first N of these for each N (spawn_pucks' one draw)
    x, xv = scaled_pucks(pucks, params), scaled_pucks(val, params)
    net = sv.SkillValueNet(int(goals.shape[0]))

    def score(pred, label):
        pick = np.asarray(jnp.argmax(pred, -1))
        print(f"  {label}: {flown_val[rows, pick].mean():.1f} "
              f"(the rollout chooser's goal on {np.mean(pick == flown_val.argmax(1)):.2f})")

    def fit(loss, n, k):
        w = net.init(jax.random.key(1 + 10 * k), x[:1])["params"]
        return jax.jit(lambda key, w: adam_fit(key, w, loss, sv.VALUE_STEPS, n))(
            jax.random.key(2 + 10 * k), w)

    if args.symmetric:
        flip = jnp.float32([1.0, -1.0])
        g = np.asarray(goals)  # the mirrored goal of each goal: (-y_g, -bank)
        perm = np.asarray([int(np.flatnonzero(np.isclose(g, [-a, -b]).all(1))[0])
                           for a, b in g])
        xm, xvm = scaled_pucks(pucks * flip, params), scaled_pucks(val * flip, params)

        def sym(w, z, zm):  # the equivariant prediction: the goals swapped at the mirrored puck
            return 0.5 * (net.apply({"params": w}, z) + net.apply({"params": w}, zm)[..., perm])

        _print_aim_asymmetry(pol, val, goals, flip)
        mirrored = _cached(cache / "flown-validation-mirrored.npy", lambda: fly(val * flip))
        gap = np.abs(mirrored[:, perm] - flown_val)
        print(f"  the striker's asymmetry on the validation layouts: mean |V(mirror) - V| "
              f"{gap.mean():.1f}, over {np.mean(gap > 1.0):.2f} of the (layout, goal) pairs by "
              f"more than 1; the rollout chooser on the mirrored layouts "
              f"{mirrored.max(1).mean():.1f}")

    for n in args.pucks:
        def mse(w, i):
            return jnp.mean((net.apply({"params": w}, x[i]) - flown[i]) ** 2)

        if args.symmetric:
            def aug(w, i):
                return 0.5 * (jnp.mean((net.apply({"params": w}, x[i]) - flown[i]) ** 2)
                              + jnp.mean((net.apply({"params": w}, xm[i]) - flown[i][:, perm])
                                         ** 2))

            def eqv(w, i):
                return jnp.mean((sym(w, x[i], xm[i]) - flown[i]) ** 2)

            score(net.apply({"params": fit(aug, n, 0)}, xv), f"mse, {n} pucks, augmented")
            score(sym(fit(eqv, n, 0), xv, xvm), f"mse, {n} pucks, equivariant")
        preds = [net.apply({"params": fit(mse, n, 0)}, xv)]
        score(preds[0], f"mse, {n} pucks")
        if not args.no_softmax:
            def soft(w, i):
                return -jnp.mean(jnp.sum(jax.nn.softmax(net.apply({"params": w}, x[i]))
                                         * flown[i], -1))

            score(net.apply({"params": fit(soft, n, 0)}, xv), f"softmax, {n} pucks")
        for k in range(1, args.ensemble):
            preds.append(net.apply({"params": fit(mse, n, k)}, xv))
        if args.ensemble > 1:
            score(jnp.mean(jnp.stack(preds), 0), f"mean of {args.ensemble} mse fits, {n} pucks")
        for m in args.margins:
            bonus = jnp.zeros(goals.shape[0]).at[direct].set(m / sv.VALUE_SCALE)
            score(preds[0] + bonus, f"mse, {n} pucks, direct preferred by {m:g}")
            if args.ensemble > 1:
                score(jnp.mean(jnp.stack(preds), 0) + bonus,
                      f"mean of {args.ensemble}, {n} pucks, direct preferred by {m:g}")
    return 0


def _aim_args(p):
    p.add_argument("--split", default="validation", choices=goal_eval.GOAL_SPLITS)
    p.add_argument("--keys", type=int, nargs="+", default=[0, 1])
    p.add_argument("--variants", nargs="+", default=["plain", "symmetric"],
                   choices=["plain", "symmetric"])


@subcommand("aim", "how much of the striker's gap to its teacher is its learned aim's", _aim_args)
def cmd_aim(args) -> int:
    """The skill teacher's controller flies the (layout, goal) pairs of the split twice over:
    with the aim it searches (`aimed.skill_aim`), and with a learned aim, the goal-conditioned
    aim network fitted to that search as a skills run fits it when it starts
    (`skills.fit_goal_aim`, one fit per key and variant; "symmetric" is `aim_symmetric=1`). Per
    skill the return over the shipped per-goal oracle, the goals scored with the goal's skill,
    the median miss; then the learned aim's error against the search (degrees) and its mirror
    asymmetry |aim(puck, goal) + aim(mirrored puck, mirrored goal)|."""
    from gdqn_jax.agents import skills

    params = make_params("paper")
    mirror_goal = skills.OBS_MIRROR[OBS_SIZE:]  # y_g and the bank code turn over
    gs = goal_eval.make_goal_eval_set(params, "paper", True)
    groups = [g for g in gs.groups if g[0] == args.split]
    lo, hi = groups[0][2], groups[-1][3]
    xy, goal, scored = gs.xy[lo:hi], gs.goal[lo:hi], gs.scored[lo:hi]
    oracle = goal_eval.goal_oracle_means(params, "paper", True)
    theta = jax.jit(jax.vmap(lambda p, g: aimed.skill_aim(p, with_goal(params, g),
                                                          TEACHER_BONUS)))(xy, goal)
    body = []

    def row(name, policy):
        out = outcomes(params, policy, xy, goal)
        cells = []
        for split, skill, a, b in groups:
            part = jax.tree.map(lambda x, a=a, b=b: x[a - lo:b - lo], out)
            m = goal_eval.group_metrics(part, scored[a - lo:b - lo], params.y_max)
            cells.append(f"{float(m['return']) / oracle[(split, skill)]:.3f} / "
                         f"{float(m['success']):.2f} / {float(m['dy']):.2f}")
        body.append([name, *cells])
        print(f"{name}: {' | '.join(cells)}", flush=True)

    row("searched (the skill teacher)", skill_teacher(params))
    errors = []
    for variant in args.variants:
        symmetric = variant == "symmetric"
        for k in args.keys:
            init = skills.goal_aim_net(symmetric).init(jax.random.key(100 + k),
                                                       jnp.zeros((1, 2 + skills.GOAL_INPUT_SIZE)))
            w = jax.jit(lambda key, w0, s=symmetric: skills.fit_goal_aim(
                key, w0, params, TEACHER_BONUS, s))(jax.random.key(k), init["params"])
            row(f"learned, {variant}, key {k}", skill_teacher(
                params, lambda puck, g, w=w, s=symmetric: skills.fitted_goal_aim(
                    w, puck, g, params, s)))
            aim = skills.fitted_goal_aim(w, xy, goal, params, symmetric)
            mirrored = skills.fitted_goal_aim(w, xy * jnp.float32([1.0, -1.0]),
                                              goal * mirror_goal, params, symmetric)
            errors.append([f"{variant}, key {k}", np.degrees(np.abs(np.asarray(aim - theta))),
                           np.degrees(np.abs(np.asarray(aim + mirrored)))])
    print(f"\n{hi - lo} {args.split} pairs; each cell: return / oracle, goals with the skill, "
          "median miss\n")
    print(markdown(["aim", *(g[1] for g in groups)], body))
    print()
    print(markdown(["aim", "error vs the search: median / p90 / max (deg)",
                    "asymmetry: median / max"],
                   [[name, f"{np.median(err):.3f} / {np.percentile(err, 90):.3f} / "
                     f"{err.max():.2f}", f"{np.median(asym):.4f} / {asym.max():.4f}"]
                    for name, err, asym in errors]))
    return 0


# ==============================================================================================


def main(argv=None) -> int:
    return run_driver(__doc__, SUBCOMMANDS, argv)


if __name__ == "__main__":
    sys.exit(main())
