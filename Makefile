# Entry points: `make run` (the quick reproduction of the paper), `make test` (every test),
# `make test-fast` (the tests that step no simulator) and `make lint` (ruff, and the import
# layers of the stages). Each creates .venv and installs everything the project needs, system
# packages and the dev tools included.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
PROFILE ?= quick
OUT ?= results/$(PROFILE)

export MUJOCO_GL ?= osmesa
export PYOPENGL_PLATFORM ?= osmesa

.PHONY: run test test-fast install system lint bench clean

run: $(STAMP)
	$(BIN)/demoformer reproduce --profile $(PROFILE) --out $(OUT)

# Tests run on pytest-xdist, one test process a core (pyproject.toml's addopts; `-n 0` runs
# them serially): on the idle 2-core machine the suite took 80-91 s against 266 s serially
# before, and the not-sim tests 18-19 s against 27 s (docs/development.md).
test: $(STAMP)
	$(BIN)/python -m pytest -q tests

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m "not sim" tests

install: $(STAMP)

# libosmesa6: MuJoCo's software renderer for videos on a machine without a GPU.
system:
	@if ! ldconfig -p | grep -q libOSMesa; then \
		if command -v apt-get >/dev/null; then \
			SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
			$$SUDO apt-get update -qq && $$SUDO apt-get install -y -qq libosmesa6 >/dev/null; \
		else echo "install libosmesa6 (OSMesa) with your system's package manager"; fi; \
	fi

$(STAMP): pyproject.toml | system
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e ".[ray,dev]"
	touch $(STAMP)

# ruff (style, imports sorted, formatting) and lint-imports (pyproject.toml's contracts: the
# stages import only downwards, no import cycle inside a package).
lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks examples studies
	$(BIN)/ruff format --check src tests benchmarks examples studies
	$(BIN)/lint-imports

bench: $(STAMP)
	for b in benchmarks/*.py; do $(BIN)/python $$b; done

clean:
	rm -rf $(VENV) results
