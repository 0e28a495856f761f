# auv-hil: two commands on a fresh machine -- `make sitl` and `make test`.
PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
export OPENBLAS_NUM_THREADS := 1
export OMP_NUM_THREADS := 1
export MKL_NUM_THREADS := 1

.PHONY: install test sitl lint bench fuzz dialect clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

test: $(STAMP)
	$(BIN)/python -m pytest

sitl: $(STAMP)
	$(BIN)/auv-hil demo

lint: $(STAMP)
	$(BIN)/ruff check .

bench: $(STAMP)
	$(BIN)/python bench/run.py
	$(BIN)/auv-hil soak --pairs 8 --duration 300 --json bench/soak.json

fuzz: $(STAMP)
	$(BIN)/auv-hil fuzz --cases 100000 --json bench/fuzz.json

dialect: $(STAMP)
	$(BIN)/python tools/gen_dialect.py

clean:
	rm -rf $(VENV) build *.egg-info
