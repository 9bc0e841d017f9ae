# The two commands of the README: `make run` (the main job on the embedded default) and `make test`.
VENV ?= .venv
BIN := $(VENV)/bin
DATA ?= vgpi-data

.PHONY: setup run test test-all lint format bench

setup:
	@bash scripts/setup.sh

run: setup
	$(BIN)/python -m vgpi.testing $(DATA)/demo-release
	$(BIN)/vgpi build --source $(DATA)/demo-release --out $(DATA)/vgpi-demo
	$(BIN)/vgpi validate $(DATA)/vgpi-demo
	$(BIN)/vgpi info $(DATA)/vgpi-demo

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
