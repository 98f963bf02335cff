# Two commands: `make run` (dashboard + in-process simulator) and `make test`.
# Both bootstrap .venv on a fresh machine first.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp

.PHONY: run test bench lint browser mcap-ts clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	# MAVProxy is an independent ground station for the MAVLink tests; its own
	# dependency list pulls a GUI stack we do not need, hence --no-deps.
	$(PY) -m pip install -q --no-deps 'MAVProxy>=1.8.70,<1.9'
	# Compile the numba kernels once now (about a minute), not in the first dashboard's start-up.
	$(PY) -m sim.warmup
	touch $(STAMP)

# Debian chromium for the browser tests (installed when root and missing; never a browser download).
browser:
	@command -v chromium >/dev/null 2>&1 || { [ "$$(id -u)" = 0 ] && \
	  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium) || \
	  echo "chromium not installed: browser tests will be skipped"; }

# Foxglove's TypeScript MCAP reader (@mcap/core, pinned by tools/mcap-ts/package-lock.json) for the recording
# tests; without npm, or if npm ci fails, those tests skip and say why.
MCAP_TS := tools/mcap-ts/node_modules/.package-lock.json
$(MCAP_TS): tools/mcap-ts/package-lock.json
	@if command -v npm >/dev/null 2>&1; then \
	  npm ci --prefix tools/mcap-ts --no-audit --no-fund --loglevel=error && touch $@ || \
	  echo "npm ci in tools/mcap-ts failed: the TypeScript MCAP reader tests will be skipped"; \
	else echo "npm not found: the TypeScript MCAP reader tests will be skipped"; fi

mcap-ts: $(MCAP_TS)

run: $(STAMP)
	$(VENV)/bin/boxfish

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy

test: $(STAMP) browser mcap-ts lint
	$(VENV)/bin/python -m pytest -q -rs

bench: $(STAMP)
	$(PY) -m benchmarks

clean:
	rm -rf $(VENV) build *.egg-info
