# The README's two commands: `make demo` and `make test`. Both set up first.
SHELL := /bin/bash
.DEFAULT_GOAL := help
FULL ?= 0

.PHONY: help setup test lint demo clean

help:
	@echo "make demo   set up, then run the main job (FULL=1 for the paper's full sweep)"
	@echo "make test   set up, then ruff, mypy and pytest"
	@echo "make setup  the venv, pinned packages, wheel fix-ups and the colcon build"
	@echo "make clean  remove the venv and the build outputs"

setup:
	@bash tools/setup.sh

test: setup
	@bash tools/run_tests.sh

lint: setup
	@bash tools/run_tests.sh --lint-only

demo: setup
	@FULL=$(FULL) bash tools/demo.sh

clean:
	rm -rf .venv sbj_ws/build sbj_ws/install sbj_ws/log sbj_ws/log-build.txt
