"""The reference lines of a run's figure: the oracle's best returns and the teacher alone.

The teacher's line is the teacher of the run's config (`TrainConfig.teacher`) playing every
episode greedily on the run's own evaluation episodes (a task that draws: its moving pucks and
worlds, `evaluate.episode_starts`), through the evaluation's rollout, so it is the same
measurement as the learner's curves. The aimed teacher's aim (a function of the puck's place
alone) is searched once per episode rather than at every step, as the trainer carries it. The
privileged teacher plays on the true state (`rollout(on_state=True)`). The scores are computed
once per process for each (preset, env overrides, evaluation set, teacher): a compile of one
rollout program, a few seconds, paid when the figure is drawn.

The oracle guide (teacher="oracle") replays the oracle's plans of the fixed layouts: its line is
the oracle's own there (drawn once, named for both), and it has none on the random layouts.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from gdqn_jax.agents.gdqn import Guide, make_guide
from gdqn_jax.env.params import FIXED_NAMES
from gdqn_jax.env.rollout import rollout
from gdqn_jax.env.state import state_at, state_from_obs
from gdqn_jax.env.strike import StrikeEnv
from gdqn_jax.evaluate import episode_starts
from gdqn_jax.teachers import aimed, skill_teacher_action, teacher_action
from gdqn_jax.teachers.aimed import AIM_MARGIN


def teacher_label(config) -> str:
    """The teacher's name in a legend: paper, aimed (with its goal bonus), oracle."""
    if config.guidance.teacher == "aimed" and config.guidance.aim_goal_bonus:
        modes = ", per-mode aim" if config.guidance.aim_search == "modes" else ""
        if float(config.guidance.aim_margin) != AIM_MARGIN:
            modes += f", margin {float(config.guidance.aim_margin):g} rad"
        return f"aimed teacher (goal bonus {config.guidance.aim_goal_bonus:g}{modes})"
    return f"{config.guidance.teacher} teacher"


def teacher_scores(config, env, env_params, eval_set) -> dict[str, float]:
    """{metrics column: score} of the config's teacher alone on `eval_set`: the mean return and
    goal rate on the random layouts (and the validation layouts, where the set has them) and
    the return on each fixed one ({} for the oracle guide, whose line is the oracle's)."""
    if config.guidance.teacher == "oracle":
        return {}
    key = (config.preset, tuple(tuple(kv) for kv in config.env_overrides),
           config.evaluation.num_eval_layouts, config.evaluation.eval_seed,
           config.evaluation.num_validation_layouts, config.guidance.teacher,
           float(config.guidance.aim_goal_bonus), config.guidance.aim_search,
           float(config.guidance.aim_margin),
           bool(config.task.goals))
    if key not in _CACHE:  # the env and the evaluation set are the key's
        _CACHE[key] = _rollout_scores(config, env, env_params, eval_set)
    return dict(_CACHE[key])


_CACHE: dict[tuple, dict[str, float]] = {}


def _rollout_scores(config, env, env_params, eval_set) -> dict[str, float]:
    """The guide the trainer builds for `config` (`gdqn.make_guide`), played alone."""
    if config.task.goals:  # a goal run's teacher at the striking env's goal: direct at the centre
        env, env_params = StrikeEnv(config.preset), env_params.env
        bonus = float(config.guidance.aim_goal_bonus)
        guide = Guide(lambda state, plan, aim=None: skill_teacher_action(
            state, env_params, bonus, aim) if config.guidance.teacher == "aimed"
            else teacher_action(state, env_params), None)
        search = lambda xy: aimed.skill_aim(xy, env_params, bonus)
    else:
        guide = make_guide(config, env, env_params)
        search = lambda xy: aimed.aim(xy, env_params, config.guidance.aim_goal_bonus,
                                      config.guidance.aim_search,
                                      float(config.guidance.aim_margin))
    max_steps = int(env_params.max_steps_in_episode)
    val = eval_set.validation_layouts
    layouts = jnp.concatenate([eval_set.random_layouts, eval_set.fixed_layouts]
                              + ([] if val is None else [val]))

    # A task that draws plays its own episodes (the trainer's evaluation's); the stationary task
    # its layouts.
    starts = episode_starts(eval_set, env_params)
    if starts is None:
        starts = jax.vmap(lambda xy: state_at(env_params, xy))(layouts)
    drawn = starts.world is not None

    def one(start):
        aim = search(start.puck_pos) if config.guidance.teacher == "aimed" else None
        # the privileged teacher plays on the true state; the others on what the learner sees
        on_state = config.guidance.teacher == "privileged"
        act = (lambda s: guide.action(s, None, aim)) if on_state else (
            lambda obs: guide.action(state_from_obs(obs), None, aim))
        episode = dict(puck_vel=start.puck_vel, world=start.world) if drawn else {}
        return rollout(env, env_params, start.puck_pos, act, max_steps, on_state=on_state,
                       **episode)

    roll = jax.device_get(jax.jit(jax.vmap(one))(starts))
    n = eval_set.random_layouts.shape[0]
    ret, goal = np.asarray(roll.ret), np.asarray(roll.goal, np.float32)
    out = {"eval_random_return": float(np.mean(ret[:n])),
           "eval_random_goal_rate": float(np.mean(goal[:n]))}
    for i, name in enumerate(FIXED_NAMES):
        out[f"eval_{name}_return"] = float(ret[n + i])
        out[f"eval_{name}_goal"] = float(goal[n + i])
    if val is not None:  # the validation layouts, after the fixed ones
        f = n + len(FIXED_NAMES)
        out["eval_validation_return"] = float(np.mean(ret[f:]))
        out["eval_validation_goal_rate"] = float(np.mean(goal[f:]))
    return out


def oracle_lines(spec) -> dict[str, tuple[float, str]]:
    """{panel column: (score, legend label)} of the oracle: its best return on each fixed layout,
    and on the random panel the mean of its best returns on the first K evaluation layouts (the
    ones the shipped random-layout oracle planned), and on the validation panel the same over
    the run's validation layouts."""
    lines = {f"eval_{n}_return": (float(v), "oracle") for n, v in (spec.oracle or {}).items()}
    if spec.oracle_validation:
        count = int(spec.oracle_validation["count"])
        lines["eval_validation_return"] = (float(spec.oracle_validation["best_return"]),
                                           f"oracle (its first {count} layouts)")
    if spec.oracle_random:
        count = int(spec.oracle_random["count"])
        lines["eval_random_return"] = (float(spec.oracle_random["best_return"]),
                                       f"oracle (its first {count} layouts)")
    return lines


def reference_lines(spec, program) -> tuple[dict, dict]:
    """(oracle lines, teacher lines) for plot_curves, each {panel column: (score, label)}: the
    teacher's from the run's own env and evaluation set (`program`, as runner.build gives it)."""
    config = spec.config
    oracle = oracle_lines(spec)
    # the guide replays the oracle's plans: one line for both
    if config.guidance.teacher == "oracle":
        return {k: (v, lab if k in ("eval_random_return", "eval_validation_return")
                    else f"{lab}, the oracle teacher alone")
                for k, (v, lab) in oracle.items()}, {}
    scores = teacher_scores(config, program["env"], program["env_params"], program["eval_set"])
    label = f"{teacher_label(config)} alone"
    return oracle, {k: (v, label) for k, v in scores.items() if k.endswith("_return")}
