# One entry point for users and CI. Every target creates the environment first if needed.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup demo test check clean system-deps screenshot web-deps node-deps

setup: $(STAMP) web-deps

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev,peers]'
	$(BIN)/python -m sim_host.compiled
	touch $(STAMP)

demo: setup
	$(BIN)/python -m sim_host.compiled
	$(BIN)/aerial-avatar-demo

test: setup system-deps
	$(BIN)/python -m sim_host.compiled
	$(BIN)/python -m pytest

# The pilot's page's npm packages (three.js, urdf-loader, msgpack, the controller models; and, for
# the tests and the headset benchmark, IWER and playwright-core), pinned by package-lock.json and
# served by operator-host from node_modules. Playwright never downloads a browser: the tests drive
# Debian's /usr/bin/chromium. Without npm (and not root) operator-host serves its status page only.
web-deps: node-deps
	@if command -v npm >/dev/null 2>&1; then \
	  if [ ! -f node_modules/.package-lock.json ] || [ package-lock.json -nt node_modules/.package-lock.json ]; then \
	    PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD=1 npm ci --no-audit --no-fund --loglevel=error; \
	  fi; \
	else echo "note: npm is missing: the headset page falls back to its status view, the WebXR tests skip"; fi

# Node.js and npm from Debian when missing (as root; otherwise web-deps says what is missing).
node-deps:
	@if ! command -v npm >/dev/null 2>&1 && [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	  apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends nodejs npm; \
	fi

# Screenshots of the demo's recording, rendered by a headless Rerun viewer (software Vulkan), and of
# the pilot's page: a headset frame of each viewpoint (emulated Quest 3) and the flat view.
screenshot: setup system-deps
	test -f demo-output/demo.rrd || $(BIN)/aerial-avatar-demo
	$(BIN)/avatar-screenshot demo-output/demo.rrd --out demo-output/screenshots --at 0.4
	$(BIN)/teleop-bench headset --duration 2 --screenshots demo-output/screenshots

check: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy

# Debian packages the tests need: iproute2 (`ip`, for the network-namespace tests), software
# Vulkan (mesa-vulkan-drivers, libvulkan1) so the Rerun viewer renders headless for screenshots,
# chromium (+ node and npm when missing) for the WebXR page test with an emulated headset, and tmux
# for the terminal pilot test (a real terminal, driven with send-keys).
# As root (CI) the missing ones are installed; otherwise the tests that need them say why they skip.
SYSTEM_PACKAGES := iproute2 mesa-vulkan-drivers libvulkan1 chromium tmux
system-deps:
	@missing=$$(for p in $(SYSTEM_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || echo $$p; done); \
	command -v node >/dev/null 2>&1 || missing="$$missing nodejs"; \
	command -v npm >/dev/null 2>&1 || missing="$$missing npm"; \
	missing=$$(echo $$missing); \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	    apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends $$missing; \
	  else echo "note: missing Debian packages ($$missing) and not root: the tests that need them will skip"; fi; \
	fi

clean:
	rm -rf $(VENV) node_modules demo-output netns-output .pytest_cache .mypy_cache .ruff_cache
