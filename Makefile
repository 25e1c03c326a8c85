# Two entry points: `make demo` and `make test`; both install into .venv first.
PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

export MPLBACKEND := Agg

.PHONY: install demo test bench lint sample-logs clean

LOG    := $(VENV)/install.log
UV     := $(BIN)/uv
# uv (a PyPI client, from PyPI itself) downloads and unpacks the wheels in parallel: from an empty
# cache the install took 41 s against pip's 103 s (README, Benchmarks). --compile-bytecode: where
# PYTHONDONTWRITEBYTECODE is set, as on this machine kind, nothing writes the bytecode later and
# each process would compile pandas, scipy and numba anew (about 7 s of CPU per process).
UV_PIP := $(UV) pip install --python $(BIN)/python --compile-bytecode

# One line per step; the installers' own output (and their warnings) goes to $(LOG), shown on
# failure. --no-build-isolation: sdists build with .venv's setuptools, so movement-primitives (an
# sdist only) installs as pure Python, without its optional Cython extension (no Cython in .venv):
# about 45 s of CPU less on a fresh machine. Its rollout in pure Python gives other floats than the
# Cython one (the demo's DMP figures are those of this build).
$(STAMP): pyproject.toml
	@echo "install: creating $(VENV) with $(PYTHON)"
	@$(PYTHON) -m venv $(VENV) && : > $(LOG)
	@echo "install: uv, then setuptools and wheel (log: $(LOG))"
	@$(BIN)/pip install uv >>$(LOG) 2>&1 || { tail -n 40 $(LOG); exit 1; }
	@$(UV_PIP) --upgrade setuptools wheel >>$(LOG) 2>&1 || { tail -n 40 $(LOG); exit 1; }
	@echo "install: headadapt and its dependencies (log: $(LOG))"
	@$(UV_PIP) --no-build-isolation -e '.[dmp]' >>$(LOG) 2>&1 || { tail -n 40 $(LOG); exit 1; }
	@# the package's own bytecode too (an editable install leaves it to the first import, which
	@# writes none under PYTHONDONTWRITEBYTECODE): about 0.1 s less per command, e.g. ingest of
	@# the quarter-size bench bag (an out-of-date file is compiled again in memory, as always)
	@$(BIN)/python -m compileall -q headadapt_cli >>$(LOG) 2>&1
	@touch $(STAMP)
	@echo "install: done"

install: $(STAMP)

TEST_STAMP := $(VENV)/.test-installed

# the tests' extras (pytest, hypothesis, Dask distributed for the batch tests' LocalCluster)
$(TEST_STAMP): $(STAMP)
	@echo "install: the test extras (log: $(LOG))"
	@$(UV_PIP) --no-build-isolation -e '.[test]' >>$(LOG) 2>&1 || { tail -n 40 $(LOG); exit 1; }
	@touch $(TEST_STAMP)

demo: $(STAMP)
	$(BIN)/headadapt demo sample_logs -o out

test: $(TEST_STAMP)
	$(BIN)/python -m pytest -q

bench: $(TEST_STAMP)
	for f in bench/bench_*.py; do echo "== $$f"; $(BIN)/python $$f || exit 1; done

LINT_STAMP := $(VENV)/.lint-installed

$(LINT_STAMP): $(TEST_STAMP)
	@echo "install: ruff and mypy (log: $(LOG))"
	@$(UV_PIP) --no-build-isolation -e '.[test,lint]' >>$(LOG) 2>&1 || { tail -n 40 $(LOG); exit 1; }
	@touch $(LINT_STAMP)

lint: $(LINT_STAMP)
	$(BIN)/ruff check headadapt_cli tests bench
	$(BIN)/mypy

sample-logs: $(STAMP)
	$(BIN)/headadapt sample-logs -o sample_logs

clean:
	rm -rf $(VENV) out build *.egg-info
