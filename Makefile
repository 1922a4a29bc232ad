# Every target installs what it needs: CI runs `make test` in a fresh clone.
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

# Debian packages the tests need: the AVR toolchain for firmware/, simavr + libelf + pkg-config
# for its harness (`pkg-config simavr` fails without libelf-dev), make and a C compiler;
# chromium for the headless-browser check of `dvc plots show` (tests/test_dvc_plots.py).
DEBS ?= gcc-avr avr-libc binutils-avr simavr libsimavr-dev libelf-dev pkg-config make gcc chromium

# Tests and stages call `python`/`dvc` as subprocesses: they must resolve to the venv.
RUN_ENV := PATH="$(abspath $(VENV))/bin:$$PATH" DVC_NO_ANALYTICS=1
# pygame must never try to open a window or a sound card on a headless machine.
TEST_ENV := $(RUN_ENV) SDL_VIDEODRIVER=dummy SDL_AUDIODRIVER=dummy

.PHONY: install repro test debs bench lint clean rehearsal thesis-budget holding-sweep

install: $(STAMP)

# The C kernels are compiled by the install: a changed source installs again.
KERNELS := $(wildcard pipeline/*/kernel.c pipeline/*/kernel.h pipeline/*/_kernel_build.py)

# torch==2.13.0 goes in first and pinned: that CPU wheel lies on this machine's disk, while
# letting the project's range pick torch would download a CUDA build of several GB.
$(STAMP): pyproject.toml setup.py $(KERNELS)
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install --upgrade pip
	$(PY) -m pip install torch==2.13.0
	$(PY) -m pip install -e '.[test]'
	touch $@

repro: $(STAMP)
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
