"""The 5x5 action grid and the projection P_A onto it (paper Sections 4.1 and 4.3)."""

from __future__ import annotations

import jax.numpy as jnp

from gdqn_jax.env.params import GRID_LEVELS, EnvParams


def action_grid(params: EnvParams) -> jnp.ndarray:
    """[25, 2] accelerations. Action k is (level[k // 5], level[k % 5]) with levels
    {-a, -a/2, 0, a/2, a}, a = max_accel: the grid holds the zero and the extreme actions, so
    bang-zero-bang profiles are in the policy class (paper Section 4.1)."""
    levels = jnp.linspace(-1.0, 1.0, GRID_LEVELS) * params.max_accel
    ax, ay = jnp.meshgrid(levels, levels, indexing="ij")
    return jnp.stack([ax.ravel(), ay.ravel()], axis=-1)


def project(accel, params: EnvParams) -> jnp.ndarray:
    """P_A: the index of the grid action nearest to `accel` in Euclidean distance (int32).
    Ties go to the lowest index."""
    grid = action_grid(params)
    dist2 = jnp.sum((grid - accel) ** 2, axis=-1)
    return jnp.argmin(dist2).astype(jnp.int32)
