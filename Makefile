# auv-hil: two commands on a fresh machine -- `make sitl` and `make test`.
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

# The interpreter the venvs are made with: PYTHON=... if given, else the first of PY_CANDIDATES
# that runs (a pyenv shim of a version not selected does not) and is CPython PY_MIN..PY_MAX --
# pyproject's requires-python, keep them in step. Looked up only when a venv is to be made.
PY_MIN := 3.11
PY_MAX := 3.14
PY_CANDIDATES ?= python3.14 python3.13 python3.12 python3.11 python3
PY_IN_RANGE = import sys; v = sys.version_info[:2]; \
	lo, hi = (tuple(map(int, s.split("."))) for s in ("$(PY_MIN)", "$(PY_MAX)")); \
	sys.exit(not (sys.implementation.name == "cpython" and lo <= v <= hi))
PYTHON ?= $(or $(firstword $(foreach p,$(PY_CANDIDATES),\
	$(shell $(p) -c '$(PY_IN_RANGE)' >/dev/null 2>&1 && echo $(p)))),\
	$(error no Python $(PY_MIN) to $(PY_MAX) found (tried $(PY_CANDIDATES)): install one or run make PYTHON=/path/to/python3.X))

.PHONY: install test check sitl lint bench fuzz dialect install-systemd clean

$(BIN)/python:
	@$(PYTHON) -c '$(PY_IN_RANGE)' || { echo "make: $(PYTHON) is not Python $(PY_MIN) to $(PY_MAX)" >&2; exit 1; }
	$(PYTHON) -m venv $(VENV)

# ... and fill the compiled-kernel cache, so no run (and no test) compiles in its timed part
$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	$(BIN)/python -m auv_hil.link.wire.pymavlink_dialect   # tlogs readable in mavlogdump.py
	$(BIN)/auv-hil warm-cache
	touch $(STAMP)

install: $(STAMP)

# everything: what CI runs (.ci/run). Two workers (pytest-xdist), a test file to each as they
# free up: the real-time tests mostly wait on the clock, so two at once halve the wall time on
# 2 cores (worksteal, test by test, measured 20 s slower)
PYTEST := $(BIN)/python -m pytest -n 2 --dist loadfile
test: $(STAMP)
	$(PYTEST)

# the fast tier (tests not marked slow): every area, no real-time scenarios or campaigns
check: $(STAMP)
	$(PYTEST) -m "not slow"

sitl: $(STAMP)
	$(BIN)/auv-hil demo

lint: $(STAMP)
	$(BIN)/ruff check .

bench: $(STAMP)
	$(BIN)/python bench/run.py
	$(BIN)/python bench/ardusub_speed.py
	$(BIN)/auv-hil soak --pairs 8 --duration 300 --json bench/soak.json
	$(BIN)/auv-hil soak --find-max --duration 60 --json bench/soak-max.json

fuzz: $(STAMP)
	$(BIN)/auv-hil fuzz --cases 100000 --json bench/fuzz.json
	$(BIN)/auv-hil fuzz --cases 100000 --profile ardusub --json bench/fuzz-ardusub.json

# As root: the project in its own venv at PREFIX, units in UNITDIR, example configs and a
# signing key in SYSCONFDIR (existing ones are kept), each unit's kernel cache filled by the
# installed interpreter. Then: systemctl enable --now auv-hil-bridge
PREFIX    ?= /opt/auv-hil
SYSCONFDIR ?= /etc/auv-hil
UNITDIR   ?= /etc/systemd/system
install-systemd: $(STAMP)
	test -x $(PREFIX)/bin/python || $(PYTHON) -m venv $(PREFIX)
	$(PREFIX)/bin/python -m pip install --quiet .
	$(BIN)/python -m auv_hil.service.deploy --prefix $(PREFIX) --config-dir $(SYSCONFDIR) \
		--unit-dir $(UNITDIR) --source systemd
	! command -v systemctl >/dev/null || systemctl daemon-reload || true

dialect: $(STAMP)
	$(BIN)/python tools/gen_dialect.py

clean:
	rm -rf $(VENV) build *.egg-info
