# The two commands of the README: `make run` (the main job on the embedded default) and `make test`.
VENV ?= .venv
BIN := $(VENV)/bin
DATA ?= vgpi-data

.PHONY: setup run reproduce tables test test-all lint format bench

setup:
	@bash scripts/setup.sh

run: setup
	$(BIN)/vgpi build --out $(DATA)/vgpi-sim
	$(BIN)/vgpi validate $(DATA)/vgpi-sim
	$(BIN)/vgpi info $(DATA)/vgpi-sim
	$(BIN)/vgpi reproduce --quick --data $(DATA)/vgpi-sim --out vgpi-reproduce-quick

reproduce: setup
	$(BIN)/vgpi reproduce --seeds 0,1,2 --data $(DATA)/vgpi-sim --out vgpi-reproduce

tables: reproduce
	$(BIN)/python scripts/readme_tables.py vgpi-reproduce README.md

test: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/python -m pytest -q

test-all: setup
	$(BIN)/python -m pytest -q -m ""

lint: setup
	$(BIN)/ruff check .

format: setup
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

bench: setup
	$(BIN)/python benchmarks/bench_build.py
	$(BIN)/python benchmarks/bench_sim.py
	$(BIN)/python benchmarks/bench_generate.py
	$(BIN)/python benchmarks/bench_eval.py
