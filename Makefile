# rps_calib: every target that needs the workspace sets it up first (scripts/setup.sh is
# idempotent: a second run takes seconds).
#
#   make setup            .venv + pinned dependencies + colcon build
#   make build            colcon build only (after one `make setup`)
#   make test             setup, then pytest (flake8 lint included: test/test_lint.py)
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

.PHONY: setup build test lint demo bench clean

setup:
	@$(ROOT)/scripts/setup.sh

build:
	@$(ROOT)/scripts/setup.sh --build

# pytest exits 5 when it collected no tests; its exit status is also written to
# $(PYTEST_RC_FILE) when that is set (.ci/run reads it, since make's own status is 2).
test: setup
	@$(ENV); cd $(ROOT); rc=0; python -m pytest $(PYTEST_ARGS) || rc=$$?; \
	if [ -n "$(PYTEST_RC_FILE)" ]; then echo $$rc > "$(PYTEST_RC_FILE)"; fi; \
	if [ $$rc -eq 5 ]; then echo 'make test: pytest collected no tests (exit 5)' >&2; fi; \
	exit $$rc

lint: setup
	@$(ENV); cd $(ROOT) && flake8 $(LINT_PATHS)

# `rps-calib demo` is the lead's; until it exists, the demo is the two-process DDS
# exchange (a service call and an action goal with feedback between two processes).
demo: setup
	@$(ENV); cd $(ROOT); rc=0; \
	python -c 'import sys; from rps_calib.cli import main; sys.exit(0 if "demo" in main.commands else 3)' || rc=$$?; \
	if [ $$rc -eq 0 ]; then rps-calib demo $(ARGS); \
	elif [ $$rc -eq 3 ]; then \
	  echo 'make demo: `rps-calib demo` does not exist yet; running the two-process DDS exchange'; \
	  python test/dds_peer.py exchange; \
	else exit $$rc; fi

bench: setup
	@$(ENV); cd $(ROOT); shopt -s nullglob; rc=0; files=(bench/bench_*.py); \
	if [ $${#files[@]} -eq 0 ]; then echo 'make bench: no bench/bench_*.py yet'; fi; \
	for f in "$${files[@]}"; do echo "== $$f"; python "$$f" || { echo "FAILED: $$f" >&2; rc=1; }; done; \
	exit $$rc

clean:
	rm -rf $(ROOT)/build $(ROOT)/install $(ROOT)/log
