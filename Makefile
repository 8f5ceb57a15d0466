# The two set-up commands are `make demo` and `make test`; each creates .venv if missing.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench soak clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/angleshift demo

test: $(STAMP)
	$(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

bench: $(STAMP)
	test -f demo-out/flight.tlog || $(BIN)/angleshift demo > /dev/null
	$(BIN)/python benchmarks/figures.py --reset
	$(BIN)/python benchmarks/bench_guidance.py
	$(BIN)/python benchmarks/bench_synthesis.py
	$(BIN)/python benchmarks/bench_replay.py
	$(BIN)/python benchmarks/bench_latency.py
	$(BIN)/python benchmarks/bench_evaluate.py
	$(BIN)/python benchmarks/figures.py

# An hour of vehicle time at 10x among 200 tracks (about 6 minutes), then 10^6 random and
# mutated frames at the daemon while it avoids.
soak: $(STAMP)
	$(BIN)/python benchmarks/soak.py
	$(BIN)/python benchmarks/fuzz.py

clean:
	rm -rf $(VENV) demo-out .pytest_cache .hypothesis build *.egg-info
