# Two entry points: `make demo` and `make test`; both install into .venv first.
PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

export MPLBACKEND := Agg

.PHONY: install demo test bench lint sample-logs clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/python -m headadapt_cli.demo sample_logs out

test: $(STAMP)
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	for f in bench/bench_*.py; do echo "== $$f"; $(BIN)/python $$f || exit 1; done

lint: $(STAMP)
	$(BIN)/pip install --quiet ruff
	$(BIN)/ruff check headadapt_cli tests bench

sample-logs: $(STAMP)
	$(BIN)/python -m headadapt_cli.sim.samples sample_logs

clean:
	rm -rf $(VENV) out build *.egg-info
