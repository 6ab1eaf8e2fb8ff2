"""gdqn_jax: Guided DQN for robotic air-hockey striking (Taitler and Shimkin), in JAX.

    env, params = gdqn_jax.make("AirHockeyStrike-v0", preset="paper", restitution=0.9)
"""

from __future__ import annotations

import importlib.abc
import importlib.util
import sys
from typing import Any

from gdqn_jax.env import (
    EnvParams,
    EnvState,
    StrikeEnv,
    fixed_layouts,
    make_params,
    step_autoreset,
)
from gdqn_jax.env import goals as goals_lib
from gdqn_jax.env.tasks import TASKS, is_stationary, task_of_id, task_params

__version__ = "0.1.0"

# The striking tasks (gdqn_jax.env.tasks: stationary, moving puck, randomized world) and the
# goal-conditioned task.
ENV_NAMES = ("AirHockeyStrike-v0", "AirHockeyStrikeMoving-v0", "AirHockeyStrikeRandomized-v0",
             "AirHockeyGoal-v0")


def make(name: str = "AirHockeyStrike-v0", preset: str = "paper", goals: Any = None,
         goal_reward: str | None = None, **overrides: Any):
    """The pure-functional env and its validated params. ValueError on a bad name or value.

    The AirHockeyStrike ids are the named tasks of gdqn_jax.env.tasks (`overrides` apply on top
    of the task's draws).
    "AirHockeyGoal-v0" is the goal-conditioned task (gdqn_jax.env.goals): its params are
    GoalParams, and `goals` its goal distribution (a `parse_goals` spelling such as "uniform"
    or "skill:bank_plus", or a GoalDistribution; default "fixed", direct at the centre), and
    `goal_reward` what a goal's accuracy pays for (goals.GOAL_REWARDS; default "skill", only the
    goal's path; "any" is the paper's)."""
    bare = name.removeprefix("gdqn_jax/")
    if bare not in ENV_NAMES:
        raise ValueError(f"unknown env {name!r}; available: {list(ENV_NAMES)}")
    if bare == "AirHockeyGoal-v0":
        params = make_params(preset, **overrides)
        dist = goals_lib.parse_goals("fixed" if goals is None else goals, params) if (
            goals is None or isinstance(goals, str)) else goals_lib.validate_goals(goals, params)
        return goals_lib.GoalStrikeEnv(preset), goals_lib.goal_params(
            params, dist, "skill" if goal_reward is None else goal_reward)
    if goals is not None or goal_reward is not None:
        raise ValueError(f"goals= and goal_reward= are for AirHockeyGoal-v0; {name!r} has one "
                         f"fixed goal (EnvParams.target_y and bank)")
    task = task_of_id(bare)
    params = task_params(task, preset, **overrides)
    return StrikeEnv(preset, task, draws=not is_stationary(params)), params


def as_gymnax(env):
    """The gymnax-compatible view (auto-resetting step, gymnax-like spaces) of a StrikeEnv or
    a GoalStrikeEnv."""
    from gdqn_jax.wrappers.gymnax_view import GoalGymnaxView, GymnaxView

    return GoalGymnaxView(env) if isinstance(env, goals_lib.GoalStrikeEnv) else GymnaxView(env)


def load_policy(run_dir, seed: int | None = None, point: int | None = None,
                with_values: bool = True):
    """The greedy policy of one seed (and sweep point) of a run folder: a `gdqn_jax.policy.Policy`
    with the network `params`, a pure jittable `act(obs) -> action` and `q(obs)` (DDPG runs:
    the continuous actor and Q(s, mu(s))), and a goal run's value head where one was fitted
    (`skill_values`; not read when `with_values` is false). RunFolderError (a ValueError) for a
    folder that is not a run, ValueError for a seed or point the run does not hold."""
    from gdqn_jax.policy import load_policy as load

    return load(run_dir, seed=seed, point=point, with_values=with_values)


def register_envs() -> None:
    """Register the Gymnasium ids (ENV_NAMES, under the gdqn_jax/ namespace); idempotent."""
    from gdqn_jax.wrappers import registration

    registration.register_envs()


class _RegisterWithGymnasium(importlib.abc.MetaPathFinder):
    """Registers the Gymnasium ids once Gymnasium itself is imported, so that importing the
    package (or its env core) does not import Gymnasium: a finder that hands back Gymnasium's
    own spec, its loader wrapped to register after the module runs."""

    def find_spec(self, name, path=None, target=None):
        if name != "gymnasium":
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(name)
        if spec is not None and spec.loader is not None:
            spec.loader = _RegisteringLoader(spec.loader)
        return spec


class _RegisteringLoader(importlib.abc.Loader):
    def __init__(self, loader):
        self._loader = loader

    def create_module(self, spec):
        return self._loader.create_module(spec)

    def exec_module(self, module):
        self._loader.exec_module(module)
        register_envs()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._loader, name)


if "gymnasium" in sys.modules:
    register_envs()
elif not any(isinstance(f, _RegisterWithGymnasium) for f in sys.meta_path):
    sys.meta_path.insert(0, _RegisterWithGymnasium())

__all__ = [
    "ENV_NAMES",
    "TASKS",
    "task_params",
    "EnvParams",
    "EnvState",
    "StrikeEnv",
    "as_gymnax",
    "fixed_layouts",
    "load_policy",
    "make",
    "make_params",
    "register_envs",
    "step_autoreset",
]
