"""Test-session settings.

Many tests build the same tiny programs (a run and its resumed copy compile identical XLA
programs), so a persistent compilation cache, fresh for each session and shared by its
workers, saves much of the suite's compile time without letting a stale entry from elsewhere in.

The suite compiles some 1,400 programs, most of them tiny, and XLA's compile time, not the
run, is most of its cost: it uses XLA CPU's legacy loop emitters, which compile them in about
half the time, and LLVM's -O1 rather than -O2, another fifth (see _LEGACY below).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile

import jax

# The CLI lays a run out on the cores before JAX starts (gdqn_jax.threads): pinning a test worker,
# or a CLI subprocess, to one core would stack the parallel workers on it. Leave XLA alone here;
# tests/test_threads.py checks the layout itself.
os.environ.setdefault("GDQN_THREADS", "xla")

# XLA CPU's legacy loop emitters compile a trainer chunk or an evaluation in about half the time
# of the default (MLIR) fusion emitters, and the suite is mostly compile time. The tests that
# compare bits compare two programs compiled in the same process (under the same emitters), or
# replay the tiny run folders in tests/data (written under the default), which hold under both.
# They are not the library's setting: on the striker's program they run 30% slower and give
# other bits (docs/training.md, "Reproducibility"). The backend's -O1 (XLA's default is -O2)
# compiles a fifth faster again; -O0 is faster still but breaks the in-process equalities (a
# vmapped program and a solo one no longer agree bit for bit), -O1 keeps them.
# GDQN_TEST_XLA_EMITTERS=default runs the suite under the default. Only a jaxlib that knows the
# flag gets it (XLA aborts on an unknown one): the probe runs once per session, and workers and
# subprocesses inherit its answer.
_LEGACY = "--xla_cpu_use_fusion_emitters=false --xla_backend_optimization_level=1"
_EMITTERS = os.environ.get("GDQN_TEST_XLA_EMITTERS")
if _EMITTERS is None:
    _probe = subprocess.run(
        [sys.executable, "-c", "import jax.numpy as jnp; jnp.zeros(1).block_until_ready()"],
        env={**os.environ, "JAX_PLATFORMS": "cpu",
             "XLA_FLAGS": f"{os.environ.get('XLA_FLAGS', '')} {_LEGACY}"},
        capture_output=True, timeout=300, check=False)
    _EMITTERS = "legacy" if _probe.returncode == 0 else "default"
    os.environ["GDQN_TEST_XLA_EMITTERS"] = _EMITTERS
if _EMITTERS == "legacy" and _LEGACY not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {_LEGACY}".strip()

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


def pytest_report_header(config):
    return f"XLA CPU emitters: {os.environ['GDQN_TEST_XLA_EMITTERS']} (tests/conftest.py)"
