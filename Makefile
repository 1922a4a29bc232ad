# Every target installs what it needs: CI runs `make test` in a fresh clone.
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

# The lock of exact versions that `make install` (hence test, repro, .ci/run) installs:
# requirements.lock, pip-tools' hashed requirements format, refreshed by `make lock`.
# Why this format and not uv.lock or pylock.toml: uv does not look in this machine's wheel
# folder (pip's find-links) and would fetch a CUDA torch of several GB; `pip lock`'s
# pylock.toml records each file's URL (here file:///opt/pypi/files/..., paths of this
# machine) and pip installs it only as an experiment. A hashed requirements file names no URL:
# pip finds each file on whatever index the machine has and refuses any whose sha256
# differs. torch is the local CPU build (2.13.0+cpu, one file, /opt/wheels): its hash is that
# file's; a machine without that file cannot install the lock (PyPI's Linux torch wheels are
# CUDA builds).
LOCK := requirements.lock
TORCH := 2.13.0
PIP_VERSION := 26.3.1
PIP_TOOLS_VERSION := 7.6.2
# pip-compile lives in its own venv: in .venv its packages would be installed but not locked.
LOCK_TOOLS := build/lock-tools
# `make lock` keeps the pins that still satisfy pyproject.toml; LOCK_ARGS=--upgrade takes the
# newest releases its ranges allow (LOCK_ARGS='--upgrade-package numpy' one package).
LOCK_ARGS ?=

# Debian packages the tests need: the AVR toolchain for firmware/, simavr + libelf + pkg-config
# for its harness (`pkg-config simavr` fails without libelf-dev), make and a C compiler;
# chromium for the headless-browser check of `dvc plots show` (tests/test_dvc_plots.py).
DEBS ?= gcc-avr avr-libc binutils-avr simavr libsimavr-dev libelf-dev pkg-config make gcc chromium

# Tests and stages call `python`/`dvc` as subprocesses: they must resolve to the venv.
RUN_ENV := PATH="$(abspath $(VENV))/bin:$$PATH" DVC_NO_ANALYTICS=1
# pygame must never try to open a window or a sound card on a headless machine.
TEST_ENV := $(RUN_ENV) SDL_VIDEODRIVER=dummy SDL_AUDIODRIVER=dummy

.PHONY: install lock repro test debs bench lint clean rehearsal thesis-budget holding-sweep

install: $(STAMP)

# The C kernels are compiled by the install: a changed source installs again.
KERNELS := $(wildcard pipeline/*/kernel.c pipeline/*/kernel.h pipeline/*/_kernel_build.py)

# Every dependency at its locked version, each file checked against the lock's sha256
# (--no-deps: the lock is the whole closure, nothing is resolved here); then the project
# itself, built with the locked setuptools and cffi (no build isolation, so nothing unlocked
# comes in). Every locked release installs from a wheel here; one that came as an sdist only
# would have its build-only dependencies unchecked (pip's isolated build environment).
$(STAMP): pyproject.toml setup.py $(LOCK) $(KERNELS)
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install --quiet pip==$(PIP_VERSION)
	$(PY) -m pip install --require-hashes --no-deps -r $(LOCK)
	$(PY) -m pip install --no-deps --no-build-isolation -e .
	$(PY) -m pip check
	touch $@

# Resolves pyproject.toml's ranges (with the test extra) for this Python into $(LOCK), every
# file's sha256 included; torch is held at the local CPU build. Minutes: it asks the index
# for the hashes of every file of every pinned release.
lock:
	test -x $(LOCK_TOOLS)/bin/pip-compile || { python3 -m venv $(LOCK_TOOLS) && \
	  $(LOCK_TOOLS)/bin/pip install --quiet pip==$(PIP_VERSION) pip-tools==$(PIP_TOOLS_VERSION); }
	mkdir -p build && echo 'torch==$(TORCH)' > build/lock-constraints.txt
	$(LOCK_TOOLS)/bin/pip-compile --quiet --extra test --generate-hashes --allow-unsafe \
	  --strip-extras --no-emit-index-url --no-emit-find-links \
	  --constraint build/lock-constraints.txt $(LOCK_ARGS) --output-file $(LOCK) pyproject.toml

# Says up front what the README's commands after it need that `dvc repro` does not make,
# then runs the pipeline. Each stage records its provenance in datasets/provenance/ and says
# in one line if the installed packages are not the lock's.
repro: $(STAMP)
	@command -v avr-gcc >/dev/null && pkg-config --exists simavr 2>/dev/null \
	  || echo "make repro: 'rig control/status --actuator simavr' (README) need the AVR toolchain and simavr: run 'make debs' (apt, as root)"
	@test -d reports/bench \
	  || echo "make repro: reports/bench/*.json (README 'Reading the results') come from 'make bench', not from dvc repro"
	@test -f reports/rehearsal.json \
	  || echo "make repro: the report's dress rehearsal comes from 'make rehearsal' (tens of minutes)"
	$(RUN_ENV) $(VENV)/bin/dvc repro

# Installs only what is missing, so that a machine that has everything never needs apt.
debs:
ifneq ($(strip $(DEBS)),)
	@missing=""; \
	for p in $(DEBS); do \
	  dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q 'install ok installed' \
	    || missing="$$missing $$p"; \
	done; \
	if [ -n "$$missing" ]; then \
	  echo "installing Debian packages:$$missing"; \
	  apt-get update && DEBIAN_FRONTEND=noninteractive apt-get install -y $$missing; \
	fi
endif

# pytest exits 5 when it collected nothing; that must fail loudly, not look like a pass.
test: $(STAMP) debs
	@rc=0; $(TEST_ENV) $(PY) -m pytest -n auto $(PYTEST_ARGS) || rc=$$?; \
	if [ $$rc -eq 5 ]; then echo "make test: pytest collected no tests (exit 5)"; fi; \
	exit $$rc

# The real-machine workflow through the rig CLI, the simulator standing in for the machine
# (rendered camera, firmware in simavr): README "On a real machine". Writes
# reports/rehearsal.json; its workspace is build/rehearsal. Tens of minutes on 2 cores.
rehearsal: $(STAMP) debs
	$(TEST_ENV) $(PY) -m rig.rehearsal $(REHEARSAL_ARGS)

# Chapter 3 at the thesis' budgets, every seed, the thesis' setup and the holding-cost
# ablation: reports/thesis-budget/rl_*/<setup>_seed<N>.json (git-tracked), read by the report.
# Hours on 2 cores; stopped, it resumes where it was (finished runs are kept).
thesis-budget: $(STAMP)
	$(RUN_ENV) $(PY) -m pipeline.rl.campaign run $(CAMPAIGN_ARGS)

# The small sweep that chose rl.holding_cost: reports/thesis-budget/holding_sweep.json.
holding-sweep: $(STAMP)
	$(RUN_ENV) $(PY) -m pipeline.rl.campaign sweep $(CAMPAIGN_ARGS)

bench: $(STAMP)
	$(RUN_ENV) $(PY) -m pipeline.bench

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

# Keeps the venv (slow to rebuild) and DVC's outputs (`dvc` owns those).
clean:
	rm -rf build *.egg-info .pytest_cache .ruff_cache reports/bench
	find . -path ./$(VENV) -prune -o -name __pycache__ -type d -exec rm -rf {} +
