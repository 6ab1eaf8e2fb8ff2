"""python -m gdqn_jax.bench: the same as `gdqn-jax bench`."""

import sys

from gdqn_jax.bench.run import main

try:
    code = main()
except ValueError as err:  # a bad part or setting, named in the message
    print(f"gdqn-jax bench: error: {err}", file=sys.stderr)
    code = 2
raise SystemExit(code)
