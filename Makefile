# Two commands on a fresh clone:  make run   /   make test   (make check: the quick unit tier)
# Both create .venv from requirements.txt on first use.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
PKGS   := seat_common seat_sim road_profile seat_control seat_hardware seat_canopen seat_study seat_analysis seat_telemetry ros2_ws/src/seatstack .
SETUPS := $(foreach p,$(PKGS),$(if $(filter .,$(p)),pyproject.toml,$(p)/setup.py))

.PHONY: run test check study bench venv clean

# pip compiles the installed files one by one; compileall does it on every core (here
# 119 s -> 72 s + 17 s). They must be compiled at install: with PYTHONDONTWRITEBYTECODE set
# (as on this machine) nothing is ever cached later, and every import compiles from source.
$(STAMP): requirements.txt $(SETUPS)
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check --no-compile -r requirements.txt
	$(PY) -m compileall -q -j 0 $(VENV)/lib > /dev/null || true  # (a few test files of wheels do not compile)
	$(PY) -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation $(foreach p,$(PKGS),-e $(p))
	@touch $(STAMP)
	@echo "seatstack: environment ready in $(VENV)"

venv: $(STAMP)

## make run: the node graph (road, sim, LQR controller, comfort monitor, recorder) for one drive
run: $(STAMP)
	$(VENV)/bin/seatstack run

## make test: the whole suite (unit + real-process ROS 2 integration tests); what .ci/run calls.
## Two pytest-xdist workers: the files with graph tests one after another on one, the rest
## beside them on the other (tests/conftest.py); `pytest` alone runs it all serially
test: $(STAMP)
	$(PY) -m pytest -n 2 --dist loadgroup --durations=15

## make check: the unit tier, under a minute: no test marked ros (node processes, DDS) or
## slow (CLI subprocesses, colcon, the study), on two workers; an unmarked test that starts a
## process fails
check: $(STAMP)
	$(PY) -m pytest -n 2 --dist loadgroup -m "not ros and not slow" -q

## make study: the offline reproduction of the paper's study into out/study
study: $(STAMP)
	$(VENV)/bin/seatstack study --out out/study

bench: $(STAMP)
	$(PY) benchmarks/bench_study.py

clean:
	rm -rf $(VENV) build install log out
