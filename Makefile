# rps_calib: every target that needs the workspace sets it up first (scripts/setup.sh is
# idempotent: a second run takes seconds).
#
#   make setup            .venv + pinned dependencies + colcon build
#   make build            colcon build only (after one `make setup`)
#   make test             setup, then pytest (flake8 lint included: test/test_lint.py);
#                         any failure fails, "no tests collected" included
#   make test-random      the same in a shuffled order (pytest-randomly)
#   make lint             flake8 only
#   make demo ARGS=...    setup, then `rps-calib demo $(ARGS)`
#   make bench            setup, then every bench/bench_*.py
#
# Everything runs under env.sh (venv + install on the paths, DDS on loopback).

SHELL := /bin/bash
ROOT := $(abspath $(dir $(lastword $(MAKEFILE_LIST))))
ENV := set +u; source $(ROOT)/env.sh
ARGS ?=
PYTEST_ARGS ?=
LINT_PATHS := rps_calib test bench

.PHONY: setup build test test-random lint demo bench clean

setup:
	@$(ROOT)/scripts/setup.sh

build:
	@$(ROOT)/scripts/setup.sh --build

# Any pytest exit status but 0 fails, 5 ("no tests collected") included. The order is fixed
# (-p no:randomly); `make test-random` shuffles it (pytest-randomly, seed printed).
test: setup
	@$(ENV); cd $(ROOT) && python -m pytest -p no:randomly $(PYTEST_ARGS)

test-random: setup
	@$(ENV); cd $(ROOT) && python -m pytest $(PYTEST_ARGS)

lint: setup
	@$(ENV); cd $(ROOT) && flake8 $(LINT_PATHS)

demo: setup
	@$(ENV); cd $(ROOT) && rps-calib demo $(ARGS)

bench: setup
	@$(ENV); cd $(ROOT); rc=0; \
	for f in bench/bench_*.py; do echo "== $$f"; python "$$f" || { echo "FAILED: $$f" >&2; rc=1; }; done; \
	exit $$rc

clean:
	rm -rf $(ROOT)/build $(ROOT)/install $(ROOT)/log
