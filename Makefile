# The two set-up commands of the README: `make demo` and `make test`. Both install everything first.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
LOCK := requirements.lock
BUILD_LOCK := requirements-build.lock
# The lock targets one platform: CPython 3.11 on x86-64 Linux (glibc >= 2.36, Debian 12).
LOCK_PYTHON := 3.11
LOCK_PLATFORM := x86_64-manylinux_2_36
UV_VERSION := 0.13.15
LOCK_TOOL := build/lock-tool
TORCH_FIND_LINKS ?= /opt/wheels
UV_COMPILE := $(LOCK_TOOL)/bin/uv pip compile -q --generate-hashes --python-version $(LOCK_PYTHON) \
	--python-platform $(LOCK_PLATFORM) --find-links $(TORCH_FIND_LINKS) --no-emit-find-links \
	--custom-compile-command "make lock"
# Debian packages the Python wheels load at run time: open3d needs libusb; MuJoCo's offscreen
# renderer (twin report) needs EGL and Mesa's software rasteriser.
DEB_PACKAGES := libusb-1.0-0 libgl1 libegl1 libegl-mesa0 libgl1-mesa-dri libgomp1

.PHONY: setup lock system-deps demo test bench assets clean

setup: $(VENV)/.installed

# The venv is made anew from the lock files whenever they change, so `pip freeze` in it is exactly
# requirements.lock (plus the editable project). --no-deps: the lock already lists every
# transitive dependency; --require-hashes: a wheel whose bytes differ from the locked ones fails.
$(VENV)/.installed: $(LOCK) $(BUILD_LOCK) pyproject.toml Makefile
	@$(MAKE) --no-print-directory system-deps
	rm -rf $(VENV)
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --require-hashes --no-deps -r $(BUILD_LOCK)
	$(BIN)/python -m pip install -q --require-hashes --no-deps -r $(LOCK)
	$(BIN)/python -m pip install -q --no-deps --no-build-isolation -e .
	$(BIN)/python -m pip check
	@touch $@

# Refresh the lock files from pyproject.toml's ranges (a deliberate change: commit it only with a
# passing `make test`). uv runs from its own venv so it never enters .venv. torch's CPU wheel is
# looked up in TORCH_FIND_LINKS (a folder or an index page of wheels). setuptools (a run-time
# dependency of torch and dash) is pinned in the build lock only, beside pip and wheel: `pip freeze`
# never lists those three, so .venv's `pip freeze` is requirements.lock line for line.
lock:
	$(PYTHON) -m venv $(LOCK_TOOL)
	$(LOCK_TOOL)/bin/python -m pip install -q uv==$(UV_VERSION)
	$(UV_COMPILE) pyproject.toml --extra dev -c requirements-torch.txt --no-emit-package setuptools -o $(LOCK)
	$(UV_COMPILE) requirements-build.in -c $(LOCK) -o $(BUILD_LOCK)

system-deps:
	@if ! command -v dpkg >/dev/null 2>&1; then \
	  echo "not a Debian system: make sure these (or their equivalents) are installed: $(DEB_PACKAGES)"; exit 0; fi; \
	missing=""; for p in $(DEB_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ]; then \
	    echo "installing Debian packages:$$missing"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing >/dev/null; \
	  else \
	    echo "twin needs the Debian packages:$$missing -- run: sudo apt-get install -y$$missing" >&2; exit 1; \
	  fi; \
	fi

demo: setup
	$(BIN)/twin demo

test: setup
	$(BIN)/python -m pytest -q -n auto --dist worksteal

# The bundled capture `twin reconstruct` and `twin demo` use when given none.
assets: setup
	$(BIN)/twin synth --category storage --parts 3 --seed 0 --out assets/demo_capture

bench: setup
	$(BIN)/python benchmarks/synth_timing.py

clean:
	rm -rf $(VENV) twin_out .pytest_cache
