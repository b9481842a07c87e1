"""Interrupt latency and interrupt-masked time from a replay's events (:mod:`hil.budget.isr`).

The port's handlers run with external interrupts masked (MSR[EE] = 0 from the core's exception
entry to the handler's ``rfi``) and do not nest, so:

* the masked stretch of one interrupt is its whole event: the exception entry, the IVOR4 code, the
  handler, the exit up to ``rfi`` (:attr:`hil.budget.isr.Event.cycles`); the longest is the longest
  event of any source;
* a request of source k waits, at worst, for the longest handler it can arrive behind (any other
  source's; its own too when the replay shows two of its requests closer together than its longest
  handler), plus the instruction in progress when the request reaches the core (the longest of the
  timing table: a divide or a 32-register load/store multiple), the INTC's request path
  (``intc_request``) and the exception entry (``exception_entry``): its worst latency, from its
  request to its handler's first instruction (the IVOR4 code). Handlers of a higher INTC priority
  that become pending while it waits come on top; this bound does not chain them.

The replay also gives a measured latency: the events served one after the other in time order
(a request that comes while a handler runs waits for it), the same request path and entry added.
"""

from __future__ import annotations

from dataclasses import dataclass

from hil.budget.elf import CLOCK_HZ


@dataclass(frozen=True)
class SourceLatency:
    """One interrupt source's figures (cycles; :func:`latency`)."""

    source: str
    handlers: int  # its events in the replay
    longest_cycles: int  # its longest handler (entry to rfi): a masked stretch
    waits_behind: str  # the source of the longest handler it can wait behind
    bound_cycles: int  # its worst latency, request to the handler's first instruction
    measured_cycles: int  # the longest the replay's serialised events gave

    @property
    def bound_us(self) -> float:
        return self.bound_cycles / CLOCK_HZ * 1e6

    @property
    def longest_us(self) -> float:
        return self.longest_cycles / CLOCK_HZ * 1e6


@dataclass(frozen=True)
class Latency:
    """The longest interrupt-masked stretch and each source's latency (:func:`latency`)."""

    masked_cycles: int
    masked_source: str
    sources: tuple[SourceLatency, ...]

    @property
    def masked_us(self) -> float:
        return self.masked_cycles / CLOCK_HZ * 1e6


def longest_instruction(timing: dict[str, int]) -> int:
    """The longest instruction the table prices: what a request may wait for before the core takes it."""
    return max(timing.get("divide", 0), timing.get("load_multiple", 0) * 32 + 1, timing.get("mbar", 0),
               timing.get("system", 0))


def latency(events, kinds: dict[int, str], timing: dict[str, int]) -> Latency:
    """The masked time and the latency per source of one replay's events.

    Parameters
    ----------
    events : list of hil.budget.isr.Event
        The replay's interrupts (time, source, cycles with the memory system).
    kinds : dict of int to str
        Source names by vector.
    timing : dict of str to int
        The timing table (``exception_entry``, ``intc_request`` and the instruction classes).

    Returns
    -------
    Latency
    """
    if not events:
        raise ValueError("latency: no events")
    entry = timing.get("exception_entry", 0)
    path = timing.get("intc_request", 0) + longest_instruction(timing)
    longest: dict[int, int] = {}
    closest: dict[int, float] = {}  # the shortest time between two requests of a source, us
    last: dict[int, int] = {}
    count: dict[int, int] = {}
    for e in sorted(events, key=lambda e: e.t_us):
        longest[e.kind] = max(longest.get(e.kind, 0), e.cycles)
        count[e.kind] = count.get(e.kind, 0) + 1
        if e.kind in last:
            closest[e.kind] = min(closest.get(e.kind, float("inf")), e.t_us - last[e.kind])
        last[e.kind] = e.t_us
    # the measured latency: the events served in time order, one at a time (no nesting)
    measured: dict[int, float] = {}
    busy_us = float("-inf")
    for e in sorted(events, key=lambda e: e.t_us):
        start = max(float(e.t_us), busy_us)
        wait = (start - e.t_us) * CLOCK_HZ * 1e-6
        measured[e.kind] = max(measured.get(e.kind, 0.0), wait)
        busy_us = start + e.cycles / CLOCK_HZ * 1e6
    out = []
    for k in sorted(longest):
        behind = {j: c for j, c in longest.items() if j != k}
        if closest.get(k, float("inf")) * CLOCK_HZ * 1e-6 < longest[k]:
            behind[k] = longest[k]  # its own requests come closer than its handler lasts
        j, c = max(behind.items(), key=lambda jc: jc[1]) if behind else (k, 0)
        out.append(SourceLatency(kinds[k], count[k], longest[k], kinds[j] if behind else "-",
                                 c + path + entry, round(measured[k]) + path + entry))
    worst = max(longest, key=lambda k: longest[k])
    return Latency(longest[worst], kinds[worst], tuple(out))


def latency_section(rows: list[tuple[str, Latency]], goal_us: float) -> str:
    """The report's table: per run, the longest masked stretch and each source's latency."""
    lines = ["### Interrupt-masked time and latency per source (150 MHz)\n",
             "The handlers run with MSR[EE] = 0 from the exception entry to rfi and do not nest "
             "(hil/budget/latency.py): the longest masked stretch is the longest handler; a source's worst "
             "latency (request to its handler's first instruction) is the longest handler it can wait behind, the "
             "instruction in progress, the INTC's request path and the exception entry (hil/e200z4_timing.toml: "
             "intc_request, exception_entry, estimates); measured: the replay's events served in time order. "
             f"Goal: masked <= {goal_us:.0f} us.\n",
             "| run | longest masked (us) | within goal | source | its longest handler (us) | waits behind | "
             "worst latency (cycles) | (us) | measured in the replay (cycles) |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for label, lat in rows:
        for i, s in enumerate(lat.sources):
            head = (f"| {label} | {lat.masked_us:.1f} ({lat.masked_source}) | "
                    f"{'yes' if lat.masked_us <= goal_us else 'NO'} |") if i == 0 else "| | | |"
            lines.append(f"{head} {s.source} | {s.longest_us:.1f} | {s.waits_behind} | {s.bound_cycles} | "
                         f"{s.bound_us:.1f} | {s.measured_cycles} |")
    return "\n".join(lines) + "\n"
