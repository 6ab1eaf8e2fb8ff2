"""The seeds' table of the goal-conditioned striker, from each seed's report.json
(experiments/skills_report.py), with the skill teacher alone and the oracle as rows:

    python experiments/skills_table.py runs/skills-seeds/seed-*/report/report.json

Per skill: return over the per-goal oracle's, goals scored with the goal's skill, the median
|y* - y_g| over the pairs the oracle scores a goal on; and per seed whether it meets the
targets (>= 0.90 of the oracle and a median miss <= 0.5, every skill).
"""

from __future__ import annotations

import json
import sys

from gdqn_jax.env.goals import SKILLS

RATIO, MISS = 0.90, 0.5


def main(paths) -> int:
    reports = [json.loads(open(p).read()) for p in paths]
    if not reports:
        raise SystemExit("give one or more report.json files")
    split = reports[0]["split"]
    head = "| row | " + " | ".join(f"{s}: ratio / goals / miss" for s in SKILLS) + " | targets |"
    lines = [f"The {split} pairs (64 per skill).", "", head,
             "|---|" + "---|" * (len(SKILLS) + 1)]

    def cells(rows):
        return " | ".join(f"{rows[s]['optimality']:.3f} / {rows[s]['success']:.2f} / "
                          f"{rows[s]['dy']:.2f}" for s in SKILLS)

    def meets(rows):
        ok = [rows[s]["optimality"] >= RATIO and rows[s]["dy"] <= MISS for s in SKILLS]
        return f"{sum(ok)} of {len(ok)} skills"

    t = reports[0]
    lines.append(f"| skill teacher alone | {cells(t['teacher'])} | {meets(t['teacher'])} |")
    lines.append(f"| oracle | {cells(t['oracle'])} | |")
    for r in reports:
        lines.append(f"| seed {r['seed']} ({r['env_steps'] / 1e6:.2f}M) | {cells(r['striker'])} "
                     f"| {meets(r['striker'])} |")
    if all("straight" in r for r in reports):
        lines += ["", "The direct skill against the straight-shot oracle (no side wall before the "
                  f"line; {reports[0]['straight']['oracle']['count']} pairs): the skill teacher "
                  f"{reports[0]['straight']['teacher']['optimality']:.3f}, the seeds "
                  + ", ".join(f"{r['straight']['striker']['optimality']:.3f}" for r in reports)
                  + "."]
    lines += ["", "| seed | chooser return (own goals) | chooser goals | skills chosen | "
              "direct-only return | direct-only goals |", "|---|---|---|---|---|---|"]
    for r in reports:
        c = r["chooser"]
        own = c["chooser_own_goal_return"]
        lines.append(f"| {r['seed']} | {c['chooser_return']:.1f} ({own:.1f})"
                     f" | {c['chooser_goal_rate']:.2f} | {c['chooser_skills']} | "
                     f"{c.get('direct_return', float('nan')):.1f} | "
                     f"{c.get('direct_goal_rate', float('nan')):.2f} |")
    for key, name in (("chooser_rollout", "rollout"), ("chooser_fitted", "fitted")):
        if all(key in r for r in reports):
            lines += ["", f"| seed | {name} chooser return | goals | skills chosen |",
                      "|---|---|---|---|"]
            for r in reports:
                c = r[key]
                lines.append(f"| {r['seed']} | {c['chooser_return']:.1f} | "
                             f"{c['chooser_goal_rate']:.2f} | {c['chooser_skills']} |")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
