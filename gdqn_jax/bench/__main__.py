"""python -m gdqn_jax.bench: the same as `gdqn-jax bench`."""

from gdqn_jax.bench.run import main

raise SystemExit(main())
