"""The skill chooser (gdqn_jax.skill_values): the default one ranks the goals by the run's value
head and makes no env step, which its traced program shows; the rollout chooser, which
simulates, is the positive control. The value head kept beside a run's checkpoint is in
tests/agents/test_skills.py (it needs a goal run)."""

from __future__ import annotations

from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gdqn_jax import skill_values
from gdqn_jax.env import goals
from gdqn_jax.env.params import make_params
from gdqn_jax.skill_values import SkillValueNet, SkillValues, candidate_goals, choose_skill

P = make_params("paper")
OBS = jnp.float32([-17.0, 0.0, 0.0, 0.0, -5.0, 0.0, 2.0, 0.0])


def _calls(jaxpr):
    """The (primitive, name) of every named call in a jaxpr, its sub-programs included (the
    bodies of scans, maps and jitted calls)."""
    for eqn in jaxpr.eqns:
        if "name" in eqn.params:
            yield eqn.primitive.name, eqn.params["name"]
        for v in eqn.params.values():
            for sub in v if isinstance(v, (tuple, list)) else (v,):
                inner = getattr(sub, "jaxpr", None)
                if inner is not None:
                    yield from _calls(inner if hasattr(inner, "eqns") else inner.jaxpr)


def _policy(with_values=True):
    """A goal run's policy, duck-typed: a fixed greedy action, Q-values from a fixed map, and
    a value head of random weights (what is tested is the program, not what was learned)."""
    cands = candidate_goals(P)
    net = SkillValueNet(int(cands.shape[0]))
    weights = net.init(jax.random.key(0), jnp.zeros((1, 2)))["params"]
    gp = goals.GoalStrikeEnv().default_params
    return SimpleNamespace(
        env_params=gp, params=None, act_fn=lambda p, obs: jnp.int32(12),
        q_fn=lambda p, obs: (obs[..., 8:9] + 2.0 * obs[..., 9:10]) * jnp.linspace(0.5, 1.0, 25),
        skill_values=SkillValues(params=weights, goals=cands) if with_values else None)


def test_the_default_chooser_is_the_value_heads_argmax_and_makes_no_env_step():
    pol = _policy()
    values = pol.skill_values
    chosen = jax.jit(lambda o: choose_skill(pol, o))(OBS)
    np.testing.assert_array_equal(chosen, values.goals[int(np.argmax(values.returns(OBS, P)))])
    default = jax.make_jaxpr(lambda o: choose_skill(pol, o))(OBS)
    rollout = jax.make_jaxpr(lambda o: choose_skill(pol, o, value="rollout"))(OBS)
    step = ("jit", "transition")  # env.strike.transition: every env step is this jitted call
    assert step not in set(_calls(default.jaxpr))
    assert step in set(_calls(rollout.jaxpr))  # the positive control: it simulates
    # nor a loop of any kind: the chooser is two small networks and an argmax
    assert not {p for p, _ in _calls(default.jaxpr)} & {"scan", "while"}


def test_the_q_chooser_ranks_by_the_networks_own_values():
    pol = _policy()
    # Q(s, g, a) = (y_g + 2 bank) w_a, w_a in [0.5, 1]: the highest max_a Q is the bank off +y
    # at the band's top
    np.testing.assert_array_equal(choose_skill(pol, OBS, value="q"), [1.0, 1.0])


def test_the_chooser_refuses_what_it_cannot_do_naming_it():
    with pytest.raises(ValueError, match="no value head; fit it with `gdqn-jax skill-values"):
        choose_skill(_policy(with_values=False), OBS)
    pol = _policy()
    with pytest.raises(ValueError, match="value 'v' must be one of"):
        choose_skill(pol, OBS, value="v")
    with pytest.raises(ValueError, match="leave candidates None"):
        choose_skill(pol, OBS, candidate_goals(P)[:3])
    with pytest.raises(ValueError, match="values= is the value head's"):
        choose_skill(pol, OBS, value="rollout", values=pol.skill_values)
    striking = SimpleNamespace(env_params=P)
    with pytest.raises(ValueError, match="not trained with goals"):
        choose_skill(striking, OBS)
    with pytest.raises(ValueError, match="num_targets"):
        candidate_goals(P, 0)
    for kw in (dict(num_pucks=0), dict(steps=True)):
        with pytest.raises(ValueError, match="must be an integer >= 1"):
            skill_values.fit_skill_values(pol, jax.random.key(0), **kw)
