# ctr-stent: `make test`, `make demo`, `make bench`. Each sets up .venv first (idempotent, fast when done).
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
# Nothing leaves the loopback interface (docs/environment.md "The network").
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export PYTHONDONTWRITEBYTECODE := 1
PYTEST_ARGS ?=
SCENE ?=

.PHONY: setup test test-fast lint demo bench paper soak lock clean

setup:
	@bash tools/setup_env.sh

# Every test: unit tests of the plain modules, node tests in-process, system and bag-replay tests.
# The pytest session picks a ROS_DOMAIN_ID of its own (tests/conftest.py), so two runs never talk.
test: setup lint
	@unset _ROS_WHEELS_BOOTSTRAP_COMPLETE; . $(VENV)/bin/activate && python -m pytest $(PYTEST_ARGS)

# The plain modules and the in-process node tests only (no process-level system tests): a minute or two.
test-fast: setup lint
	@unset _ROS_WHEELS_BOOTSTRAP_COMPLETE; . $(VENV)/bin/activate && python -m pytest -m "not system" \
		ctr_common ctr_kinematics ctr_vision ctr_force ctr_control ctr_sim ctr_console $(PYTEST_ARGS)

# ruff (configuration: ruff.toml)
lint: setup
	@$(VENV)/bin/ruff check .

# SCENE=NAME: share/ctr_sim/config/scene_NAME.yaml instead of scene_rod.yaml, the independent world (SCENE=elastica:
# the same tissue on the elastica World; SCENE=blocked: the over-force scene);
# CONSOLE=1: the operator's web console too, on http://127.0.0.1:8090/, with a headless operator's page on it;
# SCREENSHOT=docs/console.png: the page's picture in ADVANCE copied there
demo: setup
	@unset _ROS_WHEELS_BOOTSTRAP_COMPLETE; . $(VENV)/bin/activate && python -m ctr_sim.demo $(if $(SCENE),--scene $(SCENE)) $(if $(CONSOLE),--console) $(if $(SCREENSHOT),--screenshot $(SCREENSHOT))

bench: setup
	@unset _ROS_WHEELS_BOOTSTRAP_COMPLETE; . $(VENV)/bin/activate && python tools/run_bench.py

# Seed 000's experiments (Example 1, Tables 1-3, Fig. 17) as one table, docs/paper.md (about a minute);
# QUICK=1: the smoke test (fewer loads and draws, no closed-loop harness), a few seconds
paper: setup
	@unset _ROS_WHEELS_BOOTSTRAP_COMPLETE; . $(VENV)/bin/activate && python bench/paper.py $(if $(QUICK),--quick)

# The 10-minute soak of the whole suite (not in CI): memory growth, missed deadlines, dropped messages.
soak: setup
	@unset _ROS_WHEELS_BOOTSTRAP_COMPLETE; . $(VENV)/bin/activate && python bench/soak.py

# Regenerate requirements.lock from requirements.in in a scratch environment.
lock:
	python3 tools/make_lock.py

clean:
	rm -rf build $(VENV) runs/*/ .pytest_cache
