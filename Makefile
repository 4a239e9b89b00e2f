# mastic: the two set-up commands are `make demo` and `make test`.
PYTHON ?= $(shell command -v python3.11 2>/dev/null || command -v python3)
VENV   := .venv
BIN    := $(VENV)/bin
DEMO   := demo_out

.PHONY: demo test check lint model model-paper bench bench-full speed memory realfiles clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

$(VENV)/.installed: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install -q -e .
	touch $@

# The demo draws figures: the plot extra (matplotlib).
$(VENV)/.installed-plot: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install -q -e '.[plot]'
	touch $@ $(VENV)/.installed

$(VENV)/.installed-test: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install -q -e '.[test,dev]'
	touch $@ $(VENV)/.installed

# The whole pipeline on the bundled sample track (tables and figures), a batch of
# both tracks with its cohort table, then the comparison table.
demo: $(VENV)/.installed-plot
	@mkdir -p $(DEMO)
	@# Compile the FK kernels once, up front (says so on a first run; cached after).
	@$(BIN)/python -c "from masticate_cli.kinematics.fk import warm_up; from masticate_cli.progress import notice; warm_up(scalar=True, sequential=True, step=True, announce=notice)"
	$(BIN)/mastic run sample_tracks/chewing.csv -o $(DEMO)
	$(BIN)/mastic run sample_tracks/chewing.csv sample_tracks/opening.csv -o $(DEMO)/batch
	$(BIN)/mastic bench --quick -o $(DEMO)/bench
	@echo "demo: wrote $(DEMO)/ (tables; figures trajectory.png, lengths.png, fk.png,"
	@echo "      envelope.png, fha.png),"
	@echo "      $(DEMO)/batch/ (chewing/, opening/, cohort.csv) and $(DEMO)/bench/"

# The suite and the linter: what CI runs (.ci/run).
test: $(VENV)/.installed-test
	$(BIN)/python -m pytest
	$(BIN)/ruff check . && $(BIN)/ruff format --check .

check: test

lint: $(VENV)/.installed-test
	$(BIN)/ruff check . && $(BIN)/ruff format --check .

# Regenerate the bundled default network: `mastic train` with its defaults (docs/methods.md).
model: $(VENV)/.installed
	$(BIN)/mastic train -o masticate_cli/models/jaw_default.npz --seed 0

# Regenerate the bundled paper network (15-20, 500 samples, LM): the bench's TOH-paper.
model-paper: $(VENV)/.installed
	$(BIN)/mastic train --paper -o masticate_cli/models/jaw_paper.npz --seed 0

# The paper's Tables 1 and 2, full run (the table of docs/validation.md comes from this).
bench-full: $(VENV)/.installed
	$(BIN)/mastic bench -o bench_out

# IK / FK throughput on a long trajectory, with the scipy baseline.
speed: $(VENV)/.installed
	$(BIN)/python benchmarks/throughput.py

# Peak memory of mastic ik and fk on 2 M and 10 M frames (about 10 min; needs /usr/bin/time).
memory: $(VENV)/.installed
	$(BIN)/python benchmarks/memory.py

# Real recordings (C3D, TRC) under DIR, read by mastic and by the reference readers
# (ezc3d, the c3d package, OpenSim): one row per file. The corpora are not in the
# repository; see docs/c3d.md. Example: make realfiles DIR=~/c3d-corpus
realfiles: $(VENV)/.installed-test
	@test -n "$(DIR)" || { echo "make realfiles: give the folder, DIR=..." >&2; exit 2; }
	$(BIN)/python benchmarks/real_files.py $(DIR)

clean:
	rm -rf $(VENV) $(DEMO) bench_out .pytest_cache
