# Two commands do all set-up on a fresh machine:  `make run`  and  `make test`.
# Both create/refresh the local virtual env (.venv) and install the project into it, torch first.
# GPU users override the torch spec, e.g.  make run TORCH_SPEC="torch==2.13.0 --index-url <cuda index>"
PYTHON ?= python3
VENV ?= .venv
TORCH_SPEC ?= torch==2.13.0
BIN := $(VENV)/bin
STAMP := $(VENV)/.uvpn_installed

.PHONY: run explore test bench venv clean

$(STAMP): pyproject.toml Makefile
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q $(TORCH_SPEC)
	$(BIN)/python -m pip install -q -e ".[test,distributed,street]"
	touch $(STAMP)

venv: $(STAMP)

# The main job on its default configuration: think-act-learn on the C-maze (outputs/train/<time>/).
run: $(STAMP)
	MUJOCO_GL=egl $(BIN)/uvpn-train $(ARGS)

# Random exploration through a multi-process collector (frames/s and a picture of the visited states).
explore: $(STAMP)
	MUJOCO_GL=egl $(BIN)/uvpn-explore $(ARGS)

# The whole test suite.
test: $(STAMP)
	MUJOCO_GL=egl $(BIN)/python -m pytest -q tests $(ARGS)

# Benchmarks (quick variants; drop --quick for the full runs). Figures go to results/*.json.
bench: $(STAMP)
	MUJOCO_GL=egl $(BIN)/python scripts/bench_envs.py --quick
	MUJOCO_GL=egl $(BIN)/python scripts/bench_graph.py --quick
	MUJOCO_GL=egl $(BIN)/python scripts/bench_losses.py --quick

clean:
	rm -rf $(VENV) outputs results .pytest_cache
