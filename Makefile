# geotrack: `make demo` and `make test` set everything up from a fresh clone.
#
#   make demo       create .venv if needed, install, run the demo
#   make demo-live  the live loop on loopback: two sim-vehicles, sim-target, track (~1 min)
#   make test       create .venv if needed, install, run the test suite
#   make lint       ruff check + ruff format --check + mypy (geotrack/ and cli/)
#   make notebooks  execute the notebooks and store them with their outputs
#   make clean      remove caches, build outputs and demo outputs (keeps .venv)
#   make distclean  clean, and remove .venv
#
# The package is (re)installed only when pyproject.toml is newer than the
# stamp file, so repeated runs start at once. Tools run as `python -m ...` so
# that they never depend on the absolute paths in .venv/bin script headers.

SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.geotrack-installed
PYTEST_ARGS ?= -q --timeout=300 -n auto --dist worksteal

.PHONY: demo demo-live test lint notebooks clean distclean system-deps

demo: system-deps $(STAMP)
	$(BIN)/python -m geotrack_cli demo

# The README's loopback block: the simulators in the background, stopped when track ends.
LIVE_MAP := --buildings data/demo_city.geojson --dem data/demo_dem.tif
demo-live: system-deps $(STAMP)
	@set -e; G="$(BIN)/python -m geotrack_cli"; trap 'kill $$(jobs -p) 2>/dev/null || true' EXIT; \
	$$G sim-vehicle --link udpin:127.0.0.1:14551 --sysid 1 --start -119.04818,40.85002 \
	    --alt 1317 --heading 0 --speedup 10 >/dev/null & \
	$$G sim-vehicle --link udpin:127.0.0.1:14552 --sysid 2 --start -119.05174,40.85002 \
	    --alt 1317 --heading 180 --speedup 10 >/dev/null & \
	$$G sim-target $(LIVE_MAP) --to udp:127.0.0.1:14570 --unseen flag --max-range 400 \
	    --watch udpout:127.0.0.1:14551 --watch udpout:127.0.0.1:14552 --duration 400 \
	    --speedup 10 >/dev/null & \
	$$G track $(LIVE_MAP) --vehicle udpout:127.0.0.1:14551 --vehicle udpout:127.0.0.1:14552 \
	    --target-source udp:127.0.0.1:14570 --max-range 400 --speedup 10 --duration 300 \
	    --out geotrack-live

test: system-deps lint
	$(BIN)/python -m pytest $(PYTEST_ARGS)

notebooks: system-deps $(STAMP)
	$(BIN)/python notebooks/store_outputs.py

# mypy sees cli/ under its installed name, geotrack_cli, through a link in build/.
lint: $(STAMP)
	$(BIN)/python -m ruff check .
	$(BIN)/python -m ruff format --check .
	@mkdir -p build/mypy_path && ln -sfn ../../cli build/mypy_path/geotrack_cli
	$(BIN)/python -m mypy geotrack build/mypy_path/geotrack_cli

# (Re)create .venv when it is missing or its interpreter does not run.
$(STAMP): pyproject.toml
	@$(BIN)/python -c '' >/dev/null 2>&1 || { echo "$(PYTHON) -m venv --clear $(VENV)"; \
	  $(PYTHON) -m venv --clear $(VENV); }
	$(BIN)/python -m pip install -q -e '.[dev]'
	touch $(STAMP)

# open3d-cpu (Linux x86-64) needs Debian's libusb-1.0-0, the report's browser tests
# Debian's chromium. Install them when missing and we can (root + apt-get); otherwise
# say what to install and go on.
system-deps:
	@if [ "$$(uname -s)" != Linux ] \
	    || dpkg -s libusb-1.0-0 >/dev/null 2>&1 \
	    || ldconfig -p 2>/dev/null | grep -q 'libusb-1\.0'; then \
	  :; \
	elif command -v apt-get >/dev/null 2>&1 && [ "$$(id -u)" = 0 ]; then \
	  echo "Installing Debian package libusb-1.0-0 (needed by open3d-cpu)"; \
	  { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0; } \
	    || { echo "ERROR: apt-get could not install libusb-1.0-0; install it and re-run"; exit 1; }; \
	else \
	  echo "NOTE: open3d needs libusb-1.0; install it (Debian/Ubuntu: sudo apt-get install libusb-1.0-0)"; \
	fi
	@# The report's browser tests drive Debian's chromium (headless, SwiftShader WebGL) through
	@# Playwright for Python; Playwright never downloads a browser of its own here.
	@if [ "$$(uname -s)" != Linux ] || [ -x /usr/bin/chromium ]; then \
	  :; \
	elif command -v apt-get >/dev/null 2>&1 && [ "$$(id -u)" = 0 ]; then \
	  echo "Installing Debian package chromium (the report's browser tests)"; \
	  { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium; } \
	    || echo "NOTE: apt-get could not install chromium; the browser tests will be skipped"; \
	else \
	  echo "NOTE: no /usr/bin/chromium; the report's browser tests will be skipped (sudo apt-get install chromium)"; \
	fi

# README_OUTPUTS: what the README's (and docs/') example commands write (tests/test_readme.py).
README_OUTPUTS := city.glb city.glb.json demo-ardupilot demo-auto demo-plan demo-plan-again \
	demo-report eval-berlin fleet.tif fleet.tif.png fleet.html mc-20 \
	mc-1000 mc-ext mc-k2 mc-k3 mission.tif mission.tif.png mission.html my-evaluation \
	my-map.tif my-map.tif.png my-plan nyc nyc-again nyc-seed7 \
	nyc.tif nyc.tif.png sim sim-roads sim-shapes sim-short sim-track sim-two \
	sim.tif sim.tif.png visibility.tif visibility.tif.png visibility.html berlin \
	berlin-mesh trees two-targets convoy geotrack-live

clean:
	rm -rf .pytest_cache .ruff_cache .mypy_cache .hypothesis build dist *.egg-info geotrack-demo geotrack-live
	rm -rf $(README_OUTPUTS)
	find . -path ./$(VENV) -prune -o -name __pycache__ -type d -exec rm -rf {} +

distclean: clean
	rm -rf $(VENV)
