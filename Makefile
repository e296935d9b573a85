# One-command entry points for a fresh machine. Override TORCH for a GPU build:
#   make test TORCH="torch --index-url https://download.pytorch.org/whl/cu124"
PYTHON ?= python3
VENV ?= .venv
TORCH ?= torch==2.13.0
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: install test demo bench clean chromium docs

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q $(TORCH)
	$(PY) -m pip install -q -e ".[agent,test,datatools,browser-test,docs,ray,fit]"
	touch $(STAMP)

install: $(STAMP)

test: $(STAMP)
	$(PY) -m pytest tests

docs: $(STAMP)
	$(PY) -m mkdocs build --strict --site-dir out/site

demo: $(STAMP)
	$(PY) -m pap_agent.demo --out out/demo

bench: $(STAMP)
	$(PY) -m pip install -q -e ".[bench]"
	$(PY) benchmarks/run.py

# The browser test drives Debian's Chromium with Playwright (never `playwright install`, which downloads a browser).
chromium:
	@if command -v chromium >/dev/null 2>&1; then echo "chromium: $$(command -v chromium)"; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
		{ apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null && echo "chromium installed"; } \
			|| echo "chromium could not be installed: the browser tests will skip"; \
	else echo "chromium not found and not root: the browser test will skip (sudo apt-get install chromium)"; fi

clean:
	rm -rf $(VENV) out
