#!/usr/bin/env bash
# The learning study (docs/notes/learning-study.md): one arm per call, pinned to one core,
# resumable.
#   experiments/study.sh ARM CORE [SEED] [extra gdqn-jax flags]
# Results: runs/study/ARM[-sSEED]/metrics.csv; `python experiments/study.py table runs/study`
# tabulates. Every arm of the study tables of docs/notes/learning-study.md ran with the flags below
# and --total-steps 3200000 (or 4800000) --set chunk_steps=160000, except round 3's
# striker-advice-imit0 and -w1: --total-steps 1600000 --set chunk_steps=80000, as make train.
set -euo pipefail
arm=$1; core=$2; shift 2
seed=0
if [[ $# -gt 0 && $1 =~ ^[0-9]+$ ]]; then seed=$1; shift; fi
out=runs/study/$arm
if [ "$seed" != 0 ]; then out=$out-s$seed; fi
LEFT="--set spawn_x_lo=-5 --set spawn_x_hi=-5 --set spawn_y_lo=-4 --set spawn_y_hi=-4"
ORACLE="--oracle gdqn_jax/oracle/data/paper_fixed.json"
if [ -f "$out/checkpoint.msgpack" ]; then
    exec taskset -c "$core" .venv/bin/gdqn-jax train --resume "$out" --no-progress --no-gif
fi
EVAL="--set num_eval_layouts=16"
case $arm in
    # one layout (left), the shipped oracle plans as the guide: exploration or not?
    left-oracle-n1) F="$LEFT $ORACLE --set teacher=oracle --set num_envs=16" ;;
    left-oracle-n5) F="$LEFT $ORACLE --set teacher=oracle --set num_envs=16 --set n_step=5" ;;
    left-paper-n5)  F="$LEFT $ORACLE --set num_envs=16 --set n_step=5" ;;
    left-oracle-u4)  F="$LEFT $ORACLE --set teacher=oracle --set num_envs=16 --set n_step=5 --set updates_per_step=4" ;;
    left-oracle-u4-spread) F="$LEFT $ORACLE --set teacher=oracle --set num_envs=16 --set n_step=5 --set updates_per_step=4 --set explore_spread=4.6" ;;
    left-oracle-u4-g999) F="$LEFT $ORACLE --set teacher=oracle --set num_envs=16 --set n_step=5 --set updates_per_step=4 --set discount=0.999" ;;
    left-paper-u4) F="$LEFT $ORACLE --set num_envs=16 --set n_step=5 --set updates_per_step=4" ;;
    rand-aimed-u4-g999) EVAL=""; F="--set teacher=aimed --set num_envs=16 --set n_step=5 --set updates_per_step=4 --set discount=0.999" ;;
    rand-paper-u4-g999) EVAL=""; F="--set num_envs=16 --set n_step=5 --set updates_per_step=4 --set discount=0.999" ;;
    rand-aimed-u4) EVAL=""; F="--set teacher=aimed --set num_envs=16 --set n_step=5 --set updates_per_step=4" ;;
    rand-aimed-u4-g995) EVAL=""; F="--set teacher=aimed --set num_envs=16 --set n_step=5 --set updates_per_step=4 --set discount=0.995" ;;
    rand-aimed-imit) EVAL=""; F="--set teacher=aimed --set imitation=1 --set num_envs=16 --set n_step=5 --set updates_per_step=4" ;;
    rand-aimed-imit-p3) EVAL=""; F="--set teacher=aimed --set imitation=1 --set eps_p=0.3 --set num_envs=16 --set n_step=5 --set updates_per_step=4" ;;
    rand-aimed-imit-n20) EVAL=""; F="--set teacher=aimed --set imitation=1 --set num_envs=16 --set n_step=20 --set updates_per_step=4" ;;
    rand-aimed-imit-n20-big) EVAL=""; F="--set teacher=aimed --set imitation=1 --set num_envs=16 --set n_step=20 --set updates_per_step=4 --set hidden=256,256,128" ;;
    left-aimed-imit-n20) F="$LEFT $ORACLE --set teacher=aimed --set imitation=1 --set num_envs=16 --set n_step=20 --set updates_per_step=4" ;;
    rand-aimed-imit-n20-w20) EVAL=""; F="--set teacher=aimed --set imitation=1 --set demo_weight=20 --set num_envs=16 --set n_step=20 --set updates_per_step=4" ;;
    rand-aimed-bc) EVAL=""; F="--set teacher=aimed --set imitation=1 --set demo_weight=20 --set eps_p=1 --set num_envs=16 --set n_step=20 --set updates_per_step=4" ;;
    left-oracle-u4-huber) F="$LEFT $ORACLE --set teacher=oracle --set num_envs=16 --set n_step=5 --set updates_per_step=4 --set huber_delta=10" ;;
    left-oracle-u4-ln) F="$LEFT $ORACLE --set teacher=oracle --set num_envs=16 --set n_step=5 --set updates_per_step=4 --set layer_norm=1" ;;
    rand-aimed-imit-huber) EVAL=""; F="--set teacher=aimed --set imitation=1 --set num_envs=16 --set n_step=5 --set updates_per_step=4 --set huber_delta=10" ;;
    rand-aimed-huber) EVAL=""; F="--set teacher=aimed --set num_envs=16 --set n_step=5 --set updates_per_step=4 --set huber_delta=10" ;;
    left-aimed-n5)  F="$LEFT $ORACLE --set teacher=aimed --set num_envs=16 --set n_step=5" ;;
    # the Q-network's input (is function approximation the wall?): geometric or aim features
    rand-aimed-imit-geom) EVAL=""; F="--set teacher=aimed --set imitation=1 --set num_envs=16 --set n_step=5 --set updates_per_step=4 --set features=geom" ;;
    rand-aimed-imit-aim) EVAL=""; F="--set teacher=aimed --set imitation=1 --set num_envs=16 --set n_step=5 --set updates_per_step=4 --set features=aim" ;;
    # the teacher labels every stored step (imitation=2), with the aim features
    rand-aimed-every-aim) EVAL=""; F="--set teacher=aimed --set imitation=2 --set num_envs=16 --set n_step=5 --set updates_per_step=4 --set features=aim" ;;
    rand-aimed-every-aim-g999) EVAL=""; F="--set teacher=aimed --set imitation=2 --set num_envs=16 --set n_step=5 --set updates_per_step=4 --set features=aim --set discount=0.999" ;;
    rand-aimed-every-aim-big) EVAL=""; F="--set teacher=aimed --set imitation=2 --set num_envs=16 --set n_step=5 --set updates_per_step=4 --set features=aim --set hidden=256,256" ;;
    rand-aimed-every-aim-w10) EVAL=""; F="--set teacher=aimed --set imitation=2 --set num_envs=16 --set n_step=5 --set updates_per_step=4 --set features=aim --set demo_weight=10" ;;
    rand-aimed-every-aim-big-w10) EVAL=""; F="--set teacher=aimed --set imitation=2 --set num_envs=16 --set n_step=5 --set updates_per_step=4 --set features=aim --set hidden=256,256 --set demo_weight=10" ;;
    # round 2 on the w10 recipe (rand-aimed-every-aim-big-w10), one change each; --hparams striker
    # now adds aim_goal_bonus=100, so the other arms set it back to 0
    striker-w30) EVAL=""; F="--hparams striker --set aim_goal_bonus=0 --set demo_weight=30" ;;
    striker-b256) EVAL=""; F="--hparams striker --set aim_goal_bonus=0 --set batch_size=256" ;;
    striker-lr01) EVAL=""; F="--hparams striker --set aim_goal_bonus=0 --set lr_end=0.1" ;;
    striker-gb100) EVAL=""; F="--hparams striker --set aim_goal_bonus=100" ;;
    striker-512) EVAL=""; F="--hparams striker --set aim_goal_bonus=0 --set hidden=512,512" ;;
    striker-gb100-lr01) EVAL=""; F="--hparams striker --set aim_goal_bonus=100 --set lr_end=0.1" ;;
    striker-gb100-u8) EVAL=""; F="--hparams striker --set aim_goal_bonus=100 --set updates_per_step=8" ;;
    # round 3: the teacher's action as an input the learner may follow or leave (features=advice)
    striker-advice) EVAL=""; F="--hparams striker --set features=advice" ;;
    striker-advice-u8) EVAL=""; F="--hparams striker --set features=advice --set updates_per_step=8" ;;
    # does the value learning keep, or improve on, the advice without the margin loss?
    striker-advice-imit0) EVAL=""; F="--hparams striker --set imitation=0" ;;
    # a tenth of the margin weight: room to leave the advice where the values say so?
    striker-advice-w1) EVAL=""; F="--hparams striker --set demo_weight=1" ;;
    # the aim features alone (the round-2 recipe) at the same 1.6M env steps, for comparison
    striker-aim) EVAL=""; F="--hparams striker --set features=aim" ;;
    # the paper-exact GDQN at the authors' scale: 5 seeds, ~100k episodes (--total-steps 3000000)
    paper-100k) EVAL=""; F="--num-seeds 5" ;;
    *) echo "unknown arm: $arm" >&2; exit 2 ;;
esac
exec taskset -c "$core" .venv/bin/gdqn-jax train $F $EVAL \
    --seed "$seed" --no-progress --no-gif --out "$out" "$@"
