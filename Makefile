# The two set-up commands of the README: `make demo` and `make test`. Both install everything first.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
# Debian packages the Python wheels load at run time: open3d needs libusb; MuJoCo's offscreen
# renderer (twin report) needs EGL and Mesa's software rasteriser.
DEB_PACKAGES := libusb-1.0-0 libgl1 libegl1 libegl-mesa0 libgl1-mesa-dri libgomp1

.PHONY: setup system-deps demo test bench assets clean

setup: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml Makefile
	@$(MAKE) --no-print-directory system-deps
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	@# torch first: any other resolution of `torch` pulls a multi-GB CUDA build.
	$(BIN)/python -m pip install -q torch==2.13.0
	$(BIN)/python -m pip install -q -e '.[dev]'
	@touch $@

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
	$(BIN)/python -m pytest -q

# The bundled capture `twin reconstruct` and `twin demo` use when given none.
assets: setup
	$(BIN)/twin synth --category storage --parts 3 --seed 0 --out assets/demo_capture

bench: setup
	$(BIN)/python benchmarks/synth_timing.py

clean:
	rm -rf $(VENV) twin_out .pytest_cache
