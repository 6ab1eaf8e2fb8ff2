"""Flax linen MLPs: the Q-network of GDQN/DDQN and, for the DDPG baseline, actor and critic.

All three take an optional fixed input normalisation at call time,

    obs_in = (obs - obs_offset) / obs_scale,

with `obs_scale` and `obs_offset` arrays of shape [obs_dim] (8 for the striking env). They are
call-time arguments, not parameters or attributes, so they may be traced (e.g. derived from the
traced EnvParams: table half-sizes and speed limits) and they never enter the optimiser state.
Leaving both as None feeds the raw observation. Inputs may carry any leading batch dimensions.
"""

from collections.abc import Sequence

import chex
import flax.linen as nn
import jax
import jax.numpy as jnp


def _check_hidden(hidden: Sequence[int]) -> None:
    if not all(isinstance(h, int) and not isinstance(h, bool) and h > 0 for h in hidden):
        raise ValueError(f"hidden must be a sequence of positive ints, got {hidden!r}")


def _check_positive(name: str, value: int) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
        raise ValueError(f"{name} must be a positive int, got {value!r}")


def _normalise(
    obs: jax.Array, obs_scale: jax.Array | None, obs_offset: jax.Array | None
) -> jax.Array:
    """(obs - obs_offset) / obs_scale on the last axis; a None term is skipped."""
    obs = jnp.asarray(obs, jnp.float32)
    if obs.ndim < 1:
        raise ValueError(f"obs must have a trailing [obs_dim] axis, got shape {obs.shape}")
    obs_dim = obs.shape[-1]
    if obs_offset is not None:
        chex.assert_shape(obs_offset, (obs_dim,))
        obs = obs - obs_offset
    if obs_scale is not None:
        chex.assert_shape(obs_scale, (obs_dim,))
        obs = obs / obs_scale
    return obs


def _small_uniform(scale: float):
    """U(-scale, scale): the DDPG paper's initialisation of the last layers (Lillicrap et al.)."""

    def init(key, shape, dtype=jnp.float32):
        return jax.random.uniform(key, shape, dtype, -scale, scale)

    return init


class MLP(nn.Module):
    """Dense + ReLU for each hidden size, then a linear output layer of `out_dim` units."""

    hidden: Sequence[int]
    out_dim: int
    out_init_scale: float | None = None  # None: flax's default lecun-normal kernel
    layer_norm: bool = False  # LayerNorm before each hidden ReLU (as in PQN)

    def __post_init__(self):
        _check_hidden(self.hidden)
        _check_positive("out_dim", self.out_dim)
        super().__post_init__()

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for size in self.hidden:
            x = nn.Dense(size)(x)
            if self.layer_norm:
                x = nn.LayerNorm()(x)
            x = nn.relu(x)
        if self.out_init_scale is None:
            return nn.Dense(self.out_dim)(x)
        init = _small_uniform(self.out_init_scale)
        return nn.Dense(self.out_dim, kernel_init=init, bias_init=init)(x)


class QNetwork(nn.Module):
    """Q(s, .): obs [..., obs_dim] float32 -> Q-values [..., num_actions] float32.

    The paper's network is 8 -> 100 -> 100 -> 40 -> 25 with ReLU (the authors' code used
    40 -> 100 -> 100). See the module docstring for `obs_scale` / `obs_offset`.
    """

    hidden: Sequence[int] = (100, 100, 40)
    num_actions: int = 25
    layer_norm: bool = False

    def __post_init__(self):
        _check_hidden(self.hidden)
        _check_positive("num_actions", self.num_actions)
        super().__post_init__()

    @nn.compact
    def __call__(
        self,
        obs: jax.Array,
        obs_scale: jax.Array | None = None,
        obs_offset: jax.Array | None = None,
    ) -> jax.Array:
        x = _normalise(obs, obs_scale, obs_offset)
        return MLP(self.hidden, self.num_actions, layer_norm=self.layer_norm, name="torso")(x)


class Actor(nn.Module):
    """Deterministic DDPG policy mu(s) = max_action * tanh(MLP(s)).

    obs [..., obs_dim] -> action [..., action_dim], each component in [-max_action, max_action].
    `max_action` (scalar or [action_dim], positive) is a call-time argument so it can come from
    traced env parameters. The last layer starts at U(-3e-3, 3e-3), as in the DDPG paper, so the
    initial policy is close to zero and far from the saturated tanh.
    """

    hidden: Sequence[int] = (100, 100, 40)
    action_dim: int = 2
    final_init_scale: float = 3e-3

    def __post_init__(self):
        _check_hidden(self.hidden)
        _check_positive("action_dim", self.action_dim)
        if not self.final_init_scale > 0:
            raise ValueError(f"final_init_scale must be > 0, got {self.final_init_scale!r}")
        super().__post_init__()

    @nn.compact
    def __call__(
        self,
        obs: jax.Array,
        max_action: jax.Array,
        obs_scale: jax.Array | None = None,
        obs_offset: jax.Array | None = None,
    ) -> jax.Array:
        max_action = jnp.asarray(max_action, jnp.float32)
        chex.assert_rank(max_action, {0, 1})
        if max_action.ndim == 1:
            chex.assert_shape(max_action, (self.action_dim,))
        x = _normalise(obs, obs_scale, obs_offset)
        pre = MLP(self.hidden, self.action_dim, self.final_init_scale, name="torso")(x)
        return max_action * jnp.tanh(pre)


class Critic(nn.Module):
    """DDPG critic Q(s, a): obs [..., obs_dim], action [..., action_dim] -> Q [...] (scalar each).

    The normalised observation and the raw action are concatenated at the input. Scale actions
    yourself (e.g. divide by max_action) if their range is far from unity.
    """

    hidden: Sequence[int] = (100, 100, 40)
    final_init_scale: float = 3e-3

    def __post_init__(self):
        _check_hidden(self.hidden)
        if not self.final_init_scale > 0:
            raise ValueError(f"final_init_scale must be > 0, got {self.final_init_scale!r}")
        super().__post_init__()

    @nn.compact
    def __call__(
        self,
        obs: jax.Array,
        action: jax.Array,
        obs_scale: jax.Array | None = None,
        obs_offset: jax.Array | None = None,
    ) -> jax.Array:
        x = _normalise(obs, obs_scale, obs_offset)
        action = jnp.asarray(action, jnp.float32)
        chex.assert_equal_shape_prefix([x, action], x.ndim - 1)
        chex.assert_equal_rank([x, action])
        x = jnp.concatenate([x, action], axis=-1)
        return MLP(self.hidden, 1, self.final_init_scale, name="torso")(x)[..., 0]
