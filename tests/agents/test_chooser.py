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
from gdqn_jax.skill_values import (
    SkillMemory,
    SkillValueNet,
    SkillValues,
    candidate_goals,
    choose_skill,
)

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


def _memory(cands, n=256):
    """A memory head of random flights (what is tested is the program, not what was learned)."""
    k1, k2 = jax.random.split(jax.random.key(0))
    return SkillMemory(pucks=jax.random.uniform(k1, (n, 2), minval=-1.0, maxval=1.0),
                       table=jax.random.uniform(k2, (n, int(cands.shape[0]))) * 600.0,
                       goals=cands, k=4)


def _net(cands):
    """A net head of random weights."""
    net = SkillValueNet(int(cands.shape[0]))
    return SkillValues(params=net.init(jax.random.key(0), jnp.zeros((1, 2)))["params"],
                       goals=cands)


def _policy(head=_memory):
    """A goal run's policy, duck-typed: a fixed greedy action, Q-values from a fixed map, and a
    value head (None: none fitted)."""
    cands = candidate_goals(P)
    gp = goals.GoalStrikeEnv().default_params
    return SimpleNamespace(
        env_params=gp, params=None, act_fn=lambda p, obs: jnp.int32(12),
        q_fn=lambda p, obs: (obs[..., 8:9] + 2.0 * obs[..., 9:10]) * jnp.linspace(0.5, 1.0, 25),
        skill_values=None if head is None else head(cands))


@pytest.mark.parametrize("head", [_memory, _net], ids=["memory", "net"])
def test_the_default_chooser_is_the_value_heads_argmax_and_makes_no_env_step(head):
    pol = _policy(head)
    values = pol.skill_values
    chosen = jax.jit(lambda o: choose_skill(pol, o))(OBS)
    np.testing.assert_array_equal(chosen, values.goals[int(np.argmax(values.returns(OBS, P)))])
    default = jax.make_jaxpr(lambda o: choose_skill(pol, o))(OBS)
    rollout = jax.make_jaxpr(lambda o: choose_skill(pol, o, value="rollout"))(OBS)
    step = ("jit", "transition")  # env.strike.transition: every env step is this jitted call
    assert step not in set(_calls(default.jaxpr))
    assert step in set(_calls(rollout.jaxpr))  # the positive control: it simulates
    # nor a loop of any kind: the chooser is its value head and an argmax
    assert not {p for p, _ in _calls(default.jaxpr)} & {"scan", "while"}


def test_the_memory_predicts_the_mean_of_its_nearest_flown_pucks_by_hand():
    # four flown pucks (scaled to the spawn box) and two goals; k = 2
    cands = jnp.float32([[0.0, 0.0], [0.0, 1.0]])
    memory = SkillMemory(pucks=jnp.float32([[0.0, 0.0], [0.1, 0.0], [0.9, 0.9], [-0.9, 0.5]]),
                         table=jnp.float32([[500, 600], [520, 580], [700, 100], [0, 0]]),
                         goals=cands, k=2)
    lo = np.float64([P.spawn_x_lo, P.spawn_y_lo])  # the spawn box, to which pucks are scaled
    hi = np.float64([P.spawn_x_hi, P.spawn_y_hi])
    centre, half = (lo + hi) / 2, (hi - lo) / 2

    def obs_at(scaled):  # an observation whose puck sits at that scaled position
        x, y = centre + half * np.asarray(scaled)
        return jnp.float32([-17.0, 0.0, 0.0, 0.0, x, 0.0, y, 0.0])

    np.testing.assert_allclose(memory.returns(obs_at([0.04, 0.0]), P), [510.0, 590.0],
                               rtol=1e-5)
    np.testing.assert_allclose(memory.returns(obs_at([0.8, 0.8]), P), [610.0, 340.0],
                               rtol=1e-5)  # the nearest two: (0.9, 0.9) and (0.1, 0)
    batch = jnp.stack([obs_at([0.04, 0.0]), obs_at([0.8, 0.8])])
    assert memory.returns(batch, P).shape == (2, 2)
    pol = _policy(None)
    pol.skill_values = memory
    np.testing.assert_array_equal(choose_skill(pol, obs_at([0.04, 0.0])), [0.0, 1.0])


def test_the_q_chooser_ranks_by_the_networks_own_values():
    pol = _policy()
    # Q(s, g, a) = (y_g + 2 bank) w_a, w_a in [0.5, 1]: the highest max_a Q is the bank off +y
    # at the band's top
    np.testing.assert_array_equal(choose_skill(pol, OBS, value="q"), [1.0, 1.0])


def test_the_chooser_refuses_what_it_cannot_do_naming_it():
    with pytest.raises(ValueError, match="no value head; fit it with `gdqn-jax skill-values"):
        choose_skill(_policy(None), OBS)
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
    for kw in (dict(num_pucks=0), dict(steps=True), dict(k=0)):
        with pytest.raises(ValueError, match="must be an integer >= 1"):
            skill_values.fit_skill_values(pol, jax.random.key(0), **kw)
    with pytest.raises(ValueError, match="kind 'knn' must be one of"):
        skill_values.fit_skill_values(pol, jax.random.key(0), kind="knn")
    with pytest.raises(ValueError, match="k = 9 exceeds the 8 pucks"):
        skill_values.fit_skill_values(pol, jax.random.key(0), num_pucks=8, k=9)
