"""The memory system of the cycle model (hil/budget/memory.py): synthetic access patterns with
known misses, the timing file's [memory] section, and a cross-check on a hand-countable loop in
the emulator (dg_b_sum: the lines it touches miss once, cold, and never warm)."""

import shutil
from pathlib import Path

import pytest

from hil.budget.elf import BudgetError
from hil.budget.memory import FLASH, SRAM, MemoryConfig, MemoryModel, load_memory

LINE = 32
BASE = FLASH[0] + 0x10000


def lines_of_one_set(cfg: MemoryConfig, n: int) -> list[int]:
    """n flash addresses that map to the same cache set."""
    return [BASE + i * cfg.sets * cfg.line_bytes for i in range(n)]


def test_a_cold_line_misses_once_and_then_hits():
    m = MemoryModel(MemoryConfig(flash_prefetch=False, flash_page_buffers=0))
    # two 16-byte pages, each an array access at 4 read wait states (4 + 1) and its second beat
    assert m.fetch(BASE) == m.cfg.flash_fill_cycles == 2 * (4 + 1 + 1) == 12
    assert m.fetch(BASE + 4) == 0 and m.fetch(BASE + 28) == 0  # the same line
    assert m.fetch(BASE + LINE) == 12 and m.fetch_misses == 2
    m.invalidate()
    assert m.fetch(BASE) == 12  # cold again


def test_prefetch_serves_the_first_page_of_the_next_line():
    m = MemoryModel(MemoryConfig())
    assert m.fetch(BASE) == 12
    # the page after the line was prefetched into a buffer: its 2 beats; the line's second page from the array
    assert m.fetch(BASE + LINE) == 2 + 6
    assert m.fetch(BASE + 5 * LINE) == 12  # not sequential: the array for both pages


def test_a_line_whose_pages_are_buffered_costs_the_beats_alone():
    m = MemoryModel(MemoryConfig(flash_prefetch=False))
    assert m.load(BASE) == 5 and m.load(BASE + 16) == 5  # data reads fill two page buffers (4 wait states + 1)
    assert m.fetch(BASE) == m.cfg.beats == 4  # the line's two pages are in them: the shared buffers serve the fetch


def test_four_page_buffers_keep_the_four_pages_used_last():
    m = MemoryModel(MemoryConfig())
    pages = [BASE + 0x1000 * i for i in range(5)]
    assert [m.load(a) for a in pages[:4]] == [5] * 4
    assert [m.load(a) for a in pages[:4]] == [0] * 4  # four buffers hold four pages
    assert m.load(pages[4]) == 5  # a fifth evicts the least recently used one (pages[0])
    assert m.load(pages[1]) == 0 and m.load(pages[0]) == 5


def test_the_crossbar_is_charged_on_every_bus_access_when_set():
    m = MemoryModel(MemoryConfig(crossbar_cycles=1, flash_prefetch=False, flash_page_buffers=0))
    assert m.fetch(BASE) == 12 + 1
    assert m.load(SRAM[0]) == 1 + 1 and m.store(SRAM[0]) == 1 + 1 and m.load(0xFFF48010) == 6 + 1


@pytest.mark.parametrize("policy", ["lru", "round-robin"])
def test_three_lines_in_a_two_way_set_thrash(policy):
    cfg = MemoryConfig(replacement=policy, flash_prefetch=False, flash_page_buffers=0)
    m = MemoryModel(cfg)
    a, b, c = lines_of_one_set(cfg, 3)
    for addr in (a, b, c, a, b, c):
        m.fetch(addr)
    assert m.fetch_misses == 6  # a 2-way set holding three lines in turn: every access misses
    m = MemoryModel(cfg)
    for addr in (a, b, a, b, a, b):
        m.fetch(addr)
    assert m.fetch_misses == 2  # two lines fit


def test_lru_keeps_the_line_used_last():
    cfg = MemoryConfig(replacement="lru", flash_prefetch=False, flash_page_buffers=0)
    m = MemoryModel(cfg)
    a, b, c = lines_of_one_set(cfg, 3)
    for addr in (a, b, a, c):  # c evicts b, the least recently used
        m.fetch(addr)
    assert m.fetch(a) == 0 and m.fetch(b) > 0


def test_data_reads_and_writes_by_region():
    m = MemoryModel(MemoryConfig())
    assert m.load(BASE + 0x100) == 5  # flash array access: wait states + 1
    assert m.load(BASE + 0x104) == 0  # a page buffer holds the page
    assert m.load(BASE + 0x110) == 5  # the next page: no data prefetch (DPFEN = 0)
    assert m.load(SRAM[0] + 8) == 1 and m.store(SRAM[0]) == 1  # one SRAM wait state at 150 MHz
    assert m.store(0x5000_FF00) == 1 and m.load(0x5000_FF00) == 1  # the emulator's stack stands for the SRAM stack
    assert m.load(0xFFF48010) == 6 and m.store(0xFFF48018) == 2  # the peripheral bridge
    assert m.store(BASE) == 3  # flash write wait states
    assert m.load(0x6000_0000) == 0  # no memory of the map: nothing
    assert m.stall == 5 + 5 + 1 + 1 + 1 + 1 + 6 + 2 + 3


def test_the_packaged_timing_file_gives_the_memory_section():
    cfg = load_memory()
    assert (cfg.icache_bytes, cfg.icache_ways, cfg.line_bytes, cfg.flash_wait_states) == (8192, 2, 32, 4)
    assert (cfg.flash_page_bytes, cfg.flash_page_buffers, cfg.sram_wait_states, cfg.flash_write_wait_states) == \
        (16, 4, 1, 3)
    assert cfg.flash_prefetch and not cfg.flash_data_prefetch
    assert cfg.sets == 128


@pytest.mark.parametrize("text, match", [
    ("[memory]\nicache_bytes = 8192\n", r"missing"),
    ("[memory]\n" + "\n".join(f"{k} = {v!r}".replace("True", "true").replace("False", "false").replace("'", '"')
                              for k, v in {**vars(MemoryConfig()), "line_bytes": 24}.items()) + "\n",
     r"line_bytes = 24: a power of two"),
    ("[memory]\n" + "\n".join(f"{k} = {v!r}".replace("True", "true").replace("False", "false").replace("'", '"')
                              for k, v in {**vars(MemoryConfig()), "replacement": "random"}.items()) + "\n",
     r"replacement = 'random'"),
])
def test_a_bad_memory_section_is_refused_by_name(tmp_path, text, match):
    f = tmp_path / "t.toml"
    f.write_text(text)
    with pytest.raises(BudgetError, match=match):
        load_memory(f)


def test_a_timing_file_without_a_memory_section_takes_the_default(tmp_path):
    f = tmp_path / "t.toml"
    f.write_text("[cycles]\ninteger = 1\n")
    assert load_memory(f) == MemoryConfig()


@pytest.mark.skipif(shutil.which("powerpc-linux-gnu-gcc") is None, reason="powerpc-linux-gnu-gcc not installed")
def test_the_emulator_charges_the_lines_a_hand_countable_loop_touches():
    pytest.importorskip("unicorn")
    from hil.budget import Emulator, build_elf

    m = MemoryModel(MemoryConfig())
    emu = Emulator(build_elf(), memory=m)
    emu.write("dg_b_vec", b"".join((i + 1).to_bytes(4, "big") for i in range(16)))
    start = emu.symbols["dg_b_sum"]
    executed: list[int] = []
    emu.uc.hook_add(__import__("unicorn").UC_HOOK_CODE, lambda uc, a, s, u: executed.append(a))
    m.invalidate()
    emu.reset_counts()
    assert emu.call("dg_b_sum", 16) == sum(range(1, 17))
    lines = sorted({a >> 5 for a in executed if a >= start})
    # each line of dg_b_sum's code the loop runs through misses once; a line right after a missed one
    # has its first page prefetched (2 beats) and its second from the array (6), any other both from the array
    expected = sum(2 + 6 if i and lines[i - 1] == ln - 1 else 12 for i, ln in enumerate(lines))
    assert m.fetch_misses == len(lines) >= 2
    assert m.fetch_stall == expected
    assert m.load_stall == 16 * m.cfg.sram_wait_states  # dg_b_vec is in SRAM: one wait state per element
    expected += m.load_stall + m.store_stall
    assert emu.mem_cycles == expected and emu.total_cycles == emu.cycles + expected
    emu.reset_counts()
    m.reset_counts()
    emu.call("dg_b_sum", 16)  # warm: the loop fits the cache
    assert m.fetch_misses == 0 and emu.mem_cycles == m.load_stall + m.store_stall == 16


def test_locked_lines_survive_a_cold_start_and_take_a_way():
    cfg = MemoryConfig(flash_prefetch=False, flash_page_buffers=0)
    m = MemoryModel(cfg)
    a, b, c = lines_of_one_set(cfg, 3)
    m.lock({a >> 5})
    m.invalidate()
    assert m.fetch(a) == 0 and m.fetch_misses == 0
    for addr in (b, c, b, c):  # one way left in the set: b and c evict each other
        m.fetch(addr)
    assert m.fetch_misses == 4
    with pytest.raises(BudgetError, match="every way locked"):
        m.lock({a >> 5, b >> 5})


def test_the_lock_takes_the_hottest_lines_within_its_room():
    m = MemoryModel(MemoryConfig(icache_locked_bytes=64))  # two lines
    sets = m.cfg.sets
    counts = {10: 5, 11: 50, 12: 40, 10 + sets: 60, 10 + 2 * sets: 55}
    # 10 + sets is the hottest; 10 + 2 sets shares its set (one way per set stays free), so 11 is next
    assert m.choose_locked(counts) == {10 + sets, 11}
    with pytest.raises(BudgetError, match="icache_locked_bytes"):
        MemoryConfig(icache_locked_bytes=8192)
