# Flight-test navigation harness. Needs only python3.11 and make.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-all bench nightly clean

$(BIN)/python:
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "need $(PYTHON) on PATH (or make PYTHON=/path/to/python3.11)"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install --quiet -e '.[test]'
	@# EGM96 geoid grid for MSL altitude (harness/earth.py): the PROJ data package
	@[ -f /usr/share/proj/egm96_15.gtx ] || { apt-get update -qq && apt-get install -y -qq proj-data; } || \
		{ echo "need /usr/share/proj/egm96_15.gtx: install the proj-data package"; exit 1; }
	@touch $(STAMP)

demo: $(STAMP)
	$(BIN)/harness fly acceptance --truth-only --out runs/demo --force
	$(BIN)/harness compare acceptance --imu all --scheme free,loose --runs 3 --gnss-outage 300:60 --out runs/demo/compare --force
	@echo "truth: runs/demo/truth.parquet (plot runs/demo/truth.png)"
	@echo "IMU class comparison (free-inertial and loosely coupled): runs/demo/compare/compare.html"

# The suite in two parts: everything but the telemetry tests on two pytest-xdist workers
# (a file stays on one worker, so module fixtures are built once), then the telemetry
# tests alone in one process: they pace streams against the wall clock and play a live
# stream in the background while their other tests run, so they get the machine to
# themselves. Both parts always run; the target fails if either does.
PYTEST_WORKERS ?= 2
test: $(STAMP)
	@bash scripts/ensure_chromium.sh
	@rc=0; \
	$(BIN)/python -m pytest -q -n $(PYTEST_WORKERS) --dist loadfile --durations=15 \
		--ignore=tests/telemetry || rc=$$?; \
	$(BIN)/python -m pytest -q --durations=10 tests/telemetry || rc=$$?; \
	exit $$rc

test-all: $(STAMP)
	$(BIN)/python -m pytest -q -m "slow or not slow"

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_fly.py
	$(BIN)/python benchmarks/bench_free.py

nightly: $(STAMP)
	$(BIN)/harness nightly trajectories/nightly.toml --out reports/$$(date -u +%F)

clean:
	rm -rf $(VENV) runs .pytest_cache
