"""A functional ring-buffer replay memory (flashbax-like): init / add / add_batch / sample.

The buffer is generic over the transition pytree: `init` takes one example transition (the
discrete-action `Transition` of GDQN, or the same dataclass with a float action vector for DDPG)
and allocates `capacity` copies of every leaf. Slots are written in order 0, 1, ..., capacity - 1
and then overwrite the oldest, so the written slots are always [0, size).

Sampling is uniform with replacement by `jax.random.randint` over [0, size): O(batch_size),
independent of the capacity (never `choice(..., p=...)`, which is O(capacity) per minibatch).

Storage is one uint32 array [capacity, width]: each transition packed into one row (32-bit leaves
bit-cast, bools as 0/1), so an add writes one row in place and a sample gathers whole rows.
With one array per leaf, XLA on the CPU fuses the one-element write of a scalar leaf (action,
reward, terminated) into the minibatch gather that reads it, and must then keep the old leaf
alive: it would copy every scalar leaf, the whole capacity of it, at every step.
`BufferState.data` gives the transition pytree view.
"""

import dataclasses
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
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
    # bool: the episode ended here (terminated or truncated). Stored only for n-step targets,
    # which must stop their window at an episode's end; None (no leaf) otherwise.
    done: Any = None
    # bool: the step was the teacher's (a guided episode). Stored only for the imitation loss.
    guided: Any = None
    # int32: the teacher's action in obs, whoever acted. Stored only for imitation on every step.
    teacher: Any = None


@dataclasses.dataclass(frozen=True)
class Layout:
    """Static: how one transition maps onto a row of 32-bit words (hashable, so it can sit in
    a pytree's structure)."""

    treedef: Any
    shapes: tuple[tuple[int, ...], ...]
    dtypes: tuple[str, ...]

    @property
    def sizes(self) -> tuple[int, ...]:
        return tuple(int(np.prod(s, dtype=np.int64)) for s in self.shapes)

    @property
    def width(self) -> int:
        return sum(self.sizes)


def _layout(example: Any) -> Layout:
    leaves, treedef = jax.tree.flatten(jax.tree.map(jnp.asarray, example))
    for x in leaves:
        if not (x.dtype == jnp.bool_ or x.dtype.itemsize == 4):
            raise ValueError(f"transition leaf of dtype {x.dtype}: the buffer stores 32-bit "
                             "leaves (float32, int32, uint32) and bools")
    return Layout(treedef, tuple(x.shape for x in leaves), tuple(x.dtype.name for x in leaves))


def _pack(layout: Layout, items: Any, leading: tuple[int, ...]) -> jax.Array:
    """items (with `leading` axes on every leaf) -> uint32 [*leading, width]."""
    leaves = jax.tree.leaves(items)

    def word(x):
        x = jnp.asarray(x)
        x = x.astype(jnp.uint32) if x.dtype == jnp.bool_ else jax.lax.bitcast_convert_type(
            x, jnp.uint32)
        return x.reshape((*leading, -1))

    return jnp.concatenate([word(x) for x in leaves], axis=-1)


def _unpack(layout: Layout, rows: jax.Array) -> Any:
    """uint32 [..., width] -> the transition pytree with the leading axes of `rows`."""
    leading, out, start = rows.shape[:-1], [], 0
    for shape, dtype, size in zip(layout.shapes, layout.dtypes, layout.sizes, strict=True):
        w = rows[..., start:start + size]
        x = w != 0 if dtype == "bool" else jax.lax.bitcast_convert_type(w, jnp.dtype(dtype))
        out.append(x.reshape((*leading, *shape)))
        start += size
    return jax.tree.unflatten(layout.treedef, out)


@struct.dataclass
class BufferState:
    """rows: uint32 [capacity, width], one packed transition per slot.
    insert_pos: int32, the slot the next transition goes to. size: int32, slots written so far
    (saturates at capacity). layout: static, how a row unpacks."""

    rows: jax.Array
    insert_pos: jax.Array
    size: jax.Array
    layout: Layout = struct.field(pytree_node=False)

    @property
    def data(self) -> Any:
        """The transition pytree with a leading [capacity] axis on every leaf (a copy)."""
        return _unpack(self.layout, self.rows)


class Replay(NamedTuple):
    """The buffer's pure functions, closed over the static capacity and batch size."""

    init: Callable[[Any], BufferState]
    add: Callable[[BufferState, Any], BufferState]
    add_batch: Callable[[BufferState, Any], BufferState]
    sample: Callable[[BufferState, jax.Array], Any]
    sample_windows: Callable[[BufferState, jax.Array, int, int], Any]
    capacity: int
    batch_size: int


def _check_positive_int(name: str, value: Any) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
        raise ValueError(f"{name} must be a positive int, got {value!r}")


def _check_leaves(layout: Layout, items: Any, leading: tuple[int, ...]) -> None:
    """items must match the buffer's structure, dtypes and per-slot shapes (after `leading`)."""
    leaves, treedef = jax.tree.flatten(items)
    if treedef != layout.treedef:
        raise AssertionError(f"transition structure {treedef} differs from the buffer's "
                             f"{layout.treedef}")
    for x, shape, dtype in zip(leaves, layout.shapes, layout.dtypes, strict=True):
        expected = leading + shape
        if x.shape != expected or x.dtype.name != dtype:
            raise ValueError(
                f"transition leaf has shape {x.shape} and dtype {x.dtype}; the buffer expects "
                f"shape {expected} and dtype {dtype}"
            )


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
        layout = _layout(example_transition)
        rows = jnp.zeros((capacity, layout.width), jnp.uint32)
        return BufferState(rows=rows, insert_pos=jnp.int32(0), size=jnp.int32(0), layout=layout)

    def add(state: BufferState, transition: Any) -> BufferState:
        transition = jax.tree.map(jnp.asarray, transition)
        _check_leaves(state.layout, transition, ())
        pos = state.insert_pos
        return state.replace(
            rows=state.rows.at[pos].set(_pack(state.layout, transition, ())),
            insert_pos=(pos + 1) % capacity,
            size=jnp.minimum(state.size + 1, capacity),
        )

    def add_batch(state: BufferState, transitions: Any) -> BufferState:
        transitions = jax.tree.map(jnp.asarray, transitions)
        num = jax.tree.leaves(transitions)[0].shape[0]
        _check_leaves(state.layout, transitions, (num,))
        # Of more than `capacity` new items only the last `capacity` survive; dropping the rest
        # first keeps the scatter free of duplicate indices, whose write order is unspecified.
        keep = min(num, capacity)
        kept = jax.tree.map(lambda x: x[num - keep :], transitions)
        idx = (state.insert_pos + (num - keep) + jnp.arange(keep, dtype=jnp.int32)) % capacity
        return state.replace(
            rows=state.rows.at[idx].set(_pack(state.layout, kept, (keep,))),
            insert_pos=(state.insert_pos + num) % capacity,
            size=jnp.minimum(state.size + num, capacity),
        )

    def sample(state: BufferState, key: jax.Array) -> Any:
        idx = jax.random.randint(key, (batch_size,), 0, state.size)
        return _unpack(state.layout, state.rows[idx])

    def sample_windows(state: BufferState, key: jax.Array, n: int, stride: int) -> Any:
        """Windows of `n` consecutive transitions of one table: [batch_size, n] on every leaf.

        With `stride` tables adding one row each per step (`add_batch` of `stride` rows, the
        capacity a multiple of `stride`), a table's next transition sits `stride` rows after
        its last one. The window's first row is uniform over the written rows that have n - 1
        successors written, so no window reaches past the newest row."""
        reach = (n - 1) * stride
        age = jax.random.randint(key, (batch_size,), reach, jnp.maximum(state.size, reach + 1))
        offsets = jnp.arange(n, dtype=jnp.int32) * stride
        idx = (state.insert_pos - 1 - age[:, None] + offsets[None, :]) % capacity
        return _unpack(state.layout, state.rows[idx])

    return Replay(
        init=init,
        add=add,
        add_batch=add_batch,
        sample=sample,
        sample_windows=sample_windows,
        capacity=capacity,
        batch_size=batch_size,
    )
