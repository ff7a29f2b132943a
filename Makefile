# Two commands on a fresh machine: `make run` and `make test`. Both create .venv when missing
# and reinstall when pyproject.toml changed (the stamp file is older than it).
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test bench profile firmware-host clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

# on a terminal the dashboard (the simulated arm, moving); without one (a pipe, CI) the demo table
run: $(STAMP)
	if [ -t 0 ] && [ -t 1 ]; then $(BIN)/autarep dashboard; else $(BIN)/autarep demo --out out/demo; fi

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy
	$(BIN)/pytest -q

bench: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[dev,bench]'
	$(BIN)/autarep bench --json benchmarks/results.json --figures docs/figures

profile: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[dev,bench]'
	$(BIN)/python -m pyinstrument -m autarep_hw.faces.cli sim --duration 6

# the bridge board's firmware for this machine (docs/firmware.md); --board c builds it on first use
firmware-host:
	$(MAKE) -C firmware all

clean:
	rm -rf $(VENV) out .pytest_cache .mypy_cache .ruff_cache firmware/build
