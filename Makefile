# mastic: the two set-up commands are `make demo` and `make test`.
PYTHON ?= $(shell command -v python3.11 2>/dev/null || command -v python3)
VENV   := .venv
BIN    := $(VENV)/bin
DEMO   := demo_out

.PHONY: demo test lint model bench bench-full speed memory clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

$(VENV)/.installed: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install -q -e .
	touch $@

$(VENV)/.installed-test: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install -q -e '.[test]'
	touch $@ $(VENV)/.installed

# The whole pipeline on the bundled sample track, then the comparison table.
demo: $(VENV)/.installed
	@mkdir -p $(DEMO)
	$(BIN)/mastic run sample_tracks/chewing.csv -o $(DEMO)
	$(BIN)/mastic bench --quick -o $(DEMO)/bench
	@echo "demo: wrote $(DEMO)/ (pose, lengths, fk, harmonics, summaries) and $(DEMO)/bench/"

test: $(VENV)/.installed-test
	$(BIN)/python -m pytest

lint: $(VENV)/.installed-test
	$(BIN)/ruff check . && $(BIN)/ruff format --check .

# Regenerate the bundled initial-guess network for the default geometry (about 2 min).
model: $(VENV)/.installed
	$(BIN)/mastic train -o masticate_cli/models/jaw_default.npz --samples 500 --seed 0

# The paper's Tables 1 and 2, full run (the README's table comes from this).
bench-full: $(VENV)/.installed
	$(BIN)/mastic bench -o bench_out

# IK / FK throughput on a long trajectory, with the scipy baseline.
speed: $(VENV)/.installed
	$(BIN)/python benchmarks/throughput.py

# Peak memory of mastic fk on 2 M and 10 M frames (about 10 min; needs /usr/bin/time).
memory: $(VENV)/.installed
	$(BIN)/python benchmarks/memory_fk.py

clean:
	rm -rf $(VENV) $(DEMO) bench_out .pytest_cache
