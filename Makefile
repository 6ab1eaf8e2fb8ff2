PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
ARGS ?=

.PHONY: help install train test test-slow lint bench demo clean

help:
	@echo "make train      train GDQN on the paper preset (creates .venv on first use)"
	@echo "make test       the fast test suite"
	@echo "make test-slow  the learning checks (minutes)"
	@echo "make demo       the teacher striking from the three fixed layouts"
	@echo "make bench      the speed benchmarks"

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

# An interrupted `make train` resumes from its last checkpoint instead of starting over.
train: $(STAMP)
	@if [ -f runs/train/checkpoint.msgpack ]; then \
		$(BIN)/gdqn-jax train --resume runs/train $(ARGS); \
	else \
		$(BIN)/gdqn-jax train --out runs/train $(ARGS); \
	fi

demo: $(STAMP)
	$(BIN)/python experiments/demo_teacher.py --out runs/demo

test: $(STAMP)
	$(BIN)/python -m pytest -q

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -m slow

lint: $(STAMP)
	$(BIN)/ruff check .

bench: $(STAMP)
	$(BIN)/python experiments/bench_env.py

clean:
	rm -rf $(VENV) runs
