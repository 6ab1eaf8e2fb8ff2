"""Building and checking traced hyper-parameter pytrees, shared by every algorithm."""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp
import numpy as np


def build_hparams(cls, defaults: dict[str, dict[str, float]], names, algo: str,
                  overrides: dict[str, Any]):
    """`cls` (a struct dataclass of float32 arrays) from `defaults[algo]` with `overrides`.
    ValueError on an unknown algo or name; range checks are the caller's (see `checker`)."""
    if algo not in defaults:
        raise ValueError(f"unknown algo {algo!r}; choose one of {sorted(defaults)}")
    unknown = sorted(set(overrides) - set(names))
    if unknown:
        raise ValueError(f"unknown hyper-parameter(s) {unknown}; valid: {list(names)}")
    values = {**defaults[algo], **overrides}
    return cls(**{k: jnp.asarray(v, jnp.float32) for k, v in values.items()})


def checker(hp):
    """need(name, cond, what): ValueError naming the field unless cond holds everywhere and the
    value (possibly batched) is finite."""

    def need(name, cond, what):
        value = np.asarray(getattr(hp, name))
        if not np.all(cond(value)) or not np.all(np.isfinite(value)):
            raise ValueError(f"HParams.{name} = {value.tolist()!r}: {what}")

    return need
