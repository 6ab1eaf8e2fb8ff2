"""A functional ring-buffer replay memory (flashbax-like): init / add / add_batch / sample.

The buffer is generic over the transition pytree: `init` takes one example transition (the
discrete-action `Transition` of GDQN, or the same dataclass with a float action vector for DDPG)
and allocates `capacity` copies of every leaf. Slots are written in order 0, 1, ..., capacity - 1
and then overwrite the oldest, so the written slots are always [0, size).

Sampling is uniform with replacement by `jax.random.randint` over [0, size): O(batch_size),
independent of the capacity (never `choice(..., p=...)`, which is O(capacity) per minibatch).
"""

from collections.abc import Callable
from typing import Any, NamedTuple

import chex
import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class Transition:
    """One step <s_t, a_t, r_t, s_{t+1}> of the paper's Algorithm 1.

    obs, next_obs: [obs_dim] float32. action: int32 scalar (grid index) for GDQN/DDQN, or a
    float32 [action_dim] vector for DDPG. reward: float32 scalar. terminated: bool (or float32)
    scalar, true only at a true terminal state (strike or wall), never at a time-limit cut, so
    the learner's discount is gamma * (1 - terminated). next_obs is the true next observation,
    never the auto-reset one.
    """

    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    next_obs: jax.Array
    terminated: jax.Array


@struct.dataclass
class BufferState:
    """data: the transition pytree with a leading [capacity] axis on every leaf.
    insert_pos: int32, the slot the next transition goes to. size: int32, slots written so far
    (saturates at capacity)."""

    data: Any
    insert_pos: jax.Array
    size: jax.Array


class Replay(NamedTuple):
    """The buffer's pure functions, closed over the static capacity and batch size."""

    init: Callable[[Any], BufferState]
    add: Callable[[BufferState, Any], BufferState]
    add_batch: Callable[[BufferState, Any], BufferState]
    sample: Callable[[BufferState, jax.Array], Any]
    capacity: int
    batch_size: int


def _check_positive_int(name: str, value: Any) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
        raise ValueError(f"{name} must be a positive int, got {value!r}")


def _check_leaves(data: Any, items: Any, leading: tuple[int, ...]) -> None:
    """items must match the buffer's structure, dtypes and per-slot shapes (after `leading`)."""
    chex.assert_trees_all_equal_structs(data, items)

    def check(buf, x):
        expected = leading + buf.shape[1:]
        if x.shape != expected or x.dtype != buf.dtype:
            raise ValueError(
                f"transition leaf has shape {x.shape} and dtype {x.dtype}; the buffer expects "
                f"shape {expected} and dtype {buf.dtype}"
            )

    jax.tree.map(check, data, items)


def make_replay(capacity: int, batch_size: int) -> Replay:
    """Build a ring buffer of `capacity` slots that samples minibatches of `batch_size`.

    init(example_transition) -> BufferState (zeros; leaves keep the example's shapes/dtypes).
    add(state, transition) -> BufferState: writes one transition at insert_pos.
    add_batch(state, transitions) -> BufferState: transitions with a leading [B] axis, the same
        as B successive `add` calls (for B > capacity only the last capacity survive).
    sample(state, key) -> transitions with a leading [batch_size] axis, uniform with replacement
        over the written slots. The caller must ensure size > 0 (e.g. a warm-up period): an
        empty buffer returns copies of the zero-filled slot 0.

    All are pure and jit/vmap-able; vmap over a batch of BufferStates for many seeds.
    Raises ValueError on a non-positive capacity or batch_size, or batch_size > capacity.
    """
    _check_positive_int("capacity", capacity)
    _check_positive_int("batch_size", batch_size)
    if batch_size > capacity:
        raise ValueError(f"batch_size must be <= capacity ({capacity}), got {batch_size}")

    def init(example_transition: Any) -> BufferState:
        data = jax.tree.map(
            lambda x: jnp.zeros((capacity, *jnp.shape(x)), jnp.asarray(x).dtype),
            example_transition,
        )
        return BufferState(data=data, insert_pos=jnp.int32(0), size=jnp.int32(0))

    def add(state: BufferState, transition: Any) -> BufferState:
        transition = jax.tree.map(jnp.asarray, transition)
        _check_leaves(state.data, transition, ())
        pos = state.insert_pos
        data = jax.tree.map(lambda buf, x: buf.at[pos].set(x), state.data, transition)
        return BufferState(
            data=data,
            insert_pos=(pos + 1) % capacity,
            size=jnp.minimum(state.size + 1, capacity),
        )

    def add_batch(state: BufferState, transitions: Any) -> BufferState:
        transitions = jax.tree.map(jnp.asarray, transitions)
        num = jax.tree.leaves(transitions)[0].shape[0]
        _check_leaves(state.data, transitions, (num,))
        # Of more than `capacity` new items only the last `capacity` survive; dropping the rest
        # first keeps the scatter free of duplicate indices, whose write order is unspecified.
        keep = min(num, capacity)
        kept = jax.tree.map(lambda x: x[num - keep :], transitions)
        idx = (state.insert_pos + (num - keep) + jnp.arange(keep, dtype=jnp.int32)) % capacity
        data = jax.tree.map(lambda buf, x: buf.at[idx].set(x), state.data, kept)
        return BufferState(
            data=data,
            insert_pos=(state.insert_pos + num) % capacity,
            size=jnp.minimum(state.size + num, capacity),
        )

    def sample(state: BufferState, key: jax.Array) -> Any:
        idx = jax.random.randint(key, (batch_size,), 0, state.size)
        return jax.tree.map(lambda buf: buf[idx], state.data)

    return Replay(
        init=init,
        add=add,
        add_batch=add_batch,
        sample=sample,
        capacity=capacity,
        batch_size=batch_size,
    )
