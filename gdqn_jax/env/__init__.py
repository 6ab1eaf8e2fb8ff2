"""The air-hockey striking environment: pure JAX physics and the striking task."""

from gdqn_jax.env.params import (
    FIXED_LAYOUTS,
    NUM_ACTIONS,
    OBS_SIZE,
    PRESETS,
    EnvParams,
    fixed_layouts,
    make_params,
)
from gdqn_jax.env.strike import EnvState, StrikeEnv, step_autoreset

__all__ = [
    "FIXED_LAYOUTS",
    "NUM_ACTIONS",
    "OBS_SIZE",
    "PRESETS",
    "EnvParams",
    "EnvState",
    "StrikeEnv",
    "fixed_layouts",
    "make_params",
    "step_autoreset",
]
