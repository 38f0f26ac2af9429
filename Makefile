# One entry point for users and CI. Every target creates the environment first if needed.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup demo test check clean system-deps

setup: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/aerial-avatar-demo

test: $(STAMP) system-deps
	$(BIN)/python -m pytest

check: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy

# The network-namespace tests and aerial-avatar-netns need `ip` (Debian package iproute2).
# As root (CI) it is installed when missing; otherwise those tests are skipped and say why.
system-deps:
	@command -v ip >/dev/null 2>&1 || { \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	    apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q iproute2; \
	  else echo "note: 'ip' (iproute2) missing and not root: the network-namespace tests will be skipped"; fi; }

clean:
	rm -rf $(VENV) demo-output netns-output .pytest_cache .mypy_cache .ruff_cache
