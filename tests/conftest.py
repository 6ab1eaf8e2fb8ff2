"""Test-session settings.

Many tests build the same tiny programs (a run and its resumed copy compile identical XLA
programs), so a persistent compilation cache, fresh for each session and shared by its
workers, saves much of the suite's compile time without letting a stale entry from elsewhere in.

The suite compiles some 1,400 programs, most of them tiny, and XLA's compile time, not the
run, is most of its cost: it uses XLA CPU's legacy loop emitters, which compile them in about
half the time, and LLVM's -O0 rather than -O2, another quarter (see _LEGACY below). The tests
marked `same_bits` compare two programs bit for bit, which -O0 does not keep; each runs at -O1
in a subprocess of its own (pytest_pyfunc_call below).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile
from xml.etree import ElementTree

import jax
import pytest

# The CLI lays a run out on the cores before JAX starts (gdqn_jax.threads): pinning a test worker,
# or a CLI subprocess, to one core would stack the parallel workers on it. Leave XLA alone here;
# tests/test_threads.py checks the layout itself.
os.environ.setdefault("GDQN_THREADS", "xla")

# XLA CPU's legacy loop emitters compile a trainer chunk or an evaluation in about half the time
# of the default (MLIR) fusion emitters, and the suite is mostly compile time. The tests that
# compare bits compare two programs compiled in the same process (under the same emitters), or
# replay the tiny run folders in tests/data (written under the default), which hold under both.
# They are not the library's setting: on the striker's program they run 30% slower and give
# other bits (docs/training.md, "Reproducibility"). The backend's -O0 (XLA's default is -O2)
# compiles a quarter faster than -O1 (the suite: 193 s against 254 s, AMD EPYC, 2 workers), but
# a few in-process equalities need -O1 (a vmapped program against solo ones, table k of N
# against a one-table run: LLVM's optimisation makes the two programs' arithmetic agree).
# Those tests carry the `same_bits` marker and rerun at -O1 in a subprocess.
# GDQN_TEST_XLA_EMITTERS=default runs the suite under the default (-O2, every test in process).
# Only a jaxlib that knows the flags gets them (XLA aborts on an unknown one): the probe runs
# once per session, and workers and subprocesses inherit its answer.
_OPT = os.environ.setdefault("GDQN_TEST_XLA_OPT", "0")
_LEGACY = f"--xla_cpu_use_fusion_emitters=false --xla_backend_optimization_level={_OPT}"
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
    _flags = re.sub(r"--xla_backend_optimization_level=\d+", "", os.environ.get("XLA_FLAGS", ""))
    os.environ["XLA_FLAGS"] = f"{_flags} {_LEGACY}".strip()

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
    opt = f", -O{_OPT}" if _EMITTERS == "legacy" else ""
    return f"XLA CPU emitters: {_EMITTERS}{opt} (tests/conftest.py)"


_SAME_BITS: dict[str, dict[str, str | None]] = {}  # module -> nodeid -> failure text (None: passed)


def _same_bits_at_o1(item) -> dict[str, str | None]:
    """Every `same_bits` test of item's module, run once at -O1 in one subprocess.

    One subprocess per module (pytest-xdist's loadfile keeps a module on one worker), with the
    session's compilation cache; a test it did not report is a failure."""
    module = item.nodeid.split("::")[0]
    if module not in _SAME_BITS:
        ids = [i.nodeid for i in item.session.items
               if i.nodeid.split("::")[0] == module and i.get_closest_marker("same_bits")]
        env = {**os.environ, "GDQN_TEST_XLA_OPT": "1"}
        env.pop("PYTEST_XDIST_WORKER", None)
        with tempfile.TemporaryDirectory() as tmp:
            xml = os.path.join(tmp, "report.xml")
            done = subprocess.run(
                [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-o", "addopts=",
                 f"--junitxml={xml}", *ids], cwd=str(item.config.rootpath), env=env,
                capture_output=True, text=True, check=False)
            got = {}
            if os.path.exists(xml):
                for case in ElementTree.parse(xml).iter("testcase"):
                    bad = [c for c in case if c.tag in ("failure", "error", "skipped")]
                    name = case.get("name")
                    nodeid = next((i for i in ids if i.endswith("::" + name)), name)
                    got[nodeid] = (f"{bad[0].tag}: {bad[0].get('message')}\n{bad[0].text or ''}"
                                   if bad else None)
        tail = f"(status {done.returncode})\n{done.stdout[-6000:]}{done.stderr[-3000:]}"
        _SAME_BITS[module] = {i: got.get(i, f"not reported {tail}") for i in ids}
    return _SAME_BITS[module]


def pytest_pyfunc_call(pyfuncitem):
    """A `same_bits` test, in a session at -O0, runs at -O1 in a subprocess instead (with the
    other `same_bits` tests of its module); its failure there is its failure here."""
    if pyfuncitem.get_closest_marker("same_bits") is None or _EMITTERS != "legacy" or _OPT == "1":
        return None
    failure = _same_bits_at_o1(pyfuncitem)[pyfuncitem.nodeid]
    if failure is not None:
        pytest.fail(f"{pyfuncitem.nodeid} at -O1 in a subprocess: {failure}", pytrace=False)
    return True
