# The two commands of the README. Each creates .venv when missing and installs
# the project into it (editable, with test extras) before running.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-fast test-long mutate bench bench-scale bench-floor bench-campaign browser clean

# Two pytest workers per tier (this machine's two cores), one BLAS thread each.
WORKERS ?= 2
THREADS := OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
PYTEST_ARGS := -m pytest -q -n $(WORKERS) --dist loadgroup
PYTEST := $(THREADS) $(BIN)/python $(PYTEST_ARGS)

$(BIN)/python:
	$(PY) -m venv $(VENV)

# The packages go in with uv (installed into the venv by its pip): the same
# resolution as pip's, in a fraction of the time (about 30 s against 100 s
# here on a fresh clone), which is most of what a first `make test` waits
# for. Where uv cannot be had, pip does it. --compile-bytecode as pip does:
# where PYTHONDONTWRITEBYTECODE is set (as here) nothing else writes .pyc,
# and every process would compile numpy, matplotlib and zenoh's Python as it
# starts (6 s instead of 3 s to import the report, a stop 2 s late).
# MAVProxy, the ground station the SITL endpoint is also tested against, is
# installed without its optional map/video dependencies (vtk, opencv: hundreds
# of MB it does not need for a console session).
INSTALL = $(BIN)/python -m uv pip install --quiet --compile-bytecode --python $(BIN)/python
$(STAMP): pyproject.toml setup.py | $(BIN)/python
	$(BIN)/python -m pip install --quiet uv || $(BIN)/python -m pip install --quiet --upgrade pip
	if $(BIN)/python -m uv --version >/dev/null 2>&1; then \
	  $(INSTALL) -e ".[test]" && \
	  $(INSTALL) --no-deps "mavproxy==1.8.75" "pynmeagps==1.1.8" "defusedxml==0.7.1" "pyserial==3.5"; \
	else \
	  $(BIN)/python -m pip install --quiet -e ".[test]" && \
	  $(BIN)/python -m pip install --quiet --no-deps "mavproxy==1.8.75" "pynmeagps==1.1.8" "defusedxml==0.7.1" "pyserial==3.5"; \
	fi
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/camnet up configs/indoor_coverage.toml

# The real-browser test needs Debian's chromium; install it where we can
# (root with apt), otherwise the test skips itself with a message.
browser:
	@command -v chromium >/dev/null 2>&1 || [ -x /usr/bin/chromium ] || \
	  { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 && \
	    echo "installing Debian's chromium for the browser test..." && \
	    apt-get update -qq >/dev/null && apt-get install -y -qq chromium >/dev/null 2>&1; } || \
	  echo "note: chromium is not installed and could not be; the browser test will be skipped"

# The unit, sim and integration tiers (under five minutes here); the long tier
# (the papers' experiments in their quick forms, the viewer in a real browser)
# is `make test-long`. CI runs both.
#
# In two steps: first what only computes (the unit and sim tiers, and the
# install test), on both cores; then the processes, where the tests marked
# realtime (a team that must keep real time: tests/conftest.py) run one at a
# time on one worker beside the light ones (vehicle endpoints) on the other.
# Run together, the computing would make the real-time teams late.
test: $(STAMP)
	$(BIN)/ruff check .
	mkdir -p .pytest_tmp
	$(PYTEST) -p no:cacheprovider --dist worksteal --durations=5 --basetemp=.pytest_tmp/compute -m "not long" \
	    tests/unit tests/sim
	$(PYTEST) --durations=5 --basetemp=.pytest_tmp/processes -m "not long" tests/integration

test-fast: $(STAMP)
	$(PYTEST) tests/unit

test-long: $(STAMP) browser
	$(PYTEST) tests/experiments
	$(PYTEST) -m long tests/unit tests/sim tests/integration

# One-line mutants of the core modules against the tests that claim to
# catch them (tests/mutation/mutants.toml; about 11 minutes here). Not part
# of make test; its report goes into docs/testing.md with MUTATE_ARGS=--docs.
MUTATE_ARGS ?=
mutate: $(STAMP)
	$(BIN)/python tests/mutation/run.py $(MUTATE_ARGS)

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_backbone.py
	$(BIN)/python benchmarks/bench_scale.py
	$(BIN)/python benchmarks/bench_floor.py

# How many robot processes this machine holds in real time (issue 16; about
# 15 minutes): n = 10, 25, 50, 100 at 4 Hz and 1 Hz frames, with and without
# mesh.queue_ahead_s; results and plot in benchmarks/results/scale.*.
bench-scale: $(STAMP)
	$(BIN)/python benchmarks/bench_scale.py

# The floor under bench-scale (about 8 minutes): n processes that only keep
# their TDMA slots over Zenoh, none of camnet's work; benchmarks/results/floor.json.
bench-floor: $(STAMP)
	$(BIN)/python benchmarks/bench_floor.py

# The 100-fault campaign of issue 21 (about 20 minutes): its figures go to
# docs/performance.md and docs/experiments/campaign.png.
bench-campaign: $(STAMP)
	$(BIN)/python benchmarks/bench_campaign.py

clean:
	rm -rf $(VENV) runs .pytest_cache .pytest_tmp
