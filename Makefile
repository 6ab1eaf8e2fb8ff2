PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
ARGS ?=

.PHONY: help install train train-seeds train-narrow-aim train-beyond train-advice train-paper
.PHONY: train-skills
.PHONY: train-skills-seeds
.PHONY: striker test test-integration test-slow lint bench demo clean sb3-her
.PHONY: fig-ddqn fig-all ablations sweep figures summary reproduce plan
.PHONY: oracle-tasks task-table robustness train-robust

# The paper's experiments (gdqn_jax/configs/experiments/*.json, sweeps in its sweeps/). Each
# target trains (resuming whatever an interrupted run left) and then draws from the results folder alone.
# QUICK=1 shrinks every run to a smoke check and writes under results/quick.
QUICK ?=
SWEEP ?= core
QUICK_FLAG := $(if $(filter 1 yes true,$(QUICK)),--quick)
RESULTS ?= $(if $(QUICK_FLAG),results/quick,results)
REPRO = $(BIN)/python experiments/reproduce.py --results $(RESULTS) $(QUICK_FLAG)

help:
	@echo "The recipes (gdqn-jax train --hparams NAME). None of the strikers above 0.9 of the oracle"
	@echo "learns from reward: each copies or consults a teacher."
	@echo "make train      the DAgger copy of the aimed teacher (--hparams dagger: imitation, no TD"
	@echo "                term; $(STEPS) env steps, about 12 minutes on one core; creates .venv)"
	@echo "make train-seeds  the same recipe over seeds 0-4, one process per core (~30 minutes)"
	@echo "make train-paper  the paper's GDQN with its defaults (300,000 env steps, 2 minutes)"
	@echo "make train-advice  the advice recipe (the teacher's action as an input, 400k env steps,"
	@echo "                about 3 minutes)"
	@echo "make train-narrow-aim  the narrow aim flown by the teacher's own controller (one 80k-step"
	@echo "                chunk, ~7 minutes): it equals its own teacher (0.9857 against 0.9863)"
	@echo "make train-skills the goal-conditioned striker ($(SKILL_STEPS) env steps) beside the"
	@echo "                direct-only striker, its value head, and the per-skill and chooser"
	@echo "                report under runs/skills/report (~18 min on 2 cores)"
	@echo "make train-skills-seeds  the same over seeds 0-4, one process per core"
	@echo "make sb3-her    SB3's DQN + HerReplayBuffer on the goal env (needs .[bench])"
	@echo "make test       the fast test suite"
	@echo "make test-integration  whole runs end to end and other processes (CI runs both)"
	@echo "make test-slow  the learning checks (minutes)"
	@echo "make demo       the teacher striking from the three fixed layouts"
	@echo "make task-table the teachers (and runs/train's copy) on the moving and randomized"
	@echo "                tasks' episodes, against their oracle (SPLIT=eval or validation)"
	@echo "make robustness the same strikers' return over the oracle's as each perturbation grows"
	@echo "make oracle-tasks  re-plan the task family's shipped oracle files (~30 min)"
	@echo "make train-robust  GDQN (5-step targets) on the randomized task, and the task table"
	@echo "make bench      the speed benchmarks -> results/bench.json (SB3 peer: pip install -e .[bench])"
	@echo "make fig-ddqn   DDQN with target periods 200/1000/5000, 5 seeds, and its figure"
	@echo "make fig-all    GDQN vs DDQN_1000 vs DDPG, 5 seeds; figures, profiles, GIFs"
	@echo "make ablations  GDQN's teacher / OU / expanding period switched on and off, and"
	@echo "                the learning study's fixes one at a time (ablations-striker)"
	@echo "                and the ways to lean on the teacher less, with and without its"
	@echo "                advice as an input (ablations-standalone)"
	@echo "make sweep SWEEP=core   a named grid from gdqn_jax/configs/experiments/sweeps/, with its table"
	@echo "make reproduce  all of the above, the figures and results/summary.md"
	@echo "                (QUICK=1: a smoke run of everything in minutes, under results/quick)"

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

# An interrupted `make train` resumes from its last checkpoint instead of starting over.
# The DAgger copy of the aimed teacher (docs/notes/learning-study.md, round 6): a learned aim and
# imitation alone, no TD term; at run time the observation alone. Its length: 0.95 on the
# validation curve by 0.8-1.2M env steps over the round's seeds.
HPARAMS_DAGGER ?= dagger
STEPS := 1760000
train: $(STAMP)
	@if [ -f runs/train/checkpoint.msgpack ]; then \
		$(BIN)/gdqn-jax train --resume runs/train $(ARGS); \
	else \
		$(BIN)/gdqn-jax train --hparams $(HPARAMS_DAGGER) --total-steps $(STEPS) \
			--set chunk_steps=80000 --out runs/train $(ARGS); \
	fi

# The recipe over seeds 0-4 (the issue's "4 of 5 seeds"): two processes, one per core, each
# training its seeds one at a time (seeds 0, 2, 4 and 1, 3; one seed's program skips DAgger's
# TD term, a vmapped batch would not), then a table of the five. Run again after an
# interruption, it resumes each seed from its checkpoint.
train-seeds: $(STAMP)
	@HPARAMS=$(HPARAMS_DAGGER) STEPS=$(STEPS) experiments/standalone_seeds.sh 0 runs/train-seeds \
		0 2 4 & p0=$$!; \
	HPARAMS=$(HPARAMS_DAGGER) STEPS=$(STEPS) experiments/standalone_seeds.sh 1 runs/train-seeds \
		1 3 & p1=$$!; \
	status=0; wait $$p0 || status=1; wait $$p1 || status=1; exit $$status
	$(BIN)/python experiments/study.py final-rows runs/train-seeds/seed-*

# The goal-conditioned striker (docs/skills.md, docs/skills-results.md): one network for every goal,
# trained on core 0 while `make train`'s direct-only striker trains on core 1 (each resumes from
# its checkpoint), then the skills run's value head (the chooser's ranking, beside its
# checkpoint) and its report: per skill against the per-goal oracle of the skill's reward, with
# the skill teacher alone; the choosers against the direct-only striker, the aimed teacher and
# the striking env's oracle. About 18 minutes on 2 cores (the value head's flights 11 of them).
SKILL_STEPS := 2400000
PIN = $(if $(shell command -v taskset),taskset -c $(1))
train-skills: $(STAMP)
	@( if [ -f runs/skills/checkpoint.msgpack ]; then \
		$(call PIN,0) $(BIN)/gdqn-jax train --resume runs/skills --no-gif --no-progress $(ARGS); \
	else \
		$(call PIN,0) $(BIN)/gdqn-jax train --hparams skills --total-steps $(SKILL_STEPS) \
			--set chunk_steps=80000 --out runs/skills --no-gif --no-progress $(ARGS); \
	fi ) & p0=$$!; \
	( if [ -f runs/train/checkpoint.msgpack ]; then \
		$(call PIN,1) $(BIN)/gdqn-jax train --resume runs/train --no-gif --no-progress $(ARGS); \
	else \
		$(call PIN,1) $(BIN)/gdqn-jax train --hparams $(HPARAMS_DAGGER) --total-steps $(STEPS) \
			--set chunk_steps=80000 --out runs/train --no-gif --no-progress $(ARGS); \
	fi ) & p1=$$!; \
	status=0; wait $$p0 || status=1; wait $$p1 || status=1; [ $$status = 0 ]
	$(BIN)/gdqn-jax skill-values runs/skills
	$(BIN)/python experiments/skills.py report runs/skills --direct runs/train

# The same over seeds 0-4, two processes pinned one per core (seeds 0, 2, 4 and 1, 3), each
# training a seed's skills striker and then its direct-only striker; then each seed's value
# head and report, two per core as well, and the seeds' table.
train-skills-seeds: $(STAMP)
	@( HPARAMS=skills STEPS=$(SKILL_STEPS) \
		experiments/standalone_seeds.sh 0 runs/skills-seeds 0 2 4 && \
	HPARAMS=$(HPARAMS_DAGGER) STEPS=$(STEPS) \
		experiments/standalone_seeds.sh 0 runs/train-seeds 0 2 4 ) & p0=$$!; \
	( HPARAMS=skills STEPS=$(SKILL_STEPS) \
		experiments/standalone_seeds.sh 1 runs/skills-seeds 1 3 && \
	HPARAMS=$(HPARAMS_DAGGER) STEPS=$(STEPS) \
		experiments/standalone_seeds.sh 1 runs/train-seeds 1 3 ) & p1=$$!; \
	status=0; wait $$p0 || status=1; wait $$p1 || status=1; [ $$status = 0 ]
	@( for s in 0 2 4; do $(call PIN,0) $(BIN)/gdqn-jax skill-values runs/skills-seeds/seed-$$s && \
		$(call PIN,0) $(BIN)/python experiments/skills.py report runs/skills-seeds/seed-$$s \
			--direct runs/train-seeds/seed-$$s > /dev/null || exit 1; done ) & p0=$$!; \
	( for s in 1 3; do $(call PIN,1) $(BIN)/gdqn-jax skill-values runs/skills-seeds/seed-$$s && \
		$(call PIN,1) $(BIN)/python experiments/skills.py report runs/skills-seeds/seed-$$s \
			--direct runs/train-seeds/seed-$$s > /dev/null || exit 1; done ) & p1=$$!; \
	status=0; wait $$p0 || status=1; wait $$p1 || status=1; [ $$status = 0 ]
	$(BIN)/python experiments/skills.py table runs/skills-seeds/seed-*/report/report.json

sb3-her: $(STAMP)
	$(BIN)/python experiments/sb3_her.py

# The narrow aim flown by the teacher's own controller (docs/notes/learning-study.md, round 9):
# the aim network is fitted when the run starts and then frozen, so one chunk holds the policy;
# its controller (play --controller) is then scored on the validation, evaluation and beyond sets
# with the teacher alone beside it. It equals its own teacher, the narrow-margin one (0.9857
# against 0.9863). The run ships and scores that controller (network.policy=aim_controller).
HPARAMS_NARROW_AIM ?= narrow_aim
train-narrow-aim: $(STAMP)
	@if [ ! -f runs/train-narrow-aim/checkpoint.msgpack ]; then \
		$(BIN)/gdqn-jax train --hparams $(HPARAMS_NARROW_AIM) --total-steps 80000 \
			--set chunk_steps=80000 --out runs/train-narrow-aim --no-gif $(ARGS); \
	fi
	$(BIN)/python experiments/study.py score --controllers-only runs/train-narrow-aim \
		--out runs/train-narrow-aim/controller.json

train-beyond: train-narrow-aim  # the earlier name of the narrow aim's target

# The advice recipe (rounds 3-5): the teacher's action is an input, so the policy consults the
# teacher at run time. 0.95 of the oracle by 120-160k env steps on the validation curve, level
# at 0.97 from 240k; 400k is 2.5 times the slower seed's figure.
HPARAMS_ADVICE ?= advice
train-advice: $(STAMP)
	@if [ -f runs/train-advice/checkpoint.msgpack ]; then \
		$(BIN)/gdqn-jax train --resume runs/train-advice $(ARGS); \
	else \
		$(BIN)/gdqn-jax train --hparams $(HPARAMS_ADVICE) --total-steps 400000 \
			--set chunk_steps=40000 --out runs/train-advice $(ARGS); \
	fi

# Algorithm 1 as the paper states it, with the CLI's defaults (`gdqn-jax train`).
train-paper: $(STAMP)
	@if [ -f runs/train-paper/checkpoint.msgpack ]; then \
		$(BIN)/gdqn-jax train --resume runs/train-paper $(ARGS); \
	else \
		$(BIN)/gdqn-jax train --out runs/train-paper $(ARGS); \
	fi

striker: train-advice  # the earlier name of the advice recipe's target

# The task family (docs/tasks.md). oracle-tasks plans the shipped oracle files of the moving and
# randomized tasks (64 validation and 64 evaluation episodes each; about half an hour on one
# core). task-table scores the nominal-model teachers (and runs/train's copy, where one is) on
# every task's shipped episodes of SPLIT; robustness draws their curves (docs/robustness.png).
SPLIT ?= eval
COPY := $(if $(wildcard runs/train/checkpoint.msgpack),--policy dagger=runs/train)
oracle-tasks: $(STAMP)
	for t in moving randomized; do for s in validation eval; do \
		$(BIN)/python -m gdqn_jax.oracle.episodes --task $$t --split $$s --num 64 \
			--keep-better gdqn_jax/oracle/data/tasks/paper_$${t}_$${s}.json || exit 1; \
	done; done

TEACHERS := --policy aimed --policy intercept --policy privileged
task-table: $(STAMP)
	$(BIN)/python -m gdqn_jax.robustness --table $(SPLIT) $(TEACHERS) $(COPY) \
		--out results/task-table-$(SPLIT).json

# The RL striker of the randomized task: the paper's GDQN learning from the reward with 5-step
# targets (chosen on the validation episodes; its defaults otherwise, 300,000 env steps, about
# 2 minutes), then the task table with the teachers, runs/train's DAgger copy (where one is)
# and the oracle as rows. docs/tasks-results.md says how far it is from the targets.
train-robust: $(STAMP)
	@if [ -f runs/train-robust/checkpoint.msgpack ]; then \
		$(BIN)/gdqn-jax train --resume runs/train-robust $(ARGS); \
	else \
		$(BIN)/gdqn-jax train --task randomized --set n_step=5 --out runs/train-robust \
			--no-gif $(ARGS); \
	fi
	$(BIN)/python -m gdqn_jax.robustness --table $(SPLIT) $(TEACHERS) $(COPY) \
		--policy gdqn=runs/train-robust --out runs/train-robust/task-table-$(SPLIT).json

# The oracle's searches of the 14 points are cached in docs/data/robustness.json (32 minutes of
# one core to redo: drop --oracle).
robustness: $(STAMP)
	$(BIN)/python -m gdqn_jax.robustness --num 16 $(TEACHERS) $(COPY) \
		--oracle docs/data/robustness.json --out results/robustness.json \
		--figure docs/robustness.png

demo: $(STAMP)
	$(BIN)/python experiments/demo_teacher.py --out runs/demo

# Two workers (one per core of the machines CI runs on), whole files per worker so that a
# file's module fixtures compile once.
test: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist loadfile

# Whole runs through the command line, tests that start other processes, and the equalities of
# two whole trainer programs (at -O1): the tier that costs most of the compile time, kept out of
# the fast suite so that it stays near 150 s on 2 cores. CI runs it after `make test`.
test-integration: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist loadfile -m "integration and not slow"

# The learning checks run long programs, not many small ones: under XLA's default emitters, the
# ones a user's run gets (the fast suite's legacy emitters compile quicker but run the striker's
# chunk slower and give other bits; tests/conftest.py).
test-slow: $(STAMP)
	GDQN_TEST_XLA_EMITTERS=default $(BIN)/python -m pytest -q -m slow

lint: $(STAMP)
	$(BIN)/ruff check .

bench: $(STAMP)
	$(BIN)/gdqn-jax bench --out results/bench.json $(ARGS)

fig-ddqn: $(STAMP)
	$(REPRO) run fig-ddqn
	$(REPRO) plot fig-ddqn

fig-all: $(STAMP)
	$(REPRO) run fig-all
	$(REPRO) plot fig-all

ablations: $(STAMP)
	$(REPRO) run ablations ablations-striker ablations-standalone
	$(REPRO) plot ablations ablations-striker ablations-standalone

sweep: $(STAMP)
	$(REPRO) run sweep-$(SWEEP)
	$(REPRO) plot sweep-$(SWEEP)

# Re-draw every figure and the summary from the results folders (no training).
figures: $(STAMP)
	$(REPRO) plot fig-ddqn fig-all ablations ablations-striker ablations-standalone sweep-$(SWEEP)
	$(REPRO) summary

summary: $(STAMP)
	$(REPRO) summary

plan: $(STAMP)
	$(REPRO) plan fig-ddqn fig-all ablations ablations-striker ablations-standalone sweep-$(SWEEP)

# One recipe rather than prerequisites, so `make -j` never trains two programs at once.
reproduce: $(STAMP)
	$(REPRO) run fig-ddqn fig-all ablations ablations-striker ablations-standalone sweep-$(SWEEP)
	$(REPRO) plot fig-ddqn fig-all ablations ablations-striker ablations-standalone sweep-$(SWEEP)
	$(REPRO) summary

clean:
	rm -rf $(VENV) runs
