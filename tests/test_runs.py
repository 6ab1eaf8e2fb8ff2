"""Checkpoints refuse what they cannot restore faithfully, with a message that says why."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gdqn_jax import runs


def _state():
    return {"buffer": {"rows": jnp.arange(12, dtype=jnp.uint32).reshape(4, 3)},
            "key": jax.random.key(0), "step": jnp.int32(7)}


def test_round_trip_restores_values_dtypes_and_keys(tmp_path):
    runs.save_checkpoint(tmp_path, _state(), {"env_steps": 7})
    restored, meta = runs.load_checkpoint(tmp_path, _state())
    assert meta == {"env_steps": 7}
    np.testing.assert_array_equal(restored["buffer"]["rows"], _state()["buffer"]["rows"])
    assert restored["buffer"]["rows"].dtype == jnp.uint32
    np.testing.assert_array_equal(jax.random.key_data(restored["key"]),
                                  jax.random.key_data(_state()["key"]))


def test_another_structure_is_refused_by_name(tmp_path):
    runs.save_checkpoint(tmp_path, _state(), {})
    other = _state()
    other["buffer"] = {"obs": jnp.zeros((4, 3))}  # an older layout of the buffer
    with pytest.raises(runs.RunFolderError, match="does not match this version"):
        runs.load_checkpoint(tmp_path, other)


def test_another_shape_is_refused_naming_the_leaf(tmp_path):
    runs.save_checkpoint(tmp_path, _state(), {})
    other = _state()
    other["buffer"]["rows"] = jnp.zeros((8, 3), jnp.uint32)  # a larger buffer
    with pytest.raises(runs.RunFolderError, match=r"'buffer'\]\['rows'\].*\(4, 3\).*\(8, 3\)"):
        runs.load_checkpoint(tmp_path, other)


def test_the_old_module_name_is_the_same_module():
    import gdqn_jax.io as old

    assert old is runs and old.read_csv is runs.read_csv
