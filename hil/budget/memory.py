"""The memory system of the cycle model at 150 MHz: the e200z4's instruction cache, the flash's
page read buffers and wait states, SRAM and its wait state, the crossbar, the peripheral bridge
(figures and sources in ``hil/e200z4_timing.toml``, section ``[memory]``).

The model answers one question per access: how many cycles beyond the instruction's own cost
(``[cycles]``) does this fetch, load or store stall the core?

* an instruction fetch that hits the cache: 0; a miss fills the line. From flash the line is
  ``line_bytes / flash_page_bytes`` pages (a 32-byte line: two 16-byte pages): a page a page buffer
  holds costs its beats, any other an array access (read wait states + 1) and its remaining beats.
  With instruction prefetch on, each line fill then loads the page after it into a buffer (the
  array is busy with the line's own pages until then, so the prefetch serves the next line, not
  the second half of this one). From SRAM: the beats plus the wait states.
* a data load: from flash (no data cache on the e200z4) the array access unless a page buffer
  holds its page (no data prefetch); from SRAM its wait states; from a peripheral the bridge's read
  cost. A store: to SRAM its wait states, to a peripheral the bridge's (posted) write cost, to
  flash the write wait states. Every bus access (line fill, data access) pays the crossbar's
  arbitration cycles on top.

Regions by address: flash below 0x0040_0000 + its base, SRAM at 0x4000_0000 (192 KB), peripherals
at 0xC000_0000 and above (the MPC5644A map), and the emulator's stack (0x5000_0000, 64 KB), which
stands in for the port's stack in SRAM and is priced as SRAM; anything else (the emulator's own
return page) costs nothing.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, fields
from pathlib import Path

from hil.budget.elf import BudgetError

FLASH = (0x0000_0000, 0x0041_0000)  # the ELF's flash origin 0x1_0000 + 4 MB
SRAM = (0x4000_0000, 0x4003_0000)
EMULATOR_STACK = (0x5000_0000, 0x5001_0000)  # hil.budget.emulator's stack: the port's stack, in SRAM on the chip
PERIPHERAL = 0xC000_0000
POLICIES = ("round-robin", "lru")


@dataclass(frozen=True)
class MemoryConfig:
    icache_bytes: int = 8192
    icache_ways: int = 2
    line_bytes: int = 32
    replacement: str = "round-robin"
    bus_beat_bytes: int = 8
    flash_wait_states: int = 4
    flash_write_wait_states: int = 3
    flash_page_bytes: int = 16
    flash_page_buffers: int = 4
    flash_prefetch: bool = True
    flash_data_prefetch: bool = False
    sram_wait_states: int = 1
    crossbar_cycles: int = 0
    peripheral_read_cycles: int = 6
    peripheral_write_cycles: int = 2
    icache_locked_bytes: int = 4096

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "replacement":
                if v not in POLICIES:
                    raise BudgetError(f"memory.replacement = {v!r}; allowed: {', '.join(POLICIES)}")
            elif f.name in ("flash_prefetch", "flash_data_prefetch"):
                if not isinstance(v, bool):
                    raise BudgetError(f"memory.{f.name} = {v!r}: true or false")
            elif not (isinstance(v, int) and not isinstance(v, bool) and v >= 0):
                raise BudgetError(f"memory.{f.name} = {v!r}: a whole number >= 0")
        line = self.line_bytes
        if line < 4 or line & (line - 1):
            raise BudgetError(f"memory.line_bytes = {line}: a power of two >= 4")
        if self.icache_ways < 1 or self.icache_bytes % (self.icache_ways * line):
            raise BudgetError(f"memory.icache_bytes = {self.icache_bytes} is not a whole number of "
                              f"{self.icache_ways} ways x {line}-byte lines")
        if self.icache_locked_bytes % line or self.icache_locked_bytes > self.icache_bytes - self.icache_bytes // self.icache_ways:
            raise BudgetError(f"memory.icache_locked_bytes = {self.icache_locked_bytes}: whole {line}-byte lines, "
                              f"at most all ways but one ({self.icache_bytes - self.icache_bytes // self.icache_ways} B)")
        if self.bus_beat_bytes < 1 or line % self.bus_beat_bytes:
            raise BudgetError(f"memory.bus_beat_bytes = {self.bus_beat_bytes} does not divide the {line}-byte line")
        page = self.flash_page_bytes
        if page < self.bus_beat_bytes or page & (page - 1) or line % page:
            raise BudgetError(f"memory.flash_page_bytes = {page}: a power of two of at least one "
                              f"{self.bus_beat_bytes}-byte beat that divides the {line}-byte line")

    @property
    def sets(self) -> int:
        return self.icache_bytes // (self.icache_ways * self.line_bytes)

    @property
    def beats(self) -> int:
        return self.line_bytes // self.bus_beat_bytes

    @property
    def page_beats(self) -> int:
        return self.flash_page_bytes // self.bus_beat_bytes

    @property
    def pages_per_line(self) -> int:
        return self.line_bytes // self.flash_page_bytes

    @property
    def flash_page_cycles(self) -> int:
        """A page from the flash array: the access (read wait states + 1), then a cycle per further beat."""
        return self.flash_wait_states + 1 + (self.page_beats - 1)

    @property
    def flash_fill_cycles(self) -> int:
        """A line from the flash array, no page buffered: each page an array access, plus the crossbar."""
        return self.pages_per_line * self.flash_page_cycles + self.crossbar_cycles


def load_memory(path: Path | None = None) -> MemoryConfig:
    """The ``[memory]`` section of a timing file (default: the packaged one). A file without one
    takes the default's; one with it gives exactly the default's keys."""
    from hil.budget.timing import DEFAULT_TIMING

    path = path or DEFAULT_TIMING
    try:
        raw = tomllib.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise BudgetError(f"timing table {path}: {exc}") from None
    if "memory" not in raw:
        return load_memory() if path != DEFAULT_TIMING else MemoryConfig()
    mem = dict(raw["memory"])
    want = {f.name for f in fields(MemoryConfig)}
    if set(mem) != want:
        missing, extra = sorted(want - set(mem)), sorted(set(mem) - want)
        raise BudgetError(f"timing table {path} [memory]: " + "; ".join(
            x for x in (f"missing {', '.join(missing)}" if missing else "",
                        f"unknown {', '.join(extra)}" if extra else "") if x))
    return MemoryConfig(**mem)


class MemoryModel:
    """The instruction cache, the flash buffers and the per-access costs of :class:`MemoryConfig`."""

    def __init__(self, cfg: MemoryConfig | None = None):
        self.cfg = cfg or MemoryConfig()
        self.shift = self.cfg.line_bytes.bit_length() - 1
        self.locked: set[int] = set()
        self.locked_per_set = [0] * self.cfg.sets
        self.profile: dict[int, int] | None = None  # line -> fetches, while profiling
        self.invalidate()
        self.reset_counts()

    def lock(self, lines) -> None:
        """Lock ``lines`` (line numbers, address >> log2(line)) in the cache: they always hit and
        survive :meth:`invalidate`; each takes a way of its set from the other lines."""
        self.locked = set(lines)
        self.locked_per_set = [0] * self.cfg.sets
        for ln in self.locked:
            self.locked_per_set[ln % self.cfg.sets] += 1
        if max(self.locked_per_set, default=0) >= self.cfg.icache_ways:
            raise BudgetError("a cache set has every way locked: lock at most all ways but one per set")
        self.invalidate()

    def choose_locked(self, counts: dict[int, int]) -> set[int]:
        """The lines to lock from a profile (line -> fetches): the most fetched first, within
        ``icache_locked_bytes`` and all ways but one per set."""
        c = self.cfg
        room = c.icache_locked_bytes // c.line_bytes
        per_set = [0] * c.sets
        out: set[int] = set()
        for ln, _ in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])):
            if len(out) >= room:
                break
            s = ln % c.sets
            if per_set[s] < c.icache_ways - 1 and self.region(ln << self.shift) in ("flash", "sram"):
                per_set[s] += 1
                out.add(ln)
        return out

    def invalidate(self) -> None:
        """Every cache line and line buffer invalid (a cold start), but the locked ones."""
        c = self.cfg
        self.ways: list[list[int | None]] = [[None] * c.icache_ways for _ in range(c.sets)]
        self.lru: list[list[int]] = [list(range(c.icache_ways)) for _ in range(c.sets)]  # most recent last
        self.rr = 0
        self.pbuf: list[int] = []  # the flash page buffers (page numbers, shared by fetches and data reads), LRU first

    def reset_counts(self) -> None:
        self.fetch_misses = 0
        self.fetch_stall = 0
        self.load_stall = 0
        self.store_stall = 0

    @property
    def stall(self) -> int:
        return self.fetch_stall + self.load_stall + self.store_stall

    @staticmethod
    def region(addr: int) -> str:
        if addr >= PERIPHERAL:
            return "peripheral"
        if SRAM[0] <= addr < SRAM[1] or EMULATOR_STACK[0] <= addr < EMULATOR_STACK[1]:
            return "sram"
        if FLASH[0] <= addr < FLASH[1]:
            return "flash"
        return "none"

    def _page(self, page: int) -> bool:
        """Read flash page ``page`` through the page buffers: True if a buffer held it; else the array
        is read into the least recently used buffer (the page the most recent either way)."""
        bufs = self.pbuf
        if page in bufs:
            bufs.remove(page)
            bufs.append(page)
            return True
        if self.cfg.flash_page_buffers:
            bufs.append(page)
            if len(bufs) > self.cfg.flash_page_buffers:
                bufs.pop(0)
        return False

    def _prefetch(self, page: int) -> None:
        """The flash controller's prefetch of ``page`` into a buffer (unless one holds it)."""
        if self.cfg.flash_page_buffers and page not in self.pbuf:
            self._page(page)

    def _fill_flash(self, addr: int) -> int:
        """A line fill from flash: each of its pages from a buffer (its beats) or the array."""
        c = self.cfg
        shift = c.flash_page_bytes.bit_length() - 1
        first = (addr & ~(c.line_bytes - 1)) >> shift
        cost = c.crossbar_cycles
        for page in range(first, first + c.pages_per_line):
            cost += c.page_beats if self._page(page) else c.flash_page_cycles
        if c.flash_prefetch:
            self._prefetch(first + c.pages_per_line)
        return cost

    def fetch(self, addr: int) -> int:
        """An instruction fetch from ``addr``: the stall cycles (0 on a cache hit)."""
        c = self.cfg
        line = addr >> self.shift
        if self.profile is not None:
            self.profile[line] = self.profile.get(line, 0) + 1
        if line in self.locked:
            return 0
        s = line % c.sets
        free = c.icache_ways - self.locked_per_set[s]  # the ways the locked lines leave this set
        ways = self.ways[s]
        if line in ways[:free]:
            if c.replacement == "lru":
                w = ways.index(line)
                self.lru[s].remove(w)
                self.lru[s].append(w)
            return 0
        region = self.region(addr)
        if region == "flash":
            cost = self._fill_flash(addr)
        elif region == "sram":
            cost = c.sram_wait_states + c.beats + c.crossbar_cycles
        else:
            return 0
        # allocate among the unlocked ways: an invalid way first, else by the policy
        if None in ways[:free]:
            w = ways.index(None)
        elif c.replacement == "lru":
            w = next(x for x in self.lru[s] if x < free)
        else:
            w = self.rr % free
            self.rr += 1
        ways[w] = line
        if c.replacement == "lru":
            self.lru[s].remove(w)
            self.lru[s].append(w)
        self.fetch_misses += 1
        self.fetch_stall += cost
        return cost

    def load(self, addr: int) -> int:
        """A data read of ``addr``: the stall cycles beyond the load's own cost."""
        c = self.cfg
        region = self.region(addr)
        if region == "flash":
            page = addr >> (c.flash_page_bytes.bit_length() - 1)
            cost = c.crossbar_cycles + (0 if self._page(page) else c.flash_wait_states + 1)
            if c.flash_data_prefetch:
                self._prefetch(page + 1)
        elif region == "sram":
            cost = c.crossbar_cycles + c.sram_wait_states
        elif region == "peripheral":
            cost = c.crossbar_cycles + c.peripheral_read_cycles
        else:
            cost = 0
        self.load_stall += cost
        return cost

    def store(self, addr: int) -> int:
        """A data write of ``addr``: SRAM's wait states, the bridge's posted-write cost for a
        peripheral, the write wait states for flash (plus the crossbar); 0 elsewhere."""
        c = self.cfg
        region = self.region(addr)
        if region == "sram":
            cost = c.crossbar_cycles + c.sram_wait_states
        elif region == "peripheral":
            cost = c.crossbar_cycles + c.peripheral_write_cycles
        elif region == "flash":
            cost = c.crossbar_cycles + c.flash_write_wait_states
        else:
            cost = 0
        self.store_stall += cost
        return cost
