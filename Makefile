# Two commands on a fresh machine: `make test` and `make demo` (each sets up .venv first).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
PKG_FILES := $(wildcard src/*/setup.py src/*/setup.cfg)
export RERUN_TELEMETRY_ENABLED := false

.PHONY: setup test unit demo bench clean

setup: $(STAMP)

# A machine without a GPU can take torch's CPU build first, as docker/Dockerfile does:
#   make setup TORCH_INDEX=https://download.pytorch.org/whl/cpu
# (the lock's torch==2.13.0 is then satisfied by 2.13.0+cpu; empty: PyPI's, a CUDA build)
TORCH_INDEX ?=

$(STAMP): requirements.lock $(PKG_FILES) scripts/build_tf2_msgs.py
	$(PYTHON) -m venv $(VENV)
	$(if $(TORCH_INDEX),$(BIN)/python -m pip install --quiet --index-url $(TORCH_INDEX) torch==2.13.0)
	$(BIN)/python -m pip install --quiet -r requirements.lock
	$(BIN)/python -m pip install --quiet --no-deps -e src/gyre_agent -e src/gyre_sim -e src/gyre_trainer
	$(BIN)/python scripts/build_tf2_msgs.py  # /tf's message type: not among the PyPI wheels
	touch $(STAMP)

# pytest-xdist workers, each in a ROS domain range of its own (tests/conftest.py); the ROS
# tests mostly wait on discovery and peers, so 4 workers keep 2 cores busy. One file per
# worker (--dist loadfile), so a module-scoped fixture (a trained grid, a recording) is built
# once: pytest-xdist's loadgroup does not group under pytest 9 here (tried). Files in the
# order conftest.py gives (the longest first), not xdist's own (the most tests first)
TEST_WORKERS ?= 4

test: $(STAMP)
	$(BIN)/python -m pytest -n $(TEST_WORKERS) --dist loadfile --no-loadscope-reorder

unit: $(STAMP)
	$(BIN)/python -m pytest -m unit -n 2 --dist loadfile

demo: $(STAMP)
	$(BIN)/gyre demo

bench: $(STAMP)
	$(BIN)/gyre bench env

clean:
	rm -rf $(VENV) ros_ws/build ros_ws/install ros_ws/log
