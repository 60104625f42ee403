# `make run` runs the quick sweep and its report, `make test` the whole test suite (`make test-fast`: the unit tier),
# `make reproduce` the paper's grid into results/paper and its report into docs/reproduction/ (committed; resumable:
# RUN_ARGS=--restart starts afresh); all set the workspace up first.
# The set-up steps run only when their inputs changed, so a no-change set-up is a no-op.
SHELL := /bin/bash
.SHELLFLAGS := -euo pipefail -c
.DEFAULT_GOAL := run

export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST

VENV := .venv
PYTHON := $(VENV)/bin/python
ENV := source scripts/ros-env.sh
# The stamp's name carries the lock's hash: it exists iff this lock content is installed, so a
# touched but unchanged lock (checkout, clone) triggers neither pip nor a rebuild.
LOCK_STAMP := $(VENV)/requirements-$(shell sha256sum requirements.lock | cut -c1-16).stamp
BUILD_STAMP := install/colcon-build.stamp
WRAPPERS := $(VENV)/bin/vs-orchestrate $(VENV)/bin/vs-bag
# Files and directories (a directory's mtime catches added and removed files) under src/.
SRC := $(shell find src \( -name __pycache__ -o -name '*.egg-info' -o -name .pytest_cache \) -prune -o -print)
PYTEST_ARGS ?=
# Extra `vs-orchestrate sweep` flags for `make run` and `make reproduce`, e.g. RUN_ARGS=--restart after changing configs/quick.yaml.
RUN_ARGS ?=

.PHONY: setup run reproduce test test-fast bench lock clean distclean

setup: $(BUILD_STAMP) $(WRAPPERS)

run: setup
	$(VENV)/bin/vs-orchestrate sweep --config configs/quick.yaml --out results/quick $(RUN_ARGS)

# The paper's grid (configs/paper.yaml) and its report, published where the repository keeps it; the full report
# with the atlas: `vs-orchestrate report results/paper`.
reproduce: setup
	$(VENV)/bin/vs-orchestrate sweep --config configs/paper.yaml --out results/paper --no-report $(RUN_ARGS)
	$(VENV)/bin/vs-orchestrate report results/paper --publish docs/reproduction

test: setup
	$(ENV) && python -m pytest -q tests $(PYTEST_ARGS)

test-fast: setup
	$(ENV) && python -m pytest -q -m unit -n 2 tests $(PYTEST_ARGS)

bench: setup
	@$(ENV) && shopt -s nullglob && files=(benchmarks/*.py) && \
	if [ $${#files[@]} -eq 0 ]; then echo "no benchmarks in benchmarks/"; fi && \
	for f in "$${files[@]}"; do echo "== $$f"; python "$$f"; done

$(PYTHON):
	@if command -v python3.11 >/dev/null; then py=python3.11; else py=python3; fi; \
	echo "creating $(VENV) with $$py"; "$$py" -m venv $(VENV)

# The machine's pip config names a local index that lacks most packages: drop pip's line for each.
$(LOCK_STAMP): | $(PYTHON)
	$(PYTHON) -m pip install -q --disable-pip-version-check -r requirements.lock 2>&1 \
	  | { grep -v "^WARNING: Location 'file:.*' is ignored" || true; }
	rm -f $(VENV)/requirements-*.stamp
	touch $@

# PYTHONDONTWRITEBYTECODE (set on this machine) only makes setuptools warn on every package.
$(BUILD_STAMP): $(LOCK_STAMP) colcon.meta $(SRC)
	VS_ENV_NO_INSTALL=1 $(ENV) && env -u PYTHONDONTWRITEBYTECODE colcon build --metas colcon.meta --base-paths src
	touch $@

define wrapper
	@printf '%s\n' '#!/usr/bin/env bash' \
	  '# Written by `make setup` (see the Makefile); environment from scripts/ros-env.sh.' \
	  'set -euo pipefail' \
	  'export VS_VENV="$(CURDIR)/$(VENV)"' \
	  'source "$(CURDIR)/scripts/ros-env.sh"' \
	  'exec "$$VS_VENV/bin/python" -m $(1) "$$@"' > $@
	@chmod +x $@
endef

$(VENV)/bin/vs-orchestrate: Makefile | $(PYTHON)
	$(call wrapper,vs_orchestrator.cli)

$(VENV)/bin/vs-bag: Makefile | $(PYTHON)
	$(call wrapper,vs_bag.cli)

# Re-pin the whole venv after changing requirements.in and installing it into .venv.
lock: | $(PYTHON)
	$(PYTHON) scripts/lock.py > requirements.lock.tmp && mv requirements.lock.tmp requirements.lock

clean:
	rm -rf build install log

distclean: clean
	rm -rf $(VENV) results
