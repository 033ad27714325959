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

# every benchmark (bench/migflow_*.py are MigFlow's side, run by the others in MigFlow's venv)
bench: $(VENV)/.sparge-installed
	for b in bench/*.py; do case $$b in bench/migflow_*) continue;; esac; $(PY) $$b || exit 1; done

# the coupled step against MigFlow 1.4 (3-10 min by machine; bench/results/coupled_step_single_best.json)
bench-coupled: $(VENV)/.sparge-installed
	$(PY) bench/coupled_step.py --newton single \
		--linear depot=lagged_petsc_lu:4,bubbling_bed=lagged_petsc_lu:4:0.3 \
		--ksp-rtol 1e-3 --rounds 5 --out bench/results/coupled_step_single_best.json

fresh-clone-check:
	bash scripts/fresh_clone_check.sh

clean:
	rm -rf $(VENV) out .pytest_cache
