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

# rt-tests (cyclictest) for the jitter check, Debian's ARM toolchain and qemu for the firmware's
# STM32G474 build and its core on a Cortex-M4, and chromium + chromium-driver for the dashboard's
# browser test, where we may install them (root with apt); without them those tests are skipped and
# say why. (The browser is Debian's: a browser download at install time does not work offline.)
APT_INSTALL = { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 && \
	{ apt-get install -y -qq $(1) >/dev/null 2>&1 || { apt-get update -qq >/dev/null 2>&1 && \
	apt-get install -y -qq $(1) >/dev/null 2>&1; }; }; }

test: $(STAMP)
	@command -v cyclictest >/dev/null 2>&1 || $(call APT_INSTALL,rt-tests) || \
		echo "note: rt-tests not installed (needs root and apt); the jitter check will be skipped"
	@{ command -v chromium >/dev/null 2>&1 && command -v chromedriver >/dev/null 2>&1; } || \
		$(call APT_INSTALL,chromium chromium-driver) || \
		echo "note: chromium/chromium-driver not installed (needs root and apt); the dashboard browser test will be skipped"
	@command -v arm-none-eabi-gcc >/dev/null 2>&1 || $(call APT_INSTALL,gcc-arm-none-eabi libnewlib-arm-none-eabi) || \
		echo "note: gcc-arm-none-eabi not installed (needs root and apt); the STM32G474 cross-build test will be skipped"
	@command -v qemu-system-arm >/dev/null 2>&1 || $(call APT_INSTALL,qemu-system-arm) || \
		echo "note: qemu-system-arm not installed (needs root and apt); the core's Cortex-M4 run will be skipped"
	$(PY) tests/warm_kernels.py
	rc=0; \
	$(PY) -m pytest -q -m realtime --durations=10 --junitxml=build/junit-realtime.xml || rc=$$?; \
	$(PY) -m pytest -q -n 2 --dist loadgroup -m "not realtime" --durations=15 --junitxml=build/junit.xml || rc=$$?; \
	exit $$rc

# The hour-scale figures, outside make test (which keeps a CI-length run of each): the model and
# controller costs, the motion generator with 10 minutes of random hosts, the 10-minute soak, and
# the full fault campaign on every backend. About 40 minutes on this 2-core machine.
bench: $(STAMP)
	$(VENV)/bin/rtctl bench model
	$(VENV)/bin/rtctl bench control
	$(VENV)/bin/rtctl bench motion
	$(VENV)/bin/rtctl bench descent
	$(VENV)/bin/rtctl bench soak --duration 600
	$(VENV)/bin/rtctl bench tracking --where virtual,realtime,can,serial --shapes sines,moves,chirp --seeds 7,11,5
	$(VENV)/bin/rtctl sim faults --out rtctl-bench/faults

clean:
	rm -rf $(VENV) build *.egg-info
