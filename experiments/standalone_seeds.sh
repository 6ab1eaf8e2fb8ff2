#!/usr/bin/env bash
# A recipe on seeds (default: the DAgger copy, --hparams dagger), each seed
# alone in its process (one seed's program branches past the TD term in DAgger; a vmapped batch
# would compute it), the processes pinned one per core and run in turn:
#     experiments/standalone_seeds.sh CORE OUT SEED [SEED ...]
# e.g. `experiments/standalone_seeds.sh 0 runs/dagger 0 2 4 & experiments/standalone_seeds.sh
# 1 runs/dagger 1 3`, then `python experiments/study.py final-rows runs/dagger/seed-*` (or
# `study.py score ... --out FILE.json`). STEPS (env steps, default 1760000, as make train), SETS
# (more --set flags, e.g. "lr_end=0.1") and HPARAMS (the option set; make train-skills-seeds
# gives skills) vary it.
set -euo pipefail
pin() { if command -v taskset > /dev/null; then taskset -c "$core" "$@"; else "$@"; fi; }
core=$1 out=$2; shift 2
bin=$(dirname "$0")/../.venv/bin
for seed in "$@"; do
    dir=$out/seed-$seed
    if [ -f "$dir/checkpoint.msgpack" ]; then
        pin "$bin/gdqn-jax" train --resume "$dir" --no-progress --no-gif
    else
        extra=()
        for s in ${SETS:-}; do extra+=(--set "$s"); done
        pin "$bin/gdqn-jax" train --hparams "${HPARAMS:-dagger}" --seed "$seed" \
            --total-steps "${STEPS:-1760000}" --set chunk_steps=80000 "${extra[@]}" \
            --out "$dir" --no-progress --no-gif
    fi
done
