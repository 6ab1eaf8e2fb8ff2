"""Test-session settings.

Many tests build the same tiny programs (a run and its resumed copy compile identical XLA
programs), so a persistent compilation cache, fresh for each session and shared by its
workers, saves much of the suite's compile time without letting a stale entry from elsewhere in.
"""

from __future__ import annotations

import os
import tempfile

import jax

# The CLI lays a run out on the cores before JAX starts (gdqn_jax.threads): pinning a test worker,
# or a CLI subprocess, to one core would stack the parallel workers on it. Leave XLA alone here;
# tests/test_threads.py checks the layout itself.
os.environ.setdefault("GDQN_THREADS", "xla")

# One cache for the whole session: pytest-xdist's workers of one run share its run id, so a
# program one worker compiled is not compiled again by the other.
_RUN = os.environ.get("PYTEST_XDIST_TESTRUNUID")
if _RUN:
    _CACHE = os.path.join(tempfile.gettempdir(), f"gdqn-jax-xla-cache-{_RUN}")
    os.makedirs(_CACHE, exist_ok=True)
else:
    _CACHE = tempfile.mkdtemp(prefix="gdqn-jax-xla-cache-")
# Subprocesses (CLI sweeps, bench workers) share it too, with the same thresholds: at JAX's
# defaults a program compiled in under a second is not written, and most of the tiny programs
# here compile in less.
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", _CACHE)
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")
jax.config.update("jax_compilation_cache_dir", _CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
