# Two commands on a fresh machine: `make demo` and `make test`. Each creates .venv and
# installs the package (with the fast, plot, usb, mujoco, study, app, lsl, switch, primitives
# and test extras) into it by itself.
PYTHON ?= python3
# Python may write its bytecode caches (__pycache__, ignored by git) whatever the caller's
# environment says: the suite starts about 40 Python processes (two workers, the CLI's
# children, a study's workers), and without the caches each one compiles the package again
# and each worker rewrites every test module again (pytest's collection: 10.5 s CPU against
# 3.5-4.2 s with them).
unexport PYTHONDONTWRITEBYTECODE
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
OUT ?= out/paper

.PHONY: demo test lint bench install browser screenshots clean

# The install also compiles the numba kernels into numba's cache (src/falconlfd/_warm.py: the
# app's warm-up, the other controllers, the impedance mode, the Cartesian model and the batch
# kinematics, on the simulator in virtual time), once, rather than in each test worker at the
# same time.
$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[fast,plot,usb,mujoco,study,app,lsl,switch,primitives,test]'
	$(PY) -c 'from falconlfd._warm import warm_kernels; warm_kernels()'
	$(PY) -m compileall -q src
	@# pytest's rewritten test modules (their bytecode cache), so that the workers of the first
	@# test run do not each rewrite every module (a collection: 10.5 s CPU with no bytecode caches, 3.5 s with them)
	$(PY) -m pytest --collect-only -q -p no:cacheprovider >/dev/null || true
	touch $(STAMP)

install: $(STAMP) browser

# Debian's chromium for the app's browser tests (Playwright drives it; its own browser download
# is not reachable). Idempotent: nothing happens when it is there; without apt (or root) the
# browser tests say what is missing (and fail in CI).
browser:
	@test -x /usr/bin/chromium || { command -v apt-get >/dev/null && \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; } || \
	  echo "warning: /usr/bin/chromium could not be installed; the app's browser tests need it"

# the app's screenshots in docs/screenshots (the browser tests, saving each screen)
screenshots: $(STAMP) browser
	FALCONLFD_SCREENSHOTS=docs/screenshots $(PY) -m pytest -q tests/test_app_browser.py

demo: $(STAMP)
	$(VENV)/bin/falconlfd experiment paper --out $(OUT) --force

lint: $(STAMP)
	$(VENV)/bin/ruff check src tests benchmarks

# the suite on pytest-xdist workers, one more than the cores this process may use (its CPU
# affinity; in-process on one core: tests/conftest.py); a module with an expensive module fixture stays on one worker
# (xdist_group). A single file or test: `$(PY) -m pytest tests/test_x.py` (no workers).
test: lint browser
	$(PY) -m pytest -q -n auto --dist loadgroup

bench: $(STAMP)
	$(PY) benchmarks/run.py

clean:
	rm -rf $(VENV) build src/*.egg-info .pytest_cache .ruff_cache
