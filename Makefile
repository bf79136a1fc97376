# Quick start: `make demo` and `make test`. Both create .venv when needed and install into it.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-test

.PHONY: demo test bench clean

$(PY):
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "rtctl needs Python >= 3.11")'
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip

# [test] includes [offline] (matplotlib, tqdm, cantools), which the rig install leaves out.
$(STAMP): pyproject.toml | $(PY)
	$(PY) -m pip install --quiet -e '.[test]'
	@touch $@

# The main job: the executive on the embedded simulated rig in real time (engage, a paper-like
# motion sequence, park), a summary and plots in rtctl-run/. The rig report is `rtctl demo`.
demo: $(STAMP)
	$(VENV)/bin/rtctl run --out rtctl-run

# rt-tests (cyclictest) for the jitter check, where we may install it (root with apt); without it
# the check is skipped and says why.
test: $(STAMP)
	@command -v cyclictest >/dev/null 2>&1 || { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 && \
		{ apt-get install -y -qq rt-tests >/dev/null 2>&1 || { apt-get update -qq >/dev/null 2>&1 && \
		apt-get install -y -qq rt-tests >/dev/null 2>&1; }; }; } || echo "note: rt-tests not installed; the jitter check will be skipped"
	$(PY) -m pytest -q

bench: $(STAMP)
	$(VENV)/bin/rtctl bench model

clean:
	rm -rf $(VENV) build *.egg-info
