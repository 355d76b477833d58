# homegrasp — the two commands of the README, plus test-fast / lint / check / bench / clean.
PYTHON_BOOT ?= python3
VENV        ?= .venv
PY          := $(VENV)/bin/python
HG          := $(VENV)/bin/homegrasp
STAMP       := $(VENV)/.installed

SPLIT    ?= train
PRESET   ?= default
OUT      ?= data
WORKERS  ?=
EXECUTOR ?= local
RAY_ADDRESS ?=
SEED     ?=
GRIPPER  ?=

RUN_FLAGS := --preset $(PRESET) --split $(SPLIT) --out $(OUT) --executor $(EXECUTOR)
ifneq ($(strip $(WORKERS)),)
RUN_FLAGS += --workers $(WORKERS)
endif
ifneq ($(strip $(RAY_ADDRESS)),)
RUN_FLAGS += --ray-address $(RAY_ADDRESS)
endif
ifneq ($(strip $(SEED)),)
RUN_FLAGS += --seed $(SEED)
endif
ifneq ($(strip $(GRIPPER)),)
RUN_FLAGS += --set gripper=$(GRIPPER)
endif

PROPOSER ?= oracle
EVAL_PRESET ?= sim-domestic
EVAL_OUT ?= eval

.PHONY: dataset evaluate test test-durations test-fast lint check bench clean venv

venv: $(STAMP)

# One pip pass (PyTorch is optional: it lets the suite train a tiny network on the loader, skipped
# without it; where it cannot be installed the second pass installs the rest). pip only unpacks
# (--no-compile); compileall then byte-compiles site-packages on every core (pip compiles one file
# after another: about a third of its time).
$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON_BOOT) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet --no-compile -e '.[test,torch]' || $(PY) -m pip install --quiet --no-compile -e '.[test]'
	$(PY) -m compileall -q -j 0 $$($(PY) -c 'import sysconfig; print(sysconfig.get_path("purelib"))') > /dev/null || true
	touch $(STAMP)

dataset: $(STAMP)
	$(HG) run $(RUN_FLAGS)

# Simulated grasping trials (README "Evaluation"): EVAL_PRESET=sim-tabletop|sim-domestic, PROPOSER=, EVAL_OUT=.
evaluate: $(STAMP)
	$(HG) evaluate --preset $(EVAL_PRESET) --proposer $(PROPOSER) --out $(EVAL_OUT) --executor $(EXECUTOR) \
	  $(if $(strip $(WORKERS)),--workers $(WORKERS)) $(if $(strip $(RAY_ADDRESS)),--ray-address $(RAY_ADDRESS)) \
	  $(if $(strip $(SEED)),--seed $(SEED))

# The whole suite on 2 xdist workers (PYTEST_WORKERS=0: in this process); tests that must not overlap
# share an xdist_group (pyproject.toml, [tool.pytest.ini_options]).
PYTEST_WORKERS ?= 2
# Python writes its bytecode cache (__pycache__, git-ignored) even where PYTHONDONTWRITEBYTECODE is set:
# every CLI subprocess, pool and Ray worker of the suite imports the package, and compiles it again without it.
test test-durations test-fast: export PYTHONDONTWRITEBYTECODE :=
PYTEST_XDIST := $(if $(filter 0,$(PYTEST_WORKERS)),,-n $(PYTEST_WORKERS) --dist loadgroup --no-loadscope-reorder)
test: $(STAMP)
	$(PY) -m pytest $(PYTEST_XDIST) -q -ra --durations=25 tests

# tests/durations.json: what each test took in this run (merged into the file), for the longest-first
# order of the work on the xdist workers (tests/conftest.py). Run it on a quiet machine and commit it.
test-durations: $(STAMP)
	HOMEGRASP_RECORD_DURATIONS=1 $(PY) -m pytest $(PYTEST_XDIST) -q -ra tests

# The fast tier: everything but the tests marked slow (README "Running"); it also checks that
# every module of the package was imported by the tests it ran (on any worker).
test-fast: $(STAMP)
	HOMEGRASP_FAST_TIER=1 $(PY) -m pytest $(PYTEST_XDIST) -q -ra -m "not slow" tests

# ruff (rules in pyproject.toml) on the code, tests and benchmarks; mypy on the package homegrasp,
# the real tree that the committed links homegrasp/<folder> -> ../<folder> make (README "Layout").
lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(PY) -m mypy -p homegrasp

check: $(STAMP)
	$(HG) check $(OUT) --stats

bench: $(STAMP)
	mkdir -p bench/results
	for b in bench/*.py; do grep -q '__main__' $$b || continue; echo "== $$b"; \
	  $(PY) $$b --out bench/results/$$(basename $$b .py).json || exit 1; done

# An object-store OUT (s3://...) is never deleted by `make clean`: only a local directory is.
clean:
	case "$(OUT)" in *://*) echo "not deleting the object-store root $(OUT)";; *) rm -rf $(OUT);; esac
	rm -rf bench/results .pytest_cache
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
