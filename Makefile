PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl

.PHONY: run demo test bench venv clean

venv: $(STAMP)

# One bootstrap for every target: rebuilt when the dependency list, the pins, the install line or
# the compiled kernel's source change (pip install -e . builds the kernel in place).
$(STAMP): pyproject.toml constraints.txt Makefile stepnav/planning/_gridpaths.c
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -c constraints.txt -e '.[test,export,cluster,vjepa]'
	touch $(STAMP)

# The main job: the shipped StepNav (from its camera, and with depth safety) and FlowNav
# checkpoints in closed loop, basic and adaptation, indoor and urban, 3 test seeds a cell;
# results/default/ and one rerun recording.
run: $(STAMP)
	$(BIN)/stepnav eval --methods stepnav,stepnav-depthsafe,flownav --tasks basic,adaptation \
		--kinds indoor,urban --episodes 3 --groups 3 --workers 2 --out results/default \
		--rerun results/default/episode.rrd --no-progress

demo: $(STAMP)
	$(BIN)/stepnav demo --out runs/demo

# Two processes share the cores for everything but the tests that assert against the wall
# clock (the `wallclock` marker: real-time MAVLink loops), which then run alone.
test: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist loadfile -m "not wallclock"
	$(BIN)/python -m pytest -q -m wallclock

bench: $(STAMP)
	$(BIN)/python -m bench.simulator
	$(BIN)/python -m bench.scenes
	$(BIN)/python -m bench.tracker
	$(BIN)/python -m bench.mavlink

clean:
	rm -rf $(VENV) runs .pytest_cache
