# sparge: the two commands of the README are `make demo` and `make test`.
VENV ?= .venv
PY := $(VENV)/bin/python
# looked up when a recipe runs (after the venv target may have created the venv's mpiexec)
MPIEXEC = $(shell [ -x $(VENV)/bin/mpiexec ] && echo $(VENV)/bin/mpiexec || echo mpiexec)
NP ?= 2
DEMO ?= demos/air_injection.py
DEMO_ARGS ?=
# one thread per rank: the machines have 2 cores and tests run 2 MPI ranks
export OMP_NUM_THREADS ?= 1
export OPENBLAS_NUM_THREADS ?= 1
export NUMBA_NUM_THREADS ?= 1
export MPLBACKEND ?= Agg

.PHONY: demo test test-serial test-mpi test-slow lint format bench bench-coupled fresh-clone-check clean
$(VENV)/.sparge-installed: pyproject.toml constraints.txt scripts/setup_venv.sh
	bash scripts/setup_venv.sh $(VENV)

demo: $(VENV)/.sparge-installed
	$(PY) $(DEMO) $(DEMO_ARGS)

test: test-serial test-mpi

test-serial: $(VENV)/.sparge-installed
	$(PY) -m pytest

test-mpi: $(VENV)/.sparge-installed
	$(MPIEXEC) -n $(NP) $(PY) -m mpi4py -m pytest -m 'mpi and not slow' -p no:cacheprovider -q

test-slow: $(VENV)/.sparge-installed
	$(PY) -m pytest -m slow

lint: $(VENV)/.sparge-installed
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

format: $(VENV)/.sparge-installed
	$(PY) -m ruff format .
	$(PY) -m ruff check --fix .

# the benchmarks' entry points, each writing its JSON into bench/results/ (bench/migflow/ is
# MigFlow's side, which they run in MigFlow's venv; bench/results_path.py, bubbling_bed_packing.py
# and grain_overlap.py are helpers); bench/coupled_step.py as bench-coupled, and its first 100 steps
bench: $(VENV)/.sparge-installed bench-coupled
	for b in fluid_step grains_step locate_sample porosity_redistribution self_disturbance_cost \
		single_newton_tolerance remesh remesh_fluid remesh_loop fluid_accuracy_cost \
		air_injection_flow_rate; do $(PY) bench/$$b.py || exit 1; done
	$(PY) bench/coupled_accuracy_cost.py --migflow --rounds 5
	$(PY) bench/coupled_step.py --scenes bubbling_bed --steps 100 --migflow-inflow over_phi \
		--newton single --linear lagged_petsc_lu:4:0.3 --ksp-rtol 1e-3 --rounds 3 \
		--out bench/results/coupled_step_100_steps.json

# the coupled step against MigFlow 1.4 (3-10 min by machine; bench/results/coupled_step.json)
bench-coupled: $(VENV)/.sparge-installed
	$(PY) bench/coupled_step.py --newton single \
		--linear depot=lagged_petsc_lu:4,bubbling_bed=lagged_petsc_lu:4:0.3 \
		--ksp-rtol 1e-3 --rounds 5 --out bench/results/coupled_step.json

fresh-clone-check:
	bash scripts/fresh_clone_check.sh

clean:
	rm -rf $(VENV) out .pytest_cache
