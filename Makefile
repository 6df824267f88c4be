# Two entry points: `make run` and `make test`. Both create .venv if missing.
# `make lint` (ruff, then mypy --strict) uses the same .venv; CI runs it before the tests.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: run test lint bench fuzz clean ros2

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,lint,bags,ray,sparse]'
	touch $(STAMP)

# ROS 2 (`make ros2`): Jazzy's rclpy and message wheels with slamstop in their own venv; they
# re-exec every Python of the venv they are in and clash with ROS 1's std_msgs (docs/ros.md)
VENV_ROS2  := .venv-ros2
ROS2_STAMP := $(VENV_ROS2)/.installed

$(ROS2_STAMP): pyproject.toml
	test -x $(VENV_ROS2)/bin/python || $(PYTHON) -m venv $(VENV_ROS2)
	$(VENV_ROS2)/bin/python -m pip install --quiet --upgrade pip
	$(VENV_ROS2)/bin/python -m pip install --quiet -e '.[bags,ros2]'
	$(VENV_ROS2)/bin/python -c "import rclpy, std_msgs.msg, sensor_msgs.msg, nav_msgs.msg, geometry_msgs.msg"
	touch $(ROS2_STAMP)

ros2: $(ROS2_STAMP)   # then: .venv-ros2/bin/slamstop ros2 monitor --help

run: $(STAMP)
	$(VENV)/bin/slamstop explore --world bookstore --max-time 300 --out runs/make-run

test: $(STAMP)
	$(PY) -m pytest -q

lint: $(STAMP)   # ruff (rules in pyproject.toml), then mypy --strict over src/slamstop
	$(VENV)/bin/ruff check src tests benchmarks
	$(VENV)/bin/mypy

fuzz: $(STAMP)   # long property-based campaign over every reader (docs/reliability.md); N examples per test
	SLAMSTOP_HYPOTHESIS=fuzz SLAMSTOP_FUZZ_EXAMPLES=$${N:-100000} $(PY) -m pytest -q tests/io/test_fuzz.py \
		-p no:cacheprovider --hypothesis-show-statistics
	SLAMSTOP_SWEEP_KILLS=$${KILLS:-3} $(PY) -m pytest -q tests/cli/test_cli_sweep_kill.py -p no:cacheprovider  # sweeps killed at 3+3N moments

bench: $(STAMP)   # every benchmark, each rewriting its section of docs/benchmarks.md (~27 min)
	$(PY) benchmarks/bench_graph.py --write docs/benchmarks.md
	$(PY) benchmarks/bench_sim.py --write docs/benchmarks.md
	$(PY) benchmarks/bench_worlds.py --write docs/benchmarks.md
	$(PY) benchmarks/bench_slam.py --write docs/benchmarks.md
	$(PY) benchmarks/bench_explore.py --repeat 3 --write docs/benchmarks.md
	$(PY) benchmarks/bench_sweep.py --write docs/benchmarks.md
	$(PY) benchmarks/bench_bigworld.py --write docs/benchmarks.md

# ROS 1 (Noetic-era rospy from Debian bookworm) for `slamstop ros1 monitor` (docs/ros.md): installs
# the Debian packages when root and missing, then .venv-ros1, a --system-site-packages venv of
# /usr/bin/python3 (the interpreter Debian's rospy is built for) with slamstop in it. ROS 2's
# rclpy wheels never go in here (they live in .venv-ros2 only).
ROS1_VENV  := .venv-ros1
ROS1_STAMP := $(ROS1_VENV)/.installed
ROS1_DEBS  := ros-core python3-rospy python3-sensor-msgs python3-nav-msgs python3-std-msgs \
              python3-geometry-msgs python3-tf2-msgs python3-actionlib-msgs python3-venv
ROS1_CHECK := import rospy, std_msgs.msg, sensor_msgs.msg, nav_msgs.msg, geometry_msgs.msg, tf2_msgs.msg, actionlib_msgs.msg, rosgraph_msgs.msg

.PHONY: ros1
ros1: $(ROS1_STAMP)

$(ROS1_STAMP): pyproject.toml
	@if command -v roscore >/dev/null && /usr/bin/python3 -c '$(ROS1_CHECK)' 2>/dev/null; then :; \
	elif [ "$$(id -u)" = 0 ]; then \
		echo "installing ROS 1 from Debian: $(ROS1_DEBS)"; \
		apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $(ROS1_DEBS); \
	else echo "ROS 1 is missing; as root: apt-get install --no-install-recommends $(ROS1_DEBS)" >&2; exit 1; fi
	test -x $(ROS1_VENV)/bin/python || /usr/bin/python3 -m venv --system-site-packages $(ROS1_VENV)
	$(ROS1_VENV)/bin/python -m pip install --quiet -e .
	$(ROS1_VENV)/bin/python -c '$(ROS1_CHECK); import slamstop'
	touch $(ROS1_STAMP)

clean:
	rm -rf $(VENV) $(VENV_ROS2) $(ROS1_VENV) .pytest_cache .mypy_cache .ruff_cache .hypothesis
