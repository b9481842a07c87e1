"""The port from reset (firmware/port/dg_port_start.S, dg_port_start.c): what the start-up sets up
itself, the interrupt entry the emulator takes as the core does, the transmit buffers' checks."""

import shutil

import pytest

pytest.importorskip("unicorn")
if shutil.which("powerpc-linux-gnu-gcc") is None:
    pytest.skip("powerpc-linux-gnu-gcc not installed (apt-get install gcc-powerpc-linux-gnu; .ci/run does)",
                allow_module_level=True)

from hil.budget import BudgetError, Emulator, build_elf  # noqa: E402
from hil.budget.isr import INTC_IACKR, STM_CNT, VEC_CAN, VEC_CRANK, VEC_PIT  # noqa: E402
from hil.budget.memory import MemoryModel  # noqa: E402

MB0 = 0xFFFC0080
TX = range(8, 32)


def _u32(emu, name, offset=0):
    return emu.read_u32(emu.symbols[name] + offset)


@pytest.fixture()
def booted():
    emu = Emulator(build_elf(), memory=MemoryModel())
    emu.boot(boot_law=1, lock_lines=[emu.symbols["dg_isr_crank"] >> 5, emu.symbols["dg_ivor4"] >> 5])
    return emu


def test_the_start_up_sets_up_the_chip_itself(booted):
    emu, sym = booted, booted.symbols
    # the vectors: IVPR the vector page, IVOR4 the INTC entry, every other IVOR the trap
    assert emu.ivpr == sym["__dg_vector_page"]
    assert emu.ivpr + emu.ivor[4] == sym["dg_ivor4"]
    assert all(emu.ivpr + emu.ivor[n] == sym["dg_ivor_trap"] for n in range(16) if n != 4)
    # the INTC's table base and the three sources' priorities (8-bit PSRn at +0x40)
    assert emu.read_u32(INTC_IACKR) == sym["dg_port_vectors"]
    psr = bytes(emu.uc.mem_read(0xFFF48040, 512))
    assert (psr[VEC_CRANK], psr[VEC_CAN], psr[VEC_PIT]) == (3, 2, 1)
    assert sum(psr) == 6
    # the cache on, the flash's two lines locked, the eDMA's rings in its destination registers
    assert emu.icache_on
    assert emu.memory.locked == {sym["dg_isr_crank"] >> 5, sym["dg_ivor4"] >> 5}
    assert emu.read_u32(0xFFF45010) == sym["dg_port_tooth_ring"]
    assert emu.read_u32(0xFFF45030) == sym["dg_port_cam_ring"]
    assert emu.read_u32(0xFFF4400C) == 0b111  # requests on for the teeth, the cam and the boost
    # FlexCAN out of freeze with 32 buffers: 0 receiving, 8-31 inactive transmitters, 0's interrupt on
    assert emu.read_u32(0xFFFC0000) & 0x5000003F == 31
    assert (emu.read_u32(MB0) >> 24) & 0xF == 0x4
    assert all((emu.read_u32(MB0 + 16 * mb) >> 24) & 0xF == 0x8 for mb in TX)
    assert emu.read_u32(0xFFFC0028) == 1
    # the PIT at 10 ms of the 150 MHz clock, running with its interrupt; the STM at 1 us
    assert emu.read_u32(0xC3FF0100) == 1_499_999 and emu.read_u32(0xC3FF0108) == 3
    assert emu.read_u32(0xFFF3C000) == (149 << 8) | 1
    # the stack in the SRAM's top 8 KB; interrupts on
    assert sym["__dg_stack_base"] <= emu.idle_sp < sym["__dg_stack_top"]
    assert emu.boot_cycles > 0 and emu.boot_instructions > 0


def test_the_run_time_is_the_firmwares_not_the_emulators(booted):
    """boot() fills the SRAM with 0xA5 before reset: .bss reads 0 and .data its initial values only
    because the start-up wrote them."""
    emu, sym = booted, booted.symbols
    bss = bytes(emu.uc.mem_read(sym["__dg_bss_start"], sym["__dg_bss_end"] - sym["__dg_bss_start"]))
    assert b"\xA5\xA5\xA5\xA5" not in bss  # every word cleared (the application has written some since)
    assert bytes(emu.uc.mem_read(sym["dg_port_tooth_ring"], 256)) == bytes(256)
    data_start, data_end, load = sym["__dg_data_start"], sym["__dg_data_end"], sym["__dg_data_load"]
    assert data_end > data_start
    assert bytes(emu.uc.mem_read(data_start, data_end - data_start)) == bytes(emu.uc.mem_read(load, data_end - data_start))
    # the application initialised with the flash's law, no governor steps yet
    assert _u32(emu, "dg_port_steps") == 0
    assert _u32(emu, "dg_port_spurious") == 0


def test_no_rchw_no_boot():
    emu = Emulator(build_elf(), memory=MemoryModel())
    emu.write_u32(0x00010000, 0)
    with pytest.raises(BudgetError, match="no RCHW"):
        emu.boot()


def test_an_interrupt_before_the_start_up_is_refused():
    emu = Emulator(build_elf(), memory=MemoryModel())
    with pytest.raises(BudgetError, match="before boot"):
        emu.interrupt()


def test_an_interrupt_enters_at_ivor4_and_returns_to_the_idle_loop(booted):
    emu, sym = booted, booted.symbols
    emu.write_u32(INTC_IACKR, sym["dg_port_vectors"] + 4 * VEC_PIT)
    emu.write_u32(STM_CNT, 1000)
    c0 = emu.total_cycles
    emu.interrupt()
    assert emu.total_cycles - c0 > 100
    from unicorn import ppc_const as P
    assert emu.uc.reg_read(P.UC_PPC_REG_PC) == emu.idle
    assert emu.uc.reg_read(P.UC_PPC_REG_MSR) & 0x8000  # rfi restored MSR[EE]
    assert emu.uc.reg_read(P.UC_PPC_REG_1) == emu.idle_sp


def test_a_spurious_source_is_counted_not_a_crash(booted):
    emu, sym = booted, booted.symbols
    emu.write_u32(INTC_IACKR, sym["dg_port_vectors"] + 4 * 12)  # eDMA channel 1's completion: never enabled
    emu.interrupt()
    assert _u32(emu, "dg_port_spurious") == 1


def _mode_frame(emu):
    """The first PIT interrupt after the start-up: the background sends EcuMode (one frame)."""
    emu.write_u32(INTC_IACKR, emu.symbols["dg_port_vectors"] + 4 * VEC_PIT)
    emu.write_u32(STM_CNT, 1000)
    emu.interrupt()


def test_a_frame_goes_into_a_free_transmit_buffer(booted):
    emu = booted
    _mode_frame(emu)
    busy = [mb for mb in TX if (emu.read_u32(MB0 + 16 * mb) >> 24) & 0xF == 0xC]
    assert len(busy) == 1
    assert _u32(emu, "dg_port_tx_dropped") == 0


def test_a_busy_transmit_buffer_is_never_overwritten(booted):
    emu = booted
    for mb in TX:  # every transmit buffer still sending, with a frame of its own
        emu.write_u32(MB0 + 16 * mb + 4, mb << 18)
        emu.write_u32(MB0 + 16 * mb, 0x0C080000)
    _mode_frame(emu)
    assert _u32(emu, "dg_port_tx_dropped") == 1
    assert all(emu.read_u32(MB0 + 16 * mb + 4) == mb << 18 for mb in TX)
