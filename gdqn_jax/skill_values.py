"""A value head for the skill chooser: the greedy goal run's return towards each candidate goal,
learned as a function of the puck, so that choosing a goal needs no simulator.

A DAgger-trained skills network's Q-values are its teacher-imitating logits, not returns
(docs/skills.md), so `choose_skill(value="q")` ranks goals by the policy's confidence, and
`value="rollout"` simulates the greedy episode towards every goal at decision time. Here the
simulator serves once, when the values are fitted: pucks drawn from the spawn box (never the
layout sets), the greedy episode from each puck's reset towards each candidate goal flown and
scored by the striking env's reward (`policy.skill_return`), and a small network regresses
those returns on the puck. `choose_skill(value="fitted", values=...)` then takes the goal of
the highest predicted return: the observation and two small networks at run time.

    values = fit_skill_values(policy, jax.random.key(0))
    goal = choose_skill(policy, obs, value="fitted", values=values)
"""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
from flax import struct

from gdqn_jax.agents.learned_aim import AIM_HIDDEN, adam_fit, puck_input, scaled_pucks, spawn_pucks
from gdqn_jax.env.state import state_at
from gdqn_jax.env.strike import StrikeEnv
from gdqn_jax.policy import candidate_goals, skill_return

VALUE_PUCKS = 8192  # pucks flown towards every candidate goal (2048: 3 less on validation)
VALUE_STEPS = 4000  # Adam steps of the regression (learned_aim.adam_fit's minibatches and rate)
VALUE_SCALE = 100.0  # the network's output unit, in return
FLY_BATCH = 16  # pucks per lax.map step of the flights


class SkillValueNet(nn.Module):
    """Scaled puck position [..., 2] -> the predicted return [..., G] towards each of G goals,
    in units of VALUE_SCALE."""

    num_goals: int
    hidden: Sequence[int] = AIM_HIDDEN

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for size in self.hidden:
            x = nn.relu(nn.Dense(size)(x))
        return nn.Dense(self.num_goals)(x)


@struct.dataclass
class SkillValues:
    """A fitted value head: the network's weights and the candidate goals [G, 2] it scores."""

    params: dict
    goals: jax.Array

    def returns(self, obs: jax.Array, params) -> jax.Array:
        """[..., G]: the predicted returns towards each goal from the observations' pucks
        [..., 8] (`params`: the striking env's EnvParams, for the spawn box's scale)."""
        net = SkillValueNet(int(self.goals.shape[0]))
        return net.apply({"params": self.params}, puck_input(obs, params)) * VALUE_SCALE


def reset_observation(puck: jax.Array, params) -> jax.Array:
    """The observation [8] of a reset with the puck at `puck` (the mallet at home)."""
    return StrikeEnv().observation(state_at(params, puck))


def flown_skill_returns(policy, pucks: jax.Array, goals: jax.Array) -> jax.Array:
    """[N, G]: the greedy episode's return from each puck's reset [N, 2] towards each goal
    [G, 2], scored by the striking env's reward (`policy.skill_return`)."""
    params = policy.env_params.env

    def one(puck):
        obs = reset_observation(puck, params)
        return jax.vmap(lambda g: skill_return(policy, obs, g))(goals)

    return jax.lax.map(one, pucks, batch_size=FLY_BATCH)


def fit_skill_values(policy, key: jax.Array, goals=None, num_pucks: int = VALUE_PUCKS,
                     steps: int = VALUE_STEPS) -> SkillValues:
    """The value head of a goal run's policy: `num_pucks` pucks drawn from the spawn box (key),
    each flown towards every candidate goal (default `policy.candidate_goals`), and a
    SkillValueNet fitted to the returns by mean squared error (`steps` Adam steps). ValueError
    naming what is wrong: a run without goals, a count below 1."""
    if not hasattr(policy.env_params, "goals"):
        raise ValueError("fit_skill_values: this run was not trained with goals "
                         "(TrainConfig.goals)")
    for name, value in (("num_pucks", num_pucks), ("steps", steps)):
        if not isinstance(value, int) or value < 1:
            raise ValueError(f"fit_skill_values: {name} = {value!r}: must be an integer >= 1")
    params = policy.env_params.env
    goals = candidate_goals(params) if goals is None else jnp.asarray(goals, jnp.float32)
    puck_key, init_key, batch_key = jax.random.split(key, 3)
    pucks = spawn_pucks(puck_key, num_pucks, params)
    target = jax.jit(lambda p, g: flown_skill_returns(policy, p, g))(pucks, goals) / VALUE_SCALE
    x = scaled_pucks(pucks, params)
    net = SkillValueNet(int(goals.shape[0]))

    def loss(w, i):
        return jnp.mean((net.apply({"params": w}, x[i]) - target[i]) ** 2)

    weights = net.init(init_key, x[:1])["params"]
    weights = jax.jit(lambda k, w: adam_fit(k, w, loss, steps, num_pucks))(batch_key, weights)
    return SkillValues(params=weights, goals=goals)
