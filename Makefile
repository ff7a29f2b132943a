# Two commands on a fresh machine: `make run` and `make test`. Both create .venv when missing
# and reinstall when pyproject.toml, setup.py or the compiled module's C source changed (the stamp
# file is older than one of them).
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test bench-smoke docs bench profile firmware-host firmware flash clean

# the Markdown files whose figures are generated from the committed outputs (cog blocks)
GENERATED = $(shell grep -l "\[\[\[cog" README.md docs/*.md)

$(STAMP): pyproject.toml setup.py autarep_hw/joint_loops.c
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
	$(BIN)/pytest -q -n 2 --dist loadgroup --durations=10

# the bench's quick run end to end, every key of its contract checked (tests/bench_smoke.py):
# not in `make test` (a minute of real-time runs); .ci/run runs it before the suite
bench-smoke: $(STAMP)
	$(BIN)/pytest -q tests/bench_smoke.py

# regenerate the figures the docs quote from the committed outputs, then build the site into
# out/site (warnings are errors: a broken link, anchor or API reference fails)
docs: $(STAMP)
	$(BIN)/cog -r $(GENERATED)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict

bench: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[dev,bench]'
	$(BIN)/autarep bench --json benchmarks/results.json --figures docs/figures
	$(BIN)/cog -r $(GENERATED)

profile: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[dev,bench]'
	$(BIN)/python -m pyinstrument -m autarep_hw.faces.cli sim --duration 6

# the bridge board's firmware for this machine (docs/firmware.md); --board c builds it on first use
firmware-host:
	$(MAKE) -C firmware all

# the board's binary for the NUCLEO-F446RE and for QEMU (Debian: gcc-arm-none-eabi
# libnewlib-arm-none-eabi; warnings are errors), with its flash and RAM use against the chip's
firmware:
	$(MAKE) -C firmware stm32 qemu size

# write it to a NUCLEO on USB through its ST-LINK (Debian: stlink-tools), then reset it;
# docs/firmware.md, "Flashing", has the openocd equivalent
flash: firmware
	@command -v st-flash >/dev/null || { echo "make flash: st-flash not found (Debian: apt install stlink-tools; or openocd -f board/st_nucleo_f4.cfg -c 'program firmware/build/stm32/bridge.elf verify reset exit')"; exit 2; }
	st-flash --reset write firmware/build/stm32/bridge.bin 0x08000000

clean:
	rm -rf $(VENV) out .pytest_cache .mypy_cache .ruff_cache firmware/build
