# The bridge board's firmware (docs/firmware.md). The core (core/) is the same source on every
# target; only the HAL (hal/<target>/) differs.
#
#   make host      build/host/libbridge.so (the core in the loop with the simulated arm, via
#                  sim_backend/c_board.py) and build/host/bench_exchange
#   make sanitize  the same library and the test tools with AddressSanitizer and UBSan
#   make stub      the core linked against the header-only stub HAL (what a new target starts from)
#   make objects   the core's objects alone (-Os), whose sections `autarep bench` reports
#   make stm32     build/stm32/bridge.elf and .bin for the NUCLEO-F446RE (arm-none-eabi-gcc), sizes
#   make qemu      build/qemu/bridge.elf: the same sources for QEMU's netduinoplus2 (STM32F405)
#   make model     build/model/libstm32_model.so: the NUCLEO build's HAL (hal/stm32) and core for
#                  Linux against the register model of test/stm32_model.c, with UBSan (the tests
#                  of tests/test_stm32_hal.py)
#   make size      the NUCLEO binary's flash and RAM use against the STM32F446RE's 512 KiB, 128 KiB
#   make check     all of these, the spec's vectors and the fuzzer's million frames
CC ?= cc
WARNINGS := -std=c11 -Wall -Wextra -Werror -Wconversion -Wsign-conversion -Wshadow \
            -Wstrict-prototypes -Wmissing-prototypes -Wdouble-promotion -pedantic
CORE := core/crc32.c core/cobs.c core/protocol.c core/board.c
HEADERS := $(wildcard core/*.h hal/host/*.h hal/stub/*.h boards/*.h)
HOST := $(CORE) hal/host/hal_host.c
SANITIZE := -O1 -g -fno-omit-frame-pointer -fsanitize=address,undefined -fno-sanitize-recover=all
B := build

OBJECTS := $(patsubst core/%.c,$(B)/objects/%.o,$(CORE))

ARM_CC ?= arm-none-eabi-gcc
ARM_OBJCOPY ?= arm-none-eabi-objcopy
ARM_SIZE ?= arm-none-eabi-size
ARM := -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16 -Os -ffunction-sections \
       -fdata-sections
ARM_LINK := -nostartfiles --specs=nano.specs -Wl,--gc-sections -Wl,--fatal-warnings \
            -Wl,--no-warn-rwx-segments -Lhal/stm32
STM32 := $(CORE) hal/stm32/hal_stm32.c hal/stm32/startup.c hal/stm32/main.c
NUCLEO := $(STM32) hal/stm32/joints_nucleo.c
QEMU := $(STM32) hal/stm32/joints_plant_link.c
STM32_HEADERS := $(HEADERS) $(wildcard hal/stm32/*.h hal/stm32/*.ld)

.PHONY: all host sanitize stub objects stm32 qemu model size check clean
all: host sanitize stub objects
objects: $(OBJECTS)
host: $(B)/host/libbridge.so $(B)/host/bench_exchange
sanitize: $(B)/sanitize/libbridge.so $(B)/sanitize/vectors $(B)/sanitize/fuzz_decoder
stub: $(B)/stub/stub_main

$(B)/host/libbridge.so: $(HOST) $(HEADERS)
	@mkdir -p $(@D)
	$(CC) $(WARNINGS) -O2 -fPIC -shared -o $@ $(HOST)

$(B)/host/bench_exchange: test/bench_exchange.c $(HOST) $(HEADERS)
	@mkdir -p $(@D)
	$(CC) $(WARNINGS) -O2 -o $@ test/bench_exchange.c $(HOST)

$(B)/sanitize/libbridge.so: $(HOST) $(HEADERS)
	@mkdir -p $(@D)
	$(CC) $(WARNINGS) $(SANITIZE) -fPIC -shared -o $@ $(HOST)

$(B)/sanitize/%: test/%.c $(HOST) $(HEADERS)
	@mkdir -p $(@D)
	$(CC) $(WARNINGS) $(SANITIZE) -o $@ $< $(HOST)

$(B)/stub/stub_main: hal/stub/stub_main.c $(CORE) $(HEADERS)
	@mkdir -p $(@D)
	$(CC) $(WARNINGS) -Os -o $@ hal/stub/stub_main.c $(CORE)

$(B)/objects/%.o: core/%.c $(HEADERS)
	@mkdir -p $(@D)
	$(CC) $(WARNINGS) -Os -c -o $@ $<

stm32: $(B)/stm32/bridge.bin
qemu: $(B)/qemu/bridge.elf

$(B)/stm32/bridge.elf: $(NUCLEO) $(STM32_HEADERS)
	@mkdir -p $(@D)
	$(ARM_CC) $(WARNINGS) $(ARM) $(ARM_LINK) -Thal/stm32/stm32f446re.ld -o $@ $(NUCLEO)
	$(ARM_SIZE) $@

$(B)/stm32/bridge.bin: $(B)/stm32/bridge.elf
	$(ARM_OBJCOPY) -O binary $< $@

$(B)/qemu/bridge.elf: $(QEMU) $(STM32_HEADERS)
	@mkdir -p $(@D)
	$(ARM_CC) $(WARNINGS) $(ARM) -DBRIDGE_TARGET_QEMU $(ARM_LINK) -Thal/stm32/stm32f405rg.ld \
	    -o $@ $(QEMU)
	$(ARM_SIZE) $@

# the register model's build: no ASan (its runtime must be preloaded into the Python process
# and the model maps fixed addresses), UBSan's runtime loads with the library
MODEL := $(CORE) hal/stm32/hal_stm32.c hal/stm32/joints_nucleo.c hal/stm32/main.c \
         test/stm32_model.c
model: $(B)/model/libstm32_model.so
$(B)/model/libstm32_model.so: $(MODEL) $(STM32_HEADERS)
	@mkdir -p $(@D)
	$(CC) $(WARNINGS) -O1 -g -fsanitize=undefined -fno-sanitize-recover=all -fPIC -shared \
	    -DSTM32_REGISTER_MODEL -o $@ $(MODEL)

FLASH_BYTES := 524288
RAM_BYTES := 131072
size: $(B)/stm32/bridge.elf
	@$(ARM_SIZE) $< | awk 'NR == 2 { printf "STM32F446RE: flash %d of %d bytes (%.1f %%), RAM %d of %d bytes (%.1f %%, static)\n", \
	    $$1 + $$2, $(FLASH_BYTES), 100 * ($$1 + $$2) / $(FLASH_BYTES), $$2 + $$3, $(RAM_BYTES), 100 * ($$2 + $$3) / $(RAM_BYTES) }'

check: all
	$(B)/stub/stub_main
	$(B)/sanitize/fuzz_decoder 1000000

clean:
	rm -rf $(B)
