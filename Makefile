# The two commands of the README. Each creates .venv when missing and installs
# the project into it (editable, with test extras) before running.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-fast bench browser clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

# MAVProxy, the ground station the SITL endpoint is also tested against, is
# installed without its optional map/video dependencies (vtk, opencv: hundreds
# of MB it does not need for a console session).
$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e ".[test]"
	$(BIN)/python -m pip install --quiet --no-deps "mavproxy==1.8.75" "pynmeagps==1.1.8" "defusedxml==0.7.1" "pyserial==3.5"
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

test: $(STAMP) browser
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q tests/unit

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_backbone.py

clean:
	rm -rf $(VENV) runs .pytest_cache
