"""The old name of `gdqn_jax.runs` (run folders, checkpoints, CSV and JSON), kept so that code
written against `gdqn_jax.io` still imports: the two names are one module. New code:
`from gdqn_jax import runs`."""

import sys

from gdqn_jax import runs

sys.modules[__name__] = runs
