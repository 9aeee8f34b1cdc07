# Two commands do all set-up on a fresh machine:  `make run`  and  `make test`.
# Each creates/refreshes the local virtual env (.venv) and installs the project into it (torch first, then the rest at
# the versions in constraints.txt), with only
# the extras (pyproject.toml [project.optional-dependencies]) that its target uses.
# torch: TORCH_SPEC, the CPU wheel by default (on this machine it comes from local disk). GPU users override it,
# e.g.  make run TORCH_SPEC="torch==2.13.0 --index-url <the CUDA wheel index of your CUDA version>"
# CONSTRAINTS: the versions the suite and the README's figures were measured with (pip -c: pins, adds nothing; made
# on Python 3.11). On another Python, or to take the newest releases the ranges in pyproject.toml allow:
#   make test CONSTRAINTS=
PYTHON ?= python3
VENV ?= .venv
TORCH_SPEC ?= torch==2.13.0
CONSTRAINTS ?= constraints.txt
BIN := $(VENV)/bin
PIP_C := $(if $(CONSTRAINTS),-c $(CONSTRAINTS))

# The main job: csv logger, multi-process collector: no extra.
RUN_EXTRAS :=
# The tests: pytest & co (test), Ray for the `ray`-marked tests (distributed), the Hydra joblib launcher
# (launchers) and the Optuna sweeper (optuna) for tests/test_sweeps.py, the street-map readers (street) for
# tests/test_street.py, OGBench's mazes (ogbench) for tests/test_ogbench.py, the HNSW index (ann) for tests/test_ann.py.
TEST_EXTRAS := test,distributed,launchers,optuna,street,ogbench,ann
# The benchmarks: scripts/bench_envs.py measures the Ray collector too, scripts/bench_graph.py the HNSW index.
BENCH_EXTRAS := distributed,ann

.PHONY: run explore test bench figures venv constraints clean

# $(call install,EXTRAS): the venv, torch first, then the project (editable) with EXTRAS; the target is a stamp.
define install
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q $(TORCH_SPEC)
	$(BIN)/python -m pip install -q $(PIP_C) -e "$(if $(1),.[$(1)],.)"
	touch $@
endef

$(VENV)/.installed-run: pyproject.toml Makefile $(CONSTRAINTS)
	$(call install,$(RUN_EXTRAS))

$(VENV)/.installed-test: pyproject.toml Makefile $(CONSTRAINTS)
	$(call install,$(TEST_EXTRAS))

$(VENV)/.installed-bench: pyproject.toml Makefile $(CONSTRAINTS)
	$(call install,$(BENCH_EXTRAS))

venv: $(VENV)/.installed-run

# The main job on its default configuration: think-act-learn on the C-maze (outputs/train/<time>/).
run: $(VENV)/.installed-run
	MUJOCO_GL=egl $(BIN)/uvpn-train $(ARGS)

# Random exploration through a multi-process collector (frames/s and a picture of the visited states).
explore: $(VENV)/.installed-run
	MUJOCO_GL=egl $(BIN)/uvpn-explore $(ARGS)

# The lint gate (ruff: [tool.ruff] in pyproject.toml), then the whole test suite (PYTHONFAULTHANDLER: a native crash prints every thread's Python stack), on TEST_WORKERS
# pytest-xdist processes: most tests run on one thread, so one process leaves a 2-core machine half idle.
# `--dist loadgroup` keeps the Ray tests on one worker (tests/conftest.py). TEST_WORKERS=0: one process, no xdist.
TEST_WORKERS ?= 2
test: $(VENV)/.installed-test
	$(BIN)/ruff check
	MUJOCO_GL=egl PYTHONFAULTHANDLER=1 $(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadgroup tests $(ARGS)

# Benchmarks (quick variants; drop --quick for the full runs). Figures go to results/*.json.
bench: $(VENV)/.installed-bench
	MUJOCO_GL=egl $(BIN)/python scripts/bench_envs.py --quick
	MUJOCO_GL=egl $(BIN)/python scripts/bench_graph.py --quick
	MUJOCO_GL=egl $(BIN)/python scripts/bench_losses.py --quick

# Every figure the README quotes, regenerated into docs/ (hours on 2 CPU cores: the runs behind each table, one
# after the other). Each step writes its JSON and PNGs into its own folder; docs/README.md says which is which.
figures: $(VENV)/.installed-test
	MUJOCO_GL=egl $(BIN)/uvpn-train hydra.run.dir=docs/default
	MUJOCO_GL=egl $(BIN)/uvpn-train env=maze_four_rooms hydra.run.dir=docs/four_rooms
	MUJOCO_GL=egl $(BIN)/python scripts/tight_loop.py --out docs/tight_loop
	MUJOCO_GL=egl $(BIN)/python scripts/adaptation.py --run-dir docs/default --out docs/adaptation
	MUJOCO_GL=egl $(BIN)/python scripts/value_comparison.py --out docs/value_comparison
	MUJOCO_GL=egl $(BIN)/uvpn-train env=street_manhattan hydra.run.dir=docs/street_manhattan
	MUJOCO_GL=egl $(BIN)/uvpn-train env=street_helsinki hydra.run.dir=docs/street_helsinki
	MUJOCO_GL=egl $(BIN)/uvpn-train env=maze_c_pixels hydra.run.dir=docs/pixels
	MUJOCO_GL=egl $(BIN)/python scripts/bench_envs.py --out docs/bench/envs.json
	MUJOCO_GL=egl $(BIN)/python scripts/bench_graph.py --out docs/bench/graph.json
	MUJOCO_GL=egl $(BIN)/python scripts/bench_losses.py --out docs/bench/losses.json

# Rewrite constraints.txt from the test venv (after changing a range in pyproject.toml, or to move to newer releases:
# then re-run the suite and the figures the README quotes). torch stays with TORCH_SPEC.
constraints: $(VENV)/.installed-test
	{ sed -n '1,3p' constraints.txt; $(BIN)/python -m pip freeze --exclude-editable | grep -v -i -E '^(torch|uvpn.rl|py-spy)=='; } > constraints.txt.new
	mv constraints.txt.new constraints.txt

clean:
	rm -rf $(VENV) outputs results .pytest_cache
