"""The goal-conditioned striker (docs/skills.md; docs/skills-results.md): its report, the seeds'
table, and the measurements behind the guide's choices, one subcommand each:

    python experiments/skills.py report runs/skills [--direct runs/train] [--split eval]
        [--out DIR]
    python experiments/skills.py table runs/skills-seeds/seed-*/report/report.json
    python experiments/skills.py precision [--split validation] [--precision 0,20,60]
    python experiments/skills.py direct-paths validation|eval
    python experiments/skills.py values RUN [--pucks 2048 8192] [--symmetric]
    python experiments/skills.py aim [--split validation] [--keys 0 1]

`python experiments/skills.py SUBCOMMAND --help` says what each measures. Each cell of a skill
table: the mean return over the per-goal oracle's (the shipped goal oracle of the run's reward
setting: under the skill's reward the direct skill's ruler is the best straight strike), the
rate of goals scored with the goal's skill, the rate of strikes that take the goal's path, and
the median |y* - y_g| over the pairs the oracle scores a goal on.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from _common import TEACHER_BONUS, aimed_teacher, markdown, oracle_layouts, rollouts, run_driver

import gdqn_jax
from gdqn_jax import goal_eval
from gdqn_jax.env.goals import ANY_PATH, SKILL_BANK, SKILL_REWARD, SKILLS, reward_code, with_goal
from gdqn_jax.env.params import OBS_SIZE, make_params
from gdqn_jax.env.state import state_from_obs
from gdqn_jax.teachers import aimed, skill_teacher_action

# the targets: >= 0.90 of the ruler, a median miss <= 0.5, >= 95% of the strikes on the skill's
# path; the simulator-free chooser >= 1.01 x the direct-only striker's return
RATIO, MISS, PATH, CHOOSER = 0.90, 0.5, 0.95, 1.01

SUBCOMMANDS: dict[str, tuple] = {}


def subcommand(name: str, help: str, add):
    def register(fn):
        SUBCOMMANDS[name] = (add, fn, help)
        return fn
    return register


def skill_teacher(params, aim=None, reward=SKILL_REWARD):
    """policy(obs [10]): the skill teacher (goal bonus 100, the recipe's) under the reward
    setting `reward`; `aim(puck, goal) -> theta` gives the aim it flies (a learned one, another
    search) instead of `aimed.skill_aim`."""
    def act(obs):
        goal = obs[OBS_SIZE:]
        state = state_from_obs(obs[:OBS_SIZE])
        theta = None if aim is None else aim(state.puck_pos, goal)
        return skill_teacher_action(state, with_goal(params, goal, reward), TEACHER_BONUS,
                                    theta)

    return act


def precision_aim(params, precision: float, reward=SKILL_REWARD):
    """The skill teacher's search at another precision term (`aimed.SKILL_PRECISION`)."""
    return lambda puck, goal: aimed.skill_aim(puck, with_goal(params, goal, reward),
                                              TEACHER_BONUS, precision)


def outcomes(params, policy, xy, goal, reward=SKILL_REWARD):
    """`goal_eval.pair_outcomes` of a policy over pairs, under a reward setting, jitted."""
    return jax.jit(lambda a, b: goal_eval.pair_outcomes(params, policy, a, b, reward=reward))(
        xy, goal)


# ==============================================================================================
# the report and the seeds' table


def _report_args(p):
    p.add_argument("run")
    p.add_argument("--direct", default=None, help="a run of the striking env (direct only)")
    p.add_argument("--split", choices=goal_eval.GOAL_SPLITS, default="eval")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--out", default=None, help="default: RUN/report")


def path_rate(outs, bank: float) -> float:
    """Of the strikes in outcomes (`goal_eval.pair_outcomes`), the fraction whose path is the
    skill's: no side wall before the line for a direct goal (bank 0), that wall first for a bank
    (a strike that never reaches the line or a wall has first wall 0: a direct path)."""
    strike = np.asarray(outs["strike"])
    on_path = np.asarray(outs["first_wall"]) == bank
    return float(on_path[strike].mean()) if strike.any() else float("nan")


def _skill_table(names, outs, oracle, params) -> dict:
    rows = {}
    for skill, bank in zip(SKILLS, SKILL_BANK, strict=True):
        idx = np.asarray([i for i, n in enumerate(names) if n.endswith("/" + skill)])
        best = np.asarray([oracle[names[i]]["best_return"] for i in idx])
        scored = jnp.asarray([bool(oracle[names[i]]["goal"]) for i in idx])
        part = jax.tree.map(lambda x, idx=idx: x[idx], outs)
        m = {k: float(v) for k, v in goal_eval.group_metrics(part, scored, params.y_max).items()}
        m["optimality"] = float(np.mean(np.asarray(part["ret"]))) / float(np.mean(best))
        m["per_pair_min"] = float(np.min(np.asarray(part["ret"]) / best))
        m["path"] = path_rate(part, bank)
        rows[skill] = m
    return rows


def _oracle_rows(names, oracle, params) -> dict:
    rows = {}
    for skill in SKILLS:
        es = [oracle[n] for n in names if n.endswith("/" + skill)]
        dy = [abs(e["cross_y"] - e["target"][0]) if e["cross_y"] is not None else 2 * float(
            params.y_max) for e in es if e["goal"]]
        on_path = [e["first_wall"] == SKILL_BANK[SKILLS.index(skill)] for e in es if e["strike"]]
        rows[skill] = {"return": float(np.mean([e["best_return"] for e in es])),
                       "success": float(np.mean([e["skill_goal"] for e in es])),
                       "dy": float(np.median(dy)) if dy else float("nan"), "optimality": 1.0,
                       "path": float(np.mean(on_path)) if on_path else float("nan")}
    return rows


CHOOSER_LAYOUTS = 64  # the first evaluation layouts, whose striking-env oracle is shipped


def _choice_rows(pol, params, xy, value: str) -> dict:
    """One chooser's episodes from each layout of xy [N, 2]: its goal picked from the layout's
    first observation (`choose_skill(pol, obs, value=value)`), then played, scored by the
    striking env's reward (direct at y_g = 0, any path) and by its own goal's."""
    from gdqn_jax.env.rollout import record_plan
    from gdqn_jax.env.state import observation, state_at
    from gdqn_jax.policy import choose_skill, play

    choose = jax.jit(lambda obs: choose_skill(pol, obs, value=value))
    rets, own, scored, skills = [], [], [], []
    for p in np.asarray(xy):
        g = np.asarray(choose(observation(state_at(params, p))))
        ep = play(pol, p, goal=g)
        plain = record_plan(params, p, ep.episode.actions)
        rets.append(plain.ret)
        own.append(ep.ret)
        scored.append(plain.goal)
        skills.append(SKILLS[SKILL_BANK.index(float(g[1]))])
    return {"return": float(np.mean(rets)), "own_goal_return": float(np.mean(own)),
            "goal_rate": float(np.mean(scored)), "skills": {k: skills.count(k) for k in SKILLS},
            "per_layout": [float(r) for r in rets]}


def _chooser_table(pol, direct, params) -> dict:
    """On the first CHOOSER_LAYOUTS evaluation layouts, scored by the striking env's reward:
    the striking env's oracle, its aimed teacher alone (the direct-only striker's teacher), the
    direct-only striker (`direct`, where given), and the skills striker's choosers: the value
    head's (the default, no simulator), the rollout chooser's and the Q-values'."""
    from gdqn_jax.env.strike import StrikeEnv
    from gdqn_jax.oracle.results import entries, eval_layouts, shipped_oracle
    from gdqn_jax.policy import guarded_policy, play

    layouts = eval_layouts(params, CHOOSER_LAYOUTS)
    xy = jnp.asarray(list(layouts.values()), jnp.float32)
    planned = entries(shipped_oracle(pol.preset, "eval"))
    best = [planned[name] for name in layouts]  # the same layouts, by name
    rows = {"oracle": {"return": float(np.mean([e["best_return"] for e in best])),
                       "goal_rate": float(np.mean([e["goal"] for e in best]))}}
    teacher = rollouts(StrikeEnv(pol.preset), params, aimed_teacher(params), xy)
    rows["teacher"] = {"return": float(np.mean(np.asarray(teacher.ret))),
                       "goal_rate": float(np.mean(np.asarray(teacher.goal)))}
    if direct is not None:
        for key, who in (("direct", direct), ("direct_guarded", guarded_policy(direct))):
            plays = [play(who, p) for p in np.asarray(xy)]
            rows[key] = {"return": float(np.mean([q.ret for q in plays])),
                         "goal_rate": float(np.mean([q.goal for q in plays])),
                         "run": str(direct.folder), "seed": direct.seed}
    for value in ("fitted", "rollout", "q"):
        if value == "fitted" and pol.skill_values is None:
            continue
        rows[value] = _choice_rows(pol, params, xy, value)
    return rows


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


CHOOSER_NAMES = {"oracle": "oracle (the striking env's, open loop)",
                 "teacher": "aimed teacher alone (the direct-only striker's teacher)",
                 "direct": "direct-only striker (`make train`)",
                 "direct_guarded": "direct-only striker, guarded (`guarded_policy`)",
                 "fitted": "chooser: the value head (default, no simulator)",
                 "rollout": "chooser: rollout (simulates every goal)",
                 "q": "chooser: max_a Q"}


def _skill_rows(r: dict) -> list[list[str]]:
    return [[skill, who, f"{m['optimality']:.3f} ({m['return']:.1f})", f"{m['success']:.2f}",
             f"{m['path']:.2f}", f"{m['dy']:.2f}"]
            for skill in SKILLS for who in ("striker", "teacher", "oracle")
            for m in (r[who][skill],)]


def _chooser_lines(c: dict) -> list[list[str]]:
    direct = c.get("direct", {}).get("return")
    body = []
    for key, name in CHOOSER_NAMES.items():
        if key not in c:
            continue
        m = c[key]
        vs = f"{m['return'] / direct:.3f}" if direct else ""
        skills = ", ".join(f"{k} {v}" for k, v in m["skills"].items()) if "skills" in m else ""
        body.append([name, f"{m['return']:.1f}", vs, f"{m['goal_rate']:.2f}", skills])
    return body


def _report_markdown(r: dict) -> str:
    lines = [f"Goal-conditioned striker `{r['run']}` (seed {r['seed']}, {r['env_steps']:,} env "
             f"steps) on the {r['split']} pairs, {goal_eval.NUM_PER_SKILL} per skill, against "
             f"the per-goal oracle of the `{r['goal_reward']}` reward "
             f"(`paper_{goal_eval.goal_layouts(r['split'], r['goal_reward'])}.json`).", ""]
    lines.append(markdown(["skill", "who", "return / oracle", "skill goals", "on the path",
                           "median abs(y* - y_g)"], _skill_rows(r)))
    lines += ["", f"The choosers on the first {CHOOSER_LAYOUTS} evaluation layouts, scored by "
              "the striking env's reward (direct at y_g = 0, any path):", "",
              markdown(["row", "return", "/ direct-only", "goals", "skills chosen"],
                       _chooser_lines(r["chooser"]))]
    return "\n".join(lines)


@subcommand("report", "per skill: the striker, its teacher alone and the oracle; the choosers "
                      "against a direct-only striker", _report_args)
def cmd_report(args) -> int:
    """Per skill (the shipped goal oracle's pairs of the split, under the run's reward setting):
    the striker, the skill teacher alone (goal bonus 100) and the oracle. Then on the first 64
    evaluation layouts, scored by the striking env's reward: its oracle, its aimed teacher, the
    direct-only striker (--direct) and the choosers (`choose_skill`: the run's value head, which
    `gdqn-jax skill-values RUN` fits, the rollout chooser and the Q-values), each picking one
    goal per layout from its first observation. Writes report.md, report.json, crossings.png
    and bank_plus.gif under --out."""
    from gdqn_jax.oracle.results import entries, goal_pairs

    pol = gdqn_jax.load_policy(args.run, seed=args.seed)
    if not hasattr(pol.env_params, "goals"):
        raise SystemExit(f"{args.run}: not a goal run (TrainConfig.goals)")
    if pol.env_overrides:
        raise SystemExit("the shipped goal oracle holds for the unmodified preset only")
    if pol.skill_values is None:
        raise SystemExit(f"{args.run}: no value head for the chooser; fit it first with "
                         f"`gdqn-jax skill-values {args.run}`")
    direct = gdqn_jax.load_policy(args.direct) if args.direct else None
    if direct is not None and hasattr(direct.env_params, "goals"):
        raise SystemExit(f"--direct {args.direct}: a goal run, not a direct-only striker")
    params = pol.env_params.env
    reward = pol.config.task.goal_reward
    code = reward_code(reward)
    oracle = entries(goal_eval.shipped_goal_oracle(pol.preset, args.split, reward))
    layouts, goals = goal_pairs(params, args.split, goal_eval.NUM_PER_SKILL)
    names = list(layouts)
    xy = jnp.asarray([layouts[n] for n in names], jnp.float32)
    goal = jnp.asarray([goals[n] for n in names], jnp.float32)
    striker = outcomes(params, pol.act, xy, goal, code)
    teacher = outcomes(params, skill_teacher(params, reward=code), xy, goal, code)
    report = {"run": str(args.run), "split": args.split, "seed": pol.seed,
              "env_steps": pol.env_steps, "goal_reward": reward,
              "striker": _skill_table(names, striker, oracle, params),
              "teacher": _skill_table(names, teacher, oracle, params),
              "oracle": _oracle_rows(names, oracle, params),
              "chooser": _chooser_table(pol, direct, params)}
    out = Path(args.out or Path(args.run) / "report")
    out.mkdir(parents=True, exist_ok=True)
    _crossings_figure(names, goal, striker, teacher, out / "crossings.png")
    _bank_gif(pol, names, xy, goal, striker, out / "bank_plus.gif")
    (out / "report.json").write_text(json.dumps(report, indent=1) + "\n")
    (out / "report.md").write_text(_report_markdown(report) + "\n")
    print(_report_markdown(report))
    return 0


def _table_args(p):
    p.add_argument("reports", nargs="+", help="report.json files (`report`)")


def _chooser_meets(c: dict, base: dict | None) -> bool:
    """The value-head chooser's target against a direct-only row: >= CHOOSER x its return and
    at least its goals."""
    fitted = c.get("fitted")
    return bool(base and fitted and fitted["return"] >= CHOOSER * base["return"]
                and fitted["goal_rate"] >= base["goal_rate"])


@subcommand("table", "the seeds' table, from each seed's report.json", _table_args)
def cmd_table(args) -> int:
    """Per skill: return over the per-goal oracle's, goals scored with the goal's skill, the
    strikes on the skill's path, the median |y* - y_g|; the skill teacher alone and the oracle
    as rows; per seed how many skills meet the targets (>= 0.90 of the ruler, a median miss <=
    0.5, >= 95% of the strikes on the path). Then per seed the choosers against the direct-only
    striker (the target: the default chooser >= 1.01 x its return, and at least its goals)."""
    reports = [json.loads(Path(p).read_text()) for p in args.reports]

    def cells(rows):
        return [f"{rows[s]['optimality']:.3f} / {rows[s]['success']:.2f} / "
                f"{rows[s]['path']:.2f} / {rows[s]['dy']:.2f}" for s in SKILLS]

    def meets(rows):
        ok = [rows[s]["optimality"] >= RATIO and rows[s]["dy"] <= MISS
              and rows[s]["path"] >= PATH for s in SKILLS]
        return f"{sum(ok)} of {len(ok)} skills"

    t = reports[0]
    body = [["skill teacher alone", *cells(t["teacher"]), meets(t["teacher"])],
            ["oracle", *cells(t["oracle"]), ""]]
    body += [[f"seed {r['seed']} ({r['env_steps'] / 1e6:.2f}M)", *cells(r["striker"]),
              meets(r["striker"])] for r in reports]
    lines = [f"The {t['split']} pairs (64 per skill), the `{t['goal_reward']}` reward's oracle.",
             "", markdown(["row", *(f"{s}: ratio / goals / path / miss" for s in SKILLS),
                           "targets"], body)]
    c0 = t["chooser"]
    lines += ["", f"The choosers on the first {CHOOSER_LAYOUTS} evaluation layouts, scored by "
              f"the striking env's reward: the oracle {c0['oracle']['return']:.1f} (goals "
              f"{c0['oracle']['goal_rate']:.2f}), the aimed teacher alone "
              f"{c0['teacher']['return']:.1f} ({c0['teacher']['goal_rate']:.2f}).", ""]
    body, met, met_g = [], 0, 0
    for r in reports:
        c = r["chooser"]
        d, dg = c.get("direct"), c.get("direct_guarded")
        row = [str(r["seed"]), f"{d['return']:.1f} ({d['goal_rate']:.2f})" if d else "",
               f"{dg['return']:.1f} ({dg['goal_rate']:.2f})" if dg else ""]
        for key in ("fitted", "rollout", "q"):
            m = c.get(key)
            row.append("" if m is None else f"{m['return']:.1f} ({m['goal_rate']:.2f})"
                       + (f", {m['return'] / d['return']:.3f}" if d else ""))
        ok, ok_g = _chooser_meets(c, d), _chooser_meets(c, dg)
        met, met_g = met + ok, met_g + ok_g
        body.append(row + ["yes" if ok else "no", "" if dg is None else "yes" if ok_g else "no"])
    lines.append(markdown(["seed", "direct-only (goals)", "direct-only guarded (goals)",
                           "value-head chooser (goals), / direct", "rollout chooser",
                           "Q chooser", "target met", "against the guarded"], body))
    lines += ["", f"The chooser's target met on {met} of {len(reports)} seeds against the "
              f"direct-only striker; on {met_g} against it guarded."]
    print("\n".join(lines))
    return 0


# ==============================================================================================
# the direct skill's rulers and teachers


def _precision_args(p):
    p.add_argument("--split", choices=goal_eval.GOAL_SPLITS, default="validation")
    p.add_argument("--precision", default="0,20,60")
    p.add_argument("--per-pair", action="store_true",
                   help="also each precision's per-pair return over the oracle's: its "
                        "quantiles and its correlation with the puck's |y| and x")


@subcommand("precision", "the skill teacher's precision term against the direct skill's ruler",
            _precision_args)
def cmd_precision(args) -> int:
    """For each precision (`aimed.SKILL_PRECISION`), the skill teacher (goal bonus 100) flies
    the direct pairs of the shipped goal oracle under the skill's reward (no accuracy term
    after a side wall): the mean return over the oracle's (the best straight strike), the rate
    of goals scored straight, and the median |y* - y_g| over the pairs the oracle scores
    straight."""
    params = make_params("paper")
    data = [e for e in goal_eval.shipped_goal_oracle("paper", args.split)["layouts"]
            if e["skill"] == "direct"]
    xy = jnp.asarray([e["puck_xy"] for e in data], jnp.float32)
    goal = jnp.asarray([e["target"] for e in data], jnp.float32)
    best = float(np.mean([e["best_return"] for e in data]))
    straight = np.asarray([e["skill_goal"] for e in data])
    print(f"{len(data)} direct pairs; the oracle's mean return {best:.1f}, "
          f"scored straight on {straight.mean():.2f}")
    body = []
    for precision in (float(p) for p in args.precision.split(",")):
        out = outcomes(params, skill_teacher(params, precision_aim(params, precision)), xy, goal)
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


def _any_path_aim(params, precision, reward=ANY_PATH):
    """The best of the three strike modes' refined aims (as `aimed.aim(search="modes")`), each
    angle scored with the precision term (as `aimed.skill_aim`) under the reward setting."""
    def aim(puck, goal):
        gp = with_goal(params, goal, reward)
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
    """Under the paper's any-path reward (goal_reward=any), on the direct pairs of its per-goal
    oracle (`paper_goals_any_SPLIT.json`): the skill teacher restricted to the straight path
    (`aimed.skill_aim`, the skills recipe's) against one free to bank (the best of the three
    strike modes, each refined, under the same precision term). That reward pays a direct
    target's accuracy term whatever the puck's path; a goal scored *with the direct skill*
    touches no side wall before the line (`goals.skill_success`). Why the skill's reward is
    the default."""
    params = make_params("paper")
    data = [e for e in goal_eval.shipped_goal_oracle("paper", args.split, "any")["layouts"]
            if e["skill"] == "direct"]
    xy = jnp.asarray([e["puck_xy"] for e in data], jnp.float32)
    goal = jnp.asarray([e["target"] for e in data], jnp.float32)
    best = float(np.mean([e["best_return"] for e in data]))
    scored = np.asarray([e["goal"] for e in data])
    print(f"{len(data)} direct pairs ({args.split}); the oracle's mean return {best:.1f}")
    body = []
    for any_path in (False, True):
        for precision in (float(p) for p in args.precision.split(",")):
            aim = (_any_path_aim if any_path else precision_aim)(params, precision, ANY_PATH)
            out = outcomes(params, skill_teacher(params, aim, ANY_PATH), xy, goal, ANY_PATH)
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
