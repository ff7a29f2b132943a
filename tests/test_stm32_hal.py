"""The STM32 target's own code (firmware/hal/stm32: hal_stm32.c, joints_nucleo.c, main.c) run on
the host against the register model of firmware/test/stm32_model.c: the peripherals' registers
are memory at their reference-manual addresses that these tests set and read, and the tests play
the hardware's part — an ADC result, an encoder counter, the E-stop and fault inputs, the bytes
on the USART, SysTick's and TIM12's interrupts. Every path to "outputs off" is checked on the
registers the VNH5019 bridges are wired to: INA = INB = 0, the PWM compare above the period
(PWM held high: both low sides on, the winding shorted) and the brake release low."""

import ctypes
import math
import re
import shutil
import subprocess
from collections.abc import Iterator
from itertools import count
from pathlib import Path

import pytest

from autarep_hw.drivers import protocol as p
from autarep_hw.sim_backend.c_board import FIRMWARE_DIR, build_firmware
from tests.debian import require

LIBRARY = FIRMWARE_DIR / "build" / "model" / "libstm32_model.so"
_copies = count()

# the registers (RM0390), as firmware/hal/stm32/stm32f4.h has them
GPIO = {port: 0x40020000 + 0x400 * i for i, port in enumerate("ABCD")}
ODR, IDR = 0x14, 0x10
TIM = {1: 0x40010000, 2: 0x40000000, 3: 0x40000400, 4: 0x40000800, 5: 0x40000C00,
       8: 0x40010400, 10: 0x40014400, 11: 0x40014800, 12: 0x40001800, 13: 0x40001C00,
       14: 0x40002000}
TIM_CNT, TIM_ARR = 0x24, 0x2C
ADC1, ADC2 = 0x40012000, 0x40012100
ADC_SR, ADC_JDR1 = 0x00, 0x3C
RCC_CR, RCC_PLLCFGR, RCC_CSR = 0x40023800, 0x40023804, 0x40023874
FLASH_OPTKEYR, FLASH_OPTCR = 0x40023C08, 0x40023C14
IWDG_KR = 0x40003000
SYST_RVR, SYST_CVR = 0xE000E014, 0xE000E018
NVIC_IPR, SCB_SHPR3 = 0xE000E400, 0xE000ED20
USART2_CR1, USART2_BRR = 0x4000440C, 0x40004408
UID = 0x1FFF7A10
CSR = {"LPWR": 1 << 31, "WWDG": 1 << 30, "IWDG": 1 << 29, "SFT": 1 << 28, "POR": 1 << 27,
       "PIN": 1 << 26, "BOR": 1 << 25}
RMVF = 1 << 24
FAULT_MARK = 0xFA17C0DE

# the NUCLEO's wiring (joints_nucleo.c's table): each motor's INA, INB, PWM timer and channel,
# encoder timer; index 5 is the gripper
MOTORS = [(("C", 8), ("C", 9), 10, 1, 1), (("C", 10), ("C", 11), 11, 1, 2),
          (("C", 12), ("D", 2), 12, 1, 3), (("A", 10), ("A", 11), 12, 2, 4),
          (("A", 12), ("B", 2), 13, 1, 5), (("B", 12), ("B", 13), 14, 1, 8)]
BRAKE_RELEASE, ESTOP_OPEN, DRIVER_OK = ("B", 10), ("C", 4), ("C", 5)
PWM_PERIOD = 4200                    # ARR + 1: a compare at or above it holds the output high
STALL_UNM = (10_000_000, 20_000_000, 10_000_000, 4_000_000, 1_000_000)   # boards/autarep.h
STALL_MA = 3000
N = 5


def reg(addr: int) -> ctypes.c_uint32:
    return ctypes.c_uint32.from_address(addr)


@pytest.fixture(scope="module")
def library() -> Path:
    build_firmware("model")
    return LIBRARY


class Nucleo:
    """One power-up of the NUCLEO build: a fresh copy of the library (its own static state) on
    registers zeroed by it, the inputs healthy (the drivers' fault line high, the E-stop loop
    closed) unless told otherwise, then main's start-up; the test is the hardware."""

    def __init__(self, library: Path, tmp: Path, csr: int = CSR["POR"] | CSR["PIN"],
                 fault_mark: int = 0, hse: bool = True, optcr: int = 0x0FFFAAED,
                 start: bool = True) -> None:
        copy = tmp / f"stm32_model_{next(_copies)}.so"
        shutil.copy(library, copy)
        self.lib = ctypes.CDLL(str(copy))
        assert ctypes.c_int.in_dll(self.lib, "model_mapped").value == 1, \
            "the register model could not map the peripherals' addresses"
        self.hal = ctypes.c_void_p.in_dll(self.lib, "stm32_hal")
        self.hal_ptr = ctypes.addressof(self.hal)
        for name in ("hal_fault_inputs",):
            getattr(self.lib, name).restype = ctypes.c_uint16
        self.lib.stm32_hse_running.restype = ctypes.c_bool
        self.lib.stm32_tx_room.restype = ctypes.c_size_t
        self.lib.model_usart_transmit.restype = ctypes.c_size_t
        self.lib.model_usart_transmit.argtypes = [ctypes.c_char_p, ctypes.c_size_t]
        self.lib.model_usart_receive.argtypes = [ctypes.c_char_p, ctypes.c_size_t]
        ctypes.c_int.in_dll(self.lib, "model_hse_present").value = int(hse)
        reg(RCC_CSR).value = csr
        reg(FLASH_OPTCR).value = optcr
        ctypes.c_uint32.in_dll(self.lib, "stm32_fault_mark").value = fault_mark
        self.set_input(DRIVER_OK, True)
        self.set_input(ESTOP_OPEN, False)
        self.adc = [0] * 6
        self.decoder = p.Decoder()
        if start:
            self.lib.stm32_board_start()

    # -- the pins, the timers, the interrupts ---------------------------------------------
    @staticmethod
    def pin(where: tuple[str, int]) -> bool:
        return bool(reg(GPIO[where[0]] + ODR).value >> where[1] & 1)

    @staticmethod
    def set_input(where: tuple[str, int], high: bool) -> None:
        idr = reg(GPIO[where[0]] + IDR)
        idr.value = idr.value | 1 << where[1] if high else idr.value & ~(1 << where[1])

    @staticmethod
    def compare(k: int) -> int:
        _, _, timer, channel, _ = MOTORS[k]
        return reg(TIM[timer] + 0x30 + 4 * channel).value

    def motor_off(self, k: int) -> bool:
        """Off as protocol.md §6 and the VNH5019 mean it: no high side, both low sides on."""
        ina, inb, *_ = MOTORS[k]
        return not self.pin(ina) and not self.pin(inb) and self.compare(k) >= PWM_PERIOD

    def all_off(self) -> bool:
        return all(self.motor_off(k) for k in range(6)) and not self.pin(BRAKE_RELEASE)

    def driving(self, k: int) -> bool:
        ina, inb, *_ = MOTORS[k]
        return (self.pin(ina) != self.pin(inb)) and 0 < self.compare(k) < PWM_PERIOD

    @staticmethod
    def set_encoder(k: int, counts: int) -> None:
        reg(TIM[MOTORS[k][4]] + TIM_CNT).value = counts & 0xFFFF

    def current_sense(self) -> None:
        """One PWM period's current-sense interrupt, the conversion holding self.adc."""
        for i, value in enumerate(self.adc[:4]):
            reg(ADC1 + ADC_JDR1 + 4 * i).value = value
        for i, value in enumerate(self.adc[4:]):
            reg(ADC2 + ADC_JDR1 + 4 * i).value = value
        reg(ADC1 + ADC_SR).value = 1 << 2                     # JEOC
        self.lib.TIM8_BRK_TIM12_IRQHandler()

    def tick(self, ticks: int = 1, sense: bool = True) -> None:
        """SysTick's interrupts, each after two current-sense periods (the ms holds 20)."""
        for _ in range(ticks):
            if sense:
                self.current_sense()
                self.current_sense()
            reg(SYST_CVR).value = reg(SYST_RVR).value          # the ms just reloaded
            self.lib.SysTick_Handler()

    # -- the host link ----------------------------------------------------------------------
    def send(self, data: bytes) -> None:
        self.lib.model_usart_receive(data, len(data))

    def wire(self, max_bytes: int = 1 << 20) -> bytes:
        out = ctypes.create_string_buffer(max_bytes)
        n = self.lib.model_usart_transmit(out, max_bytes)
        return out.raw[:n]

    def ask(self, message: p.Message) -> p.Message:
        """A request, the main loop until it has nothing to do, the reply off the wire."""
        self.send(p.encode(message))
        for _ in range(8):
            self.lib.stm32_board_pass()
        (reply,) = [m for m in self.decoder.feed(self.wire()) if isinstance(m, p.Message)]
        return reply

    def enable_and_drive(self, torque: tuple[int, ...] = (2000, -2000, 1000, -500, 100)) -> None:
        assert isinstance(ask := self.ask(p.Enable()), p.Ack) and ask.result == p.ACK_OK
        state = self.ask(p.Command(1, torque, 30000))
        assert isinstance(state, p.State) and state.status & p.ENABLED
        assert all(self.driving(k) for k in range(N) if torque[k]) and self.pin(BRAKE_RELEASE)


@pytest.fixture
def nucleo(library: Path, tmp_path: Path) -> Iterator[Nucleo]:
    yield Nucleo(library, tmp_path)


def test_power_up_before_the_host_speaks_leaves_every_output_off(nucleo: Nucleo) -> None:
    assert nucleo.all_off()
    nucleo.tick(100)
    assert nucleo.all_off()
    state = nucleo.ask(p.Poll())
    assert isinstance(state, p.State) and state.status == 0
    assert nucleo.all_off()


def test_every_adc_value_gives_its_current_and_over_8_a_trips(nucleo: Nucleo) -> None:
    """ADC 0 … 4095 → the current (0 … 23.57 A, no 32-bit wrap: before the fix it wrapped from
    ADC 1302 on and could not reach 8 A) → the torque read, and the over-current decision."""
    torque = (ctypes.c_int32 * N)()
    last = -1
    for value in range(4096):
        nucleo.adc = [value] * 6
        nucleo.tick()
        nucleo.lib.hal_read_torque_unm(nucleo.hal_ptr, torque, N)
        milliamps = value * 3300 * 1000 // (4095 * 140)
        assert abs(torque[1]) == milliamps * STALL_UNM[1] // STALL_MA, value
        assert abs(torque[1]) >= last                          # monotonic: no wrap anywhere
        last = abs(torque[1])
        tripped = bool(nucleo.lib.hal_fault_inputs(nucleo.hal_ptr) & p.OVERCURRENT)
        assert tripped == (milliamps > 8000), value
    assert last == 23571 * STALL_UNM[1] // STALL_MA
    # the first ADC value over 8 A is 1390 (8.001 A)
    assert 1389 * 3300 * 1000 // (4095 * 140) <= 8000 < 1390 * 3300 * 1000 // (4095 * 140)


def test_one_sample_over_the_limit_within_a_tick_trips(nucleo: Nucleo) -> None:
    """The trip is on the peak sample, not the tick's mean: one PWM period of a short."""
    nucleo.enable_and_drive()
    nucleo.current_sense()
    nucleo.adc[2] = 4000
    nucleo.current_sense()
    nucleo.adc[2] = 0
    nucleo.tick(sense=False)
    state = nucleo.ask(p.Poll())
    assert isinstance(state, p.State) and state.status & p.OVERCURRENT
    assert nucleo.all_off()


OFF_PATHS = ["disable", "watchdog", "overcurrent", "driver_fault", "estop", "dead_current_sense",
             "fault_handler"]


@pytest.mark.parametrize("path", OFF_PATHS)
def test_every_path_to_outputs_off_brakes_every_motor_and_engages_the_brake(
        nucleo: Nucleo, path: str) -> None:
    nucleo.enable_and_drive()
    if path == "disable":
        assert isinstance(ack := nucleo.ask(p.Disable()), p.Ack) and ack.result == p.ACK_OK
    elif path == "watchdog":
        nucleo.tick(31)                                   # the default 30 ms, no Command
    elif path == "overcurrent":
        nucleo.adc[0] = 2000                              # 11.5 A
        nucleo.tick()
    elif path == "driver_fault":
        nucleo.set_input(DRIVER_OK, False)                # a VNH5019's EN/DIAG pulled low
        nucleo.tick()
    elif path == "estop":
        nucleo.set_input(ESTOP_OPEN, True)
        nucleo.tick()
    elif path == "dead_current_sense":
        nucleo.tick(2, sense=False)                       # TIM12's interrupt stopped
    else:
        assert nucleo.lib.model_call_fault_handler() == 1     # ends waiting for the IWDG
        assert ctypes.c_uint32.in_dll(nucleo.lib, "stm32_fault_mark").value == FAULT_MARK
        assert ctypes.c_uint32.in_dll(nucleo.lib, "model_primask").value == 1
    assert nucleo.all_off(), path
    if path != "fault_handler":
        nucleo.tick(5)                                    # and it stays off
        assert nucleo.all_off(), path
        state = nucleo.ask(p.Poll())
        assert isinstance(state, p.State) and not state.status & p.ENABLED


def test_the_estop_opening_between_ticks_cuts_the_outputs_at_the_next_tick(
        nucleo: Nucleo) -> None:
    """The brake release is gated by the E-stop input whatever the core asked, and a Command
    that comes before the tick sees it (drive() reads the input)."""
    nucleo.enable_and_drive()
    nucleo.set_input(ESTOP_OPEN, True)
    state = nucleo.ask(p.Command(2, (3000, 0, 0, 0, 0)))
    assert isinstance(state, p.State)
    assert nucleo.all_off()


def test_enable_with_the_estop_open_is_refused_and_never_releases_the_brake(
        nucleo: Nucleo) -> None:
    nucleo.tick()
    nucleo.set_input(ESTOP_OPEN, True)                    # pressed after the last tick
    sets = ctypes.c_uint32 * 4
    history = sets.in_dll(nucleo.lib, "model_bsrr_sets")
    history[:] = [0, 0, 0, 0]
    ack = nucleo.ask(p.Enable())
    assert isinstance(ack, p.Ack) and ack.result == p.ACK_REFUSED
    assert ack.status & p.DRIVER_FAULT and ack.status & p.FAULT_LATCHED
    assert not history[1] & 1 << BRAKE_RELEASE[1]        # PB10 was never set, not for a moment
    for ina, inb, *_ in MOTORS:
        for port, pin in (ina, inb):
            assert not history["ABCD".index(port)] & 1 << pin
    assert nucleo.all_off()


RESETS = [("POR", 0), ("PIN", 0), ("IWDG", 1), ("WWDG", 1), ("BOR", 3), ("SFT", 4),
          ("LPWR", 5)]


@pytest.mark.parametrize("flag,cause", RESETS)
def test_a_reset_other_than_power_on_latches_board_reset_and_says_why(
        library: Path, tmp_path: Path, flag: str, cause: int) -> None:
    csr = CSR[flag] | CSR["PIN"] | (CSR["BOR"] if flag == "POR" else 0)
    nucleo = Nucleo(library, tmp_path, csr=csr)
    identity = nucleo.ask(p.Hello(p.PROTOCOL_VERSION))
    assert isinstance(identity, p.Identity) and identity.reset_cause == cause
    assert reg(RCC_CSR).value & RMVF                      # the flags cleared for the next boot
    ack = nucleo.ask(p.Enable())
    assert isinstance(ack, p.Ack)
    if cause == p.RESET_POWER_ON:
        assert ack.result == p.ACK_OK
    else:
        assert ack.result == p.ACK_REFUSED and ack.status == p.BOARD_RESET | p.FAULT_LATCHED
        assert nucleo.all_off()
        assert isinstance(cleared := nucleo.ask(p.ClearFault()), p.Ack)
        assert cleared.result == p.ACK_OK


def test_a_fault_handler_then_its_watchdog_reset_is_told_apart_from_a_hung_loop(
        library: Path, tmp_path: Path) -> None:
    """The handler's mark survives in .noinit RAM: the next boot's IWDG reset is the fault
    handler's (cause 2), and the mark is cleared so the boot after is a plain watchdog's."""
    faulted = Nucleo(library, tmp_path)
    assert faulted.lib.model_call_fault_handler() == 1
    mark = ctypes.c_uint32.in_dll(faulted.lib, "stm32_fault_mark").value
    after = Nucleo(library, tmp_path, csr=CSR["IWDG"] | CSR["PIN"], fault_mark=mark)
    identity = after.ask(p.Hello(p.PROTOCOL_VERSION))
    assert isinstance(identity, p.Identity) and identity.reset_cause == 2
    assert ctypes.c_uint32.in_dll(after.lib, "stm32_fault_mark").value == 0


def test_encoder_counts_across_16_bit_wraps_both_ways(nucleo: Nucleo) -> None:
    """Each joint's 16-bit counter extended to the State's i32: 20 000 counts a tick (65× the
    fastest joint's no-load speed, 307 counts a ms; the limit is 32 767) for 300 ticks out and
    back, every wrap of the hardware counter crossed."""
    truth = [0] * N
    for step in [20_000] * 300 + [-20_000] * 450:
        for k in range(N):
            truth[k] += step * (1 if k % 2 == 0 else -1)
            nucleo.set_encoder(k, truth[k])
        nucleo.tick()
        state = nucleo.ask(p.Poll())
        assert isinstance(state, p.State)
        assert list(state.counts) == [p.wrap_i32(t) for t in truth]
    assert truth[0] == -3_000_000


def test_a_count_between_ticks_is_read_at_the_sample(nucleo: Nucleo) -> None:
    nucleo.tick()
    nucleo.set_encoder(0, 1234)                           # moved since the tick
    state = nucleo.ask(p.Poll())
    assert isinstance(state, p.State) and state.counts[0] == 1234


def test_the_back_emf_feed_forward_follows_the_speed_every_tick_without_a_command(
        nucleo: Nucleo) -> None:
    """Zero torque commanded: the duty is the back-EMF's share of the joint's speed, recomputed
    at each tick from the encoder (a host that stalls leaves no stale feed-forward)."""
    nucleo.enable_and_drive((0, 0, 0, 0, 0))
    duties = []
    for speed in (0, 100, 200, 300):                      # counts a tick on the waist
        nucleo.set_encoder(0, reg(TIM[1] + TIM_CNT).value + speed)
        nucleo.tick()
        duties.append(nucleo.compare(0))
    # waist: 942 rad/s / 150 no-load, 307 200 counts a rev: 100 counts a ms = 2.05 rad/s, 32.6 %
    share = 100 * 2 * math.pi * 1000 / 307_200 / (942 / 150)
    assert duties[0] == 0
    assert duties[1:] == [pytest.approx(PWM_PERIOD * share * k, abs=1.5) for k in (1, 2, 3)]


def test_the_torque_read_is_the_current_signed_by_the_direction_driven(nucleo: Nucleo) -> None:
    nucleo.enable_and_drive((2000, -2000, 1000, -500, 100))
    nucleo.adc = [500] * 6                                # 2.878 A on every motor
    nucleo.tick()
    torque = (ctypes.c_int32 * N)()
    nucleo.lib.hal_read_torque_unm(nucleo.hal_ptr, torque, N)
    amps = 500 * 3300 * 1000 // (4095 * 140)
    assert list(torque) == [sign * (amps * STALL_UNM[k] // STALL_MA)
                            for k, sign in enumerate((1, -1, 1, -1, 1))]


def test_the_iwdg_is_kicked_by_the_tick_only_while_the_main_loop_passes(nucleo: Nucleo) -> None:
    kicks = []
    for tick in range(30):
        reg(IWDG_KR).value = 0
        if tick < 5:
            nucleo.lib.stm32_board_pass()                 # the loop runs, then hangs
        nucleo.tick()
        kicks.append(reg(IWDG_KR).value == 0xAAAA)
    assert kicks == [True] * 14 + [False] * 16            # 10 silent ticks, then no kick


def test_a_poll_flood_keeps_the_tick_the_watchdog_and_every_reply_whole(nucleo: Nucleo) -> None:
    """10 s of back-to-back Polls at 2 Mbaud (a 7-byte frame every 35 µs: 28 a ms) against the
    transmitter's 200 bytes a ms: the replies cannot keep up. The tick still runs every ms (its
    interrupt is masked only while one byte is handled), the protocol watchdog trips 30 ms after
    the last Command, the IWDG is kicked every tick, the main loop answers only what it has room
    to send (no reply cut short), and the receive ring's overflow is counted."""
    nucleo.enable_and_drive()
    poll = p.encode(p.Poll())
    flood = poll * 28
    basepri = ctypes.c_uint32.in_dll(nucleo.lib, "model_basepri")
    frames, status = 0, 0
    for ms in range(10_000):
        nucleo.send(flood)
        for _ in range(4):
            nucleo.lib.stm32_board_pass()
            assert basepri.value == 0                     # the tick is unmasked between bytes
        replies = [m for m in nucleo.decoder.feed(nucleo.wire(200)) if isinstance(m, p.Message)]
        assert all(isinstance(m, p.State) for m in replies)
        frames += len(replies)
        status = replies[-1].status if replies else status
        reg(IWDG_KR).value = 0
        nucleo.tick()
        assert reg(IWDG_KR).value == 0xAAAA, ms
        if ms == 29:
            assert nucleo.driving(0)
        if ms == 31:
            assert nucleo.all_off()                       # the protocol watchdog tripped
    assert nucleo.decoder.stats.crc_errors == 0 and nucleo.decoder.stats.framing_errors == 0
    assert 10_000 * 200 // 62 * 0.9 < frames <= 10_000 * 200 // 62   # the wire's rate
    assert nucleo.lib.stm32_rx_overflows() > 0
    assert status & p.WATCHDOG and not status & p.ENABLED


def test_the_main_loop_sleeps_only_with_nothing_to_do_and_wakes_on_what_comes(
        nucleo: Nucleo) -> None:
    wfi = ctypes.c_uint32.in_dll(nucleo.lib, "model_wfi_count")
    masked = ctypes.c_uint32.in_dll(nucleo.lib, "model_masked_wfi_count")
    nucleo.lib.stm32_board_pass()
    assert wfi.value == masked.value == 1                 # nothing to do: sleep, masked (an
    #                                                       interrupt then still ends the WFI)
    nucleo.send(bytes(100))                               # 100 delimiters: more than a pass
    nucleo.lib.stm32_board_pass()                         # takes (64), nothing to answer
    assert wfi.value == 1                                 # bytes wait: no sleep
    nucleo.send(p.encode(p.Poll()) * 20)                  # more replies than the ring holds
    for _ in range(4):
        nucleo.lib.stm32_board_pass()
    assert nucleo.lib.stm32_tx_room() < p.MAX_FRAME + 1   # full: it sleeps until TXE wakes it
    assert wfi.value > 1
    assert ctypes.c_uint32.in_dll(nucleo.lib, "model_primask").value == 0


def test_the_clock_tree_the_priorities_and_the_link(library: Path, tmp_path: Path) -> None:
    nucleo = Nucleo(library, tmp_path)
    assert nucleo.lib.stm32_hse_running()
    pll = reg(RCC_PLLCFGR).value
    assert pll & 1 << 22 and pll & 0x3F == 4 and pll >> 6 & 0x1FF == 168   # HSE 8 MHz / 4 × 168
    assert reg(RCC_CR).value & 1 << 18                    # bypass: the ST-LINK's MCO
    assert reg(USART2_BRR).value == 0x25                  # 42 MHz / (8 × 2.625) = 2 Mbaud
    assert reg(NVIC_IPR + 38).value & 0xFF == 0x00        # USART2: the most urgent
    assert ctypes.c_uint8.from_address(NVIC_IPR + 43).value == 0x40   # current sense
    assert reg(SCB_SHPR3).value >> 24 == 0x80             # SysTick: below both
    no_hse = Nucleo(library, tmp_path, hse=False)
    assert not no_hse.lib.stm32_hse_running()
    pll = reg(RCC_PLLCFGR).value
    assert not pll & 1 << 22 and pll & 0x3F == 8          # HSI 16 MHz / 8 × 168


def test_brown_out_reset_is_set_to_level_3_once(library: Path, tmp_path: Path) -> None:
    Nucleo(library, tmp_path)                             # the factory default: BOR off (11)
    assert reg(FLASH_OPTCR).value & 0xC == 0              # level 3: 2.70 V
    assert reg(FLASH_OPTCR).value & 0x2 and reg(FLASH_OPTKEYR).value == 0x4C5D6E7F
    Nucleo(library, tmp_path, optcr=0x0FFFAAE1)           # level 3 already
    assert reg(FLASH_OPTKEYR).value == 0                  # the option bytes not rewritten


def test_the_uid_is_the_96_bits_at_uid_base_in_address_order(library: Path,
                                                             tmp_path: Path) -> None:
    nucleo = Nucleo(library, tmp_path, start=False)
    ctypes.memmove(UID, bytes(range(1, 13)), 12)
    nucleo.lib.stm32_board_start()
    identity = nucleo.ask(p.Hello(p.PROTOCOL_VERSION))
    assert isinstance(identity, p.Identity) and identity.uid == bytes(range(1, 13))


def test_the_fault_handler_uses_no_stack_and_calls_nothing() -> None:
    """The ARM binary's Fault_Handler (objdump): register stores only — no push, no use of sp,
    no call — ending in a branch to itself (the wait for the IWDG)."""
    require([] if shutil.which("arm-none-eabi-objdump") else ["gcc-arm-none-eabi"],
            "the fault handler's disassembly")
    build_firmware("stm32")
    listing = subprocess.run(["arm-none-eabi-objdump", "-d", "--no-show-raw-insn",
                              str(FIRMWARE_DIR / "build" / "stm32" / "bridge.elf")],
                             capture_output=True, text=True, check=True).stdout
    body = re.search(r"<Fault_Handler>:\n(.*?)\n\n", listing, re.S)
    assert body is not None
    lines = [line.split("\t", 1)[1] for line in body.group(1).splitlines() if "\t" in line]
    code = [line for line in lines if not line.startswith(".word")]
    assert code[0].startswith("cpsid")
    for line in code:
        mnemonic = line.split()[0]
        assert mnemonic not in {"push", "pop", "bl", "blx", "stmdb", "stmia"}, line
        assert "sp" not in re.split(r"[\s,\[\]!]+", line), line
    stores = [line for line in code if line.startswith("str")]
    assert len(stores) >= 6 * 3 + 2                       # 6 motors × 3, the brake, the mark
    assert re.match(r"b(\.n)?\s+([0-9a-f]+)", code[-1])
    last = body.group(1).splitlines()[-1 - sum(1 for x in lines if x.startswith(".word"))]
    address, target = last.split(":")[0].strip(), code[-1].split()[1]
    assert int(address, 16) == int(target, 16)            # b . : waits for the IWDG


def test_the_board_measures_its_tick_and_its_requests_for_the_host(nucleo: Nucleo) -> None:
    """GetTiming (v5): the DWT's cycles at 168 MHz, max and mean since the last read. The
    model's counter advances 10 cycles a pin write, so the figures are known: a tick with the
    outputs off writes 13 pins (INA and INB of six motors, the brake release) — 130 cycles; a
    Poll writes none; an Enable drives every output (13 writes), then the gripper's loop the
    gripper alone (2): 150; a Command every output: 130 (the gripper's loop no longer drives the
    joints again)."""
    nucleo.tick(10)
    timing = nucleo.ask(p.GetTiming())
    assert isinstance(timing, p.Timing) and timing.clock_hz == 168_000_000
    assert timing.tick_max == timing.tick_mean == 130
    nucleo.ask(p.Poll())
    polled = nucleo.ask(p.GetTiming())                 # since the last read: its own handling
    assert isinstance(polled, p.Timing)                # and the Poll's, no tick
    assert (polled.tick_max, polled.exchange_max, polled.exchange_mean) == (0, 0, 0)
    nucleo.enable_and_drive()
    driven = nucleo.ask(p.GetTiming())
    assert isinstance(driven, p.Timing)
    # since the last read: that GetTiming's own handling (0), the Enable (150), the Command (130)
    assert (driven.exchange_max, driven.exchange_mean) == (150, (0 + 150 + 130) // 3)
