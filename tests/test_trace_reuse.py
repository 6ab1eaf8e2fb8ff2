"""The heavy pure functions are traced once per process: two different programs that call them
hold the very same inner jaxpr (the one cached at the first trace), not a second trace of
some thousand jnp operations. Tracing was a fifth of the fast suite's time before
(docs/performance.md, "Tracing once per process")."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import pytest

from gdqn_jax.agents.features import make_features
from gdqn_jax.env import StrikeEnv, make_params

P = make_params("paper")


def _inner(jaxpr, name):
    """The jaxpr of the first nested jit called `name` (depth first), or None."""
    for eqn in jaxpr.eqns:
        if eqn.params.get("name") == name:
            return eqn.params["jaxpr"]
        for value in eqn.params.values():
            sub = getattr(value, "jaxpr", None)
            if sub is not None and hasattr(sub, "eqns"):
                found = _inner(sub, name)
                if found is not None:
                    return found
    return None


@pytest.mark.parametrize("kind, names", [
    ("aim", ("_one", "aim")),
    ("advice", ("_one", "aimed_accel_levels", "aim")),
    ("geom", ("_one",)),
])
def test_two_programs_share_the_features_traced_jaxprs(kind, names):
    # two feature functions made apart (as two trainers make them), in two different programs
    first, second = make_features(kind, P, 100.0), make_features(kind, P, 100.0)
    a = jax.make_jaxpr(lambda o: first(o))(jnp.zeros(8))
    b = jax.make_jaxpr(lambda o: 2.0 * second(o[::-1]))(jnp.zeros(8))
    for name in names:
        ja, jb = _inner(a.jaxpr, name), _inner(b.jaxpr, name)
        assert ja is not None, name
        assert ja is jb, name


def test_two_programs_share_the_envs_traced_transition():
    env = StrikeEnv()
    _, state = env.reset_at(P, jnp.float32([-10.0, 1.0]))
    a = jax.make_jaxpr(lambda s: env.step(None, s, 3, P)[2])(state)
    b = jax.make_jaxpr(lambda s: env.step(None, s, 7, P)[0])(state)
    for name in ("transition", "observation"):
        ja, jb = _inner(a.jaxpr, name), _inner(b.jaxpr, name)
        assert ja is not None, name
        assert ja is jb, name
