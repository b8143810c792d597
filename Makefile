# One-command entry points. `make demo` sets up and runs the main job; `make test` sets up and
# runs the tests. Both create .venv on first use.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup demo test test-all bench results policies clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	# CPU build of torch first: an unpinned torch would pull a multi-GB CUDA build.
	$(BIN)/pip install --quiet torch==2.13.0
	$(BIN)/pip install --quiet -e ".[dev]"
	touch $(STAMP)

setup: $(STAMP)

# writes under demo/ (ignored by git): the tracked pictures in docs/ stay as they are
demo: $(STAMP)
	$(BIN)/bevnav eval --pretrained --world square --episodes 20 --num-envs 10 \
		--plot demo/pretrained_square.png --video demo/pretrained_square.mp4 --json demo/pretrained_square.json
	$(BIN)/bevnav render --world lobby --pedestrians 20 --out demo/lobby.png

test: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow" --durations=15

test-all: $(STAMP)
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/bevnav bench sim --json benchmarks/results/sim.json

# the reports of the paper's tables from the repo's copy of the runs (artifacts/runs/reproduce,
# both collision models), then the README's results table from docs/results/summary.md; trains
# nothing. After a `bevnav reproduce` of your own: RUNS=runs/reproduce make results
RUNS ?= artifacts/runs/reproduce
results: $(STAMP)
	$(BIN)/bevnav reproduce all --seeds 3 --report-only --out $(RUNS)
	$(BIN)/bevnav reproduce all --seeds 3 --collision footprint --report-only --out $(RUNS)
	$(BIN)/python tools/readme_results.py

# the archived final policies (the 27 reproduce runs and more, 70 MiB) from the `policies` branch
# (or main's history) into artifacts/runs/, ignored there: tools/policies.sh
POLICIES_DEST ?= .
policies:
	@tools/policies.sh "$(POLICIES_DEST)"

clean:
	rm -rf $(VENV) .pytest_cache "$${XDG_CACHE_HOME:-$$HOME/.cache}/bevnav/numba"
