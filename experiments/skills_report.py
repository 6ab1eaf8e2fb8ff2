"""The goal-conditioned striker's report: per skill on a goal set, the striker, its teacher
alone and the oracle; the chooser against a direct-only striker; the crossings figure and a GIF
of a bank shot.

    python experiments/skills_report.py runs/skills [--direct runs/train] [--split eval]
        [--out results/skills]

Per skill (the shipped goal oracle's pairs of the split): the mean return over the per-goal
oracle's mean, the rate of goals scored with the goal's skill, and the median |y* - y_g| over
the pairs the oracle scores a goal on; the skill teacher alone (goal bonus 100) on the same
pairs. The chooser (`policy.choose_skill`, 15 candidate goals) picks one goal per layout from
its first observation and plays it; its episodes are scored by the striking env's own reward
(direct at the centre, which pays the accuracy term of a crossing near y = 0 whatever the
path), beside a direct-only striker's (--direct: a run of the striking env), on the first 64
random evaluation layouts. Writes report.md, report.json, crossings.png and bank_plus.gif
under --out.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import gdqn_jax
from gdqn_jax import goal_eval
from gdqn_jax.env.goals import SKILLS, with_goal
from gdqn_jax.env.rollout import record_plan
from gdqn_jax.env.state import observation, state_at, state_from_obs
from gdqn_jax.oracle.results import entries, eval_layouts, goal_pairs
from gdqn_jax.policy import choose_skill, play
from gdqn_jax.skill_values import fit_skill_values
from gdqn_jax.teachers import skill_teacher_action

BONUS = 100.0


def pairs(params, split: str):
    layouts, goals = goal_pairs(params, split, goal_eval.NUM_PER_SKILL)
    names = list(layouts)
    xy = jnp.asarray([layouts[n] for n in names], jnp.float32)
    goal = jnp.asarray([goals[n] for n in names], jnp.float32)
    return names, xy, goal


def teacher_policy(params):
    return lambda obs: skill_teacher_action(state_from_obs(obs[:8]), with_goal(params, obs[8:]),
                                            BONUS)


def table(names, outcomes, oracle, params) -> dict:
    rows = {}
    for skill in SKILLS:
        idx = np.asarray([i for i, n in enumerate(names) if n.endswith("/" + skill)])
        best = np.asarray([oracle[names[i]]["best_return"] for i in idx])
        scored = jnp.asarray([bool(oracle[names[i]]["goal"]) for i in idx])
        part = jax.tree.map(lambda x, idx=idx: x[idx], outcomes)
        m = {k: float(v) for k, v in goal_eval.group_metrics(part, scored, params.y_max).items()}
        m["optimality"] = float(np.mean(np.asarray(part["ret"]))) / float(np.mean(best))
        m["per_pair_min"] = float(np.min(np.asarray(part["ret"]) / best))
        rows[skill] = m
    return rows


def oracle_rows(names, oracle, params) -> dict:
    rows = {}
    for skill in SKILLS:
        es = [oracle[n] for n in names if n.endswith("/" + skill)]
        dy = [abs(e["cross_y"] - e["target"][0]) if e["cross_y"] is not None else 2 * float(
            params.y_max) for e in es if e["goal"]]
        rows[skill] = {"return": float(np.mean([e["best_return"] for e in es])),
                       "success": float(np.mean([e["skill_goal"] for e in es])),
                       "dy": float(np.median(dy)) if dy else float("nan"), "optimality": 1.0}
    return rows


def straight_rows(pol, params, path) -> dict:
    """The direct skill against the straight-shot oracle: the striker's and the skill teacher's
    episodes on its pairs, scored by the straight reward (no accuracy term after a side wall)."""
    data = json.loads(Path(path).read_text())["layouts"]
    xy = jnp.asarray([e["puck_xy"] for e in data], jnp.float32)
    scored = jnp.asarray([e["target"] for e in data], jnp.float32)
    goal = scored.at[:, 1].set(0.0)  # what the policies are asked: the direct skill
    best = float(np.mean([e["best_return"] for e in data]))
    rows = {}
    for who, policy in (("striker", pol.act), ("teacher", teacher_policy(params))):
        out = jax.jit(lambda a, b, c, policy=policy: goal_eval.pair_outcomes(
            params, policy, a, b, c))(xy, goal, scored)
        rows[who] = {"return": float(np.mean(np.asarray(out["ret"]))),
                     "optimality": float(np.mean(np.asarray(out["ret"]))) / best}
    rows["oracle"] = {"return": best, "optimality": 1.0,
                      "skill_goal": float(np.mean([e["skill_goal"] for e in data])),
                      "count": len(data)}
    return rows


def chooser_rows(pol, direct, params, n: int = 64, value: str = "q", values=None) -> dict:
    """The chooser's and the direct-only striker's episodes on the first n evaluation layouts,
    scored by the striking env's reward (and the chooser's under its own goal's)."""
    layouts = list(eval_layouts(params, n).values())
    choose = jax.jit(lambda obs: choose_skill(pol, obs, value=value, values=values))
    out = {"chooser": [], "chooser_own_goal": [], "chooser_goals": [], "skills": []}
    for xy in layouts:
        obs = observation(state_at(params, xy))
        g = np.asarray(choose(obs))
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


def crossings_figure(names, goal, outcomes, teacher, path: Path) -> None:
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
        ok = np.asarray(outcomes["success"])[idx]
        y = np.asarray(outcomes["cross_y"])[idx]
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run")
    ap.add_argument("--direct", default=None, help="a run of the striking env (direct only)")
    ap.add_argument("--split", choices=goal_eval.GOAL_SPLITS, default="eval")
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--straight", default=None,
                    help="the straight-shot oracle of the direct pairs "
                         "(experiments/straight_oracle.py): the direct skill's second ruler")
    ap.add_argument("--out", default=None, help="default: RUN/report")
    ap.add_argument("--values-key", type=int, default=0,
                    help="the key of the fitted chooser's spawn-box pucks (skill_values)")
    args = ap.parse_args(argv)
    out = Path(args.out or Path(args.run) / "report")
    out.mkdir(parents=True, exist_ok=True)
    pol = gdqn_jax.load_policy(args.run, seed=args.seed)
    if not hasattr(pol.env_params, "goals"):
        raise SystemExit(f"{args.run}: not a goal run (TrainConfig.goals)")
    params = pol.env_params.env
    if pol.env_overrides:
        raise SystemExit("the shipped goal oracle holds for the unmodified preset only")
    oracle = entries(goal_eval.shipped_goal_oracle(pol.preset, args.split))
    names, xy, goal = pairs(params, args.split)
    striker = jax.jit(lambda a, b: goal_eval.pair_outcomes(params, pol.act, a, b))(xy, goal)
    teacher = jax.jit(lambda a, b: goal_eval.pair_outcomes(params, teacher_policy(params), a,
                                                           b))(xy, goal)
    report = {"run": str(args.run), "split": args.split, "seed": pol.seed,
              "env_steps": pol.env_steps,
              "striker": table(names, striker, oracle, params),
              "teacher": table(names, teacher, oracle, params),
              "oracle": oracle_rows(names, oracle, params)}
    if args.straight:
        report["straight"] = straight_rows(pol, params, args.straight)
    direct = gdqn_jax.load_policy(args.direct) if args.direct else None
    report["chooser"] = chooser_rows(pol, direct, params)
    report["chooser_rollout"] = chooser_rows(pol, direct, params, value="rollout")
    values = fit_skill_values(pol, jax.random.key(args.values_key))  # spawn-box pucks, no layouts
    report["chooser_fitted"] = chooser_rows(pol, None, params, value="fitted", values=values)
    crossings_figure(names, goal, striker, teacher, out / "crossings.png")
    _bank_gif(pol, names, xy, goal, striker, out / "bank_plus.gif")
    (out / "report.json").write_text(json.dumps(report, indent=1) + "\n")
    (out / "report.md").write_text(_markdown(report) + "\n")
    print(_markdown(report))
    return 0


def _bank_gif(pol, names, xy, goal, outcomes, path: Path) -> None:
    from gdqn_jax.wrappers.render import episode_frames, write_gif

    ok = [i for i, n in enumerate(names) if n.endswith("/bank_plus")
          and bool(outcomes["success"][i])]
    if not ok:
        return
    i = ok[0]
    g = np.asarray(goal[i])
    ep = play(pol, np.asarray(xy[i]), goal=g).episode
    params = jax.device_get(with_goal(pol.env_params.env, jnp.asarray(g)))
    write_gif(episode_frames(params, ep), path, fps=20)


def _markdown(r: dict) -> str:
    lines = [f"Goal-conditioned striker `{r['run']}` (seed {r['seed']}, {r['env_steps']:,} env "
             f"steps) on the {r['split']} pairs, {goal_eval.NUM_PER_SKILL} per skill.", "",
             "| skill | who | return / oracle | skill goals | median abs(y* - y_g) |",
             "|---|---|---|---|---|"]
    for skill in SKILLS:
        for who in ("striker", "teacher", "oracle"):
            m = r[who][skill]
            lines.append(f"| {skill} | {who} | {m['optimality']:.3f} ({m['return']:.1f}) | "
                         f"{m['success']:.2f} | {m['dy']:.2f} |")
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
    if "chooser_rollout" in r:
        c = r["chooser_rollout"]
        lines.append(f"The rollout chooser (value='rollout'): return {c['chooser_return']:.1f}, "
                     f"goals {c['chooser_goal_rate']:.2f}; skills chosen {c['chooser_skills']}.")
    if "chooser_fitted" in r:
        c = r["chooser_fitted"]
        lines.append(f"The fitted chooser (value='fitted', skill_values): return "
                     f"{c['chooser_return']:.1f}, goals {c['chooser_goal_rate']:.2f}; skills "
                     f"chosen {c['chooser_skills']}.")
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
