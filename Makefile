# auv-hil: two commands on a fresh machine -- `make sitl` and `make test`.
PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: install test sitl lint bench fuzz dialect install-systemd clean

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
	$(BIN)/auv-hil fuzz --cases 100000 --profile ardusub --json bench/fuzz-ardusub.json

# As root: the project in its own venv at PREFIX, units in UNITDIR, example configs and a
# signing key in SYSCONFDIR (existing ones are kept). Then: systemctl enable --now auv-hil-bridge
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
