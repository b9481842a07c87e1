"""Every interrupt priced at its worst cache state and with the core's exception entry, an XCP tool's
commands and DAQ list inside the 120 deg windows (hil/budget/isr.py, hil/budget/xcp.py), and the
interrupt-masked time and latency per source (hil/budget/latency.py)."""

import shutil

import numpy as np
import pytest

from hil.budget.isr import KINDS, VEC_CAN, VEC_CRANK, VEC_PIT, Event
from hil.budget.latency import latency, latency_section, longest_instruction

TIMING = {"divide": 16, "load_multiple": 1, "system": 4, "mbar": 6, "exception_entry": 5, "intc_request": 4}


def ev(t_us, kind, cycles):
    return Event(t_us, kind, cycles, cycles, 0, 0)


def test_the_masked_time_is_the_longest_handler_and_each_source_waits_behind_the_longest_other():
    events = [ev(0, VEC_CRANK, 3000), ev(5000, VEC_PIT, 900), ev(9000, VEC_CAN, 1500), ev(20000, VEC_PIT, 1000),
              ev(40000, VEC_CRANK, 2000)]
    lat = latency(events, KINDS, TIMING)
    assert lat.masked_cycles == 3000 and lat.masked_source == "control point"
    assert lat.masked_us == pytest.approx(20.0)  # 3000 cycles at 150 MHz
    path = 4 + longest_instruction(TIMING) + 5  # the INTC, the instruction in progress (lmw of 32: 33), the entry
    by = {s.source: s for s in lat.sources}
    assert longest_instruction(TIMING) == 33
    assert by["timer"].bound_cycles == 3000 + path and by["timer"].waits_behind == "control point"
    assert by["CAN receive"].bound_cycles == 3000 + path
    assert by["control point"].bound_cycles == 1500 + path and by["control point"].waits_behind == "CAN receive"
    assert by["timer"].longest_cycles == 1000 and by["timer"].handlers == 2
    # none of them overlapped in the replay: the measured latency is the request path alone
    assert {s.measured_cycles for s in lat.sources} == {path}


def test_a_request_during_a_handler_waits_for_it_in_the_replay():
    # a CAN frame 10 us into a 3000-cycle (20 us) control point: it waits the other 10 us (1500 cycles)
    lat = latency([ev(0, VEC_CRANK, 3000), ev(10, VEC_CAN, 600)], KINDS, TIMING)
    by = {s.source: s for s in lat.sources}
    path = 4 + 33 + 5
    assert by["CAN receive"].measured_cycles == 1500 + path <= by["CAN receive"].bound_cycles == 3000 + path
    assert by["control point"].measured_cycles == path


def test_a_source_whose_requests_come_closer_than_its_handler_waits_behind_itself():
    lat = latency([ev(0, VEC_CAN, 3000), ev(10, VEC_CAN, 3000), ev(500, VEC_PIT, 100)], KINDS, TIMING)
    by = {s.source: s for s in lat.sources}
    assert by["CAN receive"].waits_behind == "CAN receive" and by["CAN receive"].bound_cycles == 3000 + 42
    text = latency_section([("run", lat)], 10.0)
    assert "| run | 20.0 (CAN receive) | NO |" in text and text.count("\n| ") == 2 + 2  # header, rule, two sources


needs_ppc = pytest.mark.skipif(shutil.which("powerpc-linux-gnu-gcc") is None,
                               reason="powerpc-linux-gnu-gcc not installed (apt-get install gcc-powerpc-linux-gnu)")


@pytest.fixture(scope="module")
def steady():
    pytest.importorskip("unicorn")
    from hil.budget.replay import record_inputs
    from plant.scenarios import scenario

    sc = scenario("steady", duration_s=1.0)
    return sc, record_inputs("DOLMMPC", sc, 0)


@pytest.fixture(scope="module")
def cold(steady):
    from hil.budget.isr import measure_isr

    sc, inputs = steady
    return measure_isr("DOLMMPC", sc, inputs=inputs)


@needs_ppc
def test_a_cold_timer_or_can_interrupt_costs_more_than_a_warm_one(steady, cold):
    from hil.budget.isr import measure_isr

    sc, inputs = steady
    warm = measure_isr("DOLMMPC", sc, inputs=inputs, warm=True)
    for kind in (VEC_PIT, VEC_CAN):
        c = [e for e in cold.events if e.kind == kind]
        w = [e for e in warm.events if e.kind == kind]
        assert len(c) == len(w) > 0, KINDS[kind]
        # cold: every one of them fills its lines from flash (only the locked lines stay)
        assert min(e.misses for e in c) > 0, KINDS[kind]
        assert sum(e.misses for e in c) > sum(e.misses for e in w), KINDS[kind]
        assert np.mean([e.cycles for e in c]) > np.mean([e.cycles for e in w]), KINDS[kind]
        assert [e.own for e in c] == [e.own for e in w]  # the same instructions either way
    # each starts from the same state (invalid but for the locked lines), whatever ran before it: the timer's
    # same instructions cost the same cycles every time (a CAN frame's E2E check reads flash tables by its
    # data, so its page buffer hits differ from frame to frame; so does a timer run that sends EcuMode, whose
    # E2E check does the same: the quiet runs, the most frequent instruction count, are held to it)
    by_own: dict[int, list[int]] = {}
    pit = [e for e in cold.events if e.kind == VEC_PIT]
    for e in pit:
        by_own.setdefault(e.own, []).append(e.cycles)
    quiet = max(by_own.values(), key=len)
    assert len(quiet) > len(pit) // 2 and len(set(quiet)) == 1
    # the replay's masked time: its longest handler, entry to rfi
    from hil.budget import load_timing

    lat = latency(cold.events, KINDS, load_timing())
    assert lat.masked_cycles == max(e.cycles for e in cold.events) and lat.masked_source == "control point"


@needs_ppc
def test_every_interrupt_pays_the_exception_entry_and_the_tables_rfi_and_mbar(steady):
    from hil.budget import Emulator, build_elf, load_timing
    from hil.budget.isr import measure_isr

    sc, inputs = steady
    base = load_timing()

    def run(**changes):
        emu = Emulator(build_elf(), {**base, **changes}, breakdown=True)
        return measure_isr("DOLMMPC", sc, inputs=inputs, emulator=emu, memory=False).events

    a = run()
    b = run(exception_entry=base["exception_entry"] + 1000, rfi=base["rfi"] + 100, mbar=base["mbar"] + 10)
    assert len(a) == len(b) > 100
    # one entry, one rfi and one mbar per interrupt (the IVOR4 code), nothing else: the emulator's own SRR writes are not counted
    assert {y.own - x.own for x, y in zip(a, b)} == {1110}
    assert {y.parts["interrupt entry and exit"] - x.parts["interrupt entry and exit"] for x, y in zip(a, b)} == {1110}


@needs_ppc
def test_an_xcp_tool_puts_its_commands_and_the_daq_list_inside_the_windows(steady, cold):
    from hil.budget import build_elf
    from hil.budget.isr import measure_isr
    from hil.budget.xcp import XcpMaster
    from hil.host.build import GENERATED

    sc, inputs = steady
    master = XcpMaster(GENERATED / "dg_context.json", build_elf())
    b = measure_isr("DOLMMPC", sc, inputs=inputs, xcp=master)
    assert master.daq_running and master.sent[:len(master.session)] == [c for c, _ in master.session]
    assert master.sent.count("SHORT_UPLOAD 4 (poll)") >= 50  # every 10 ms after the session, for most of a second
    can = [e for e in b.events if e.kind == VEC_CAN]
    assert len(can) >= len(master.session) + 50 > len([e for e in cold.events if e.kind == VEC_CAN])
    assert b.steps == cold.steps
    # the DAQ list of four signals runs at every control step once it is started: each step costs more
    late = lambda bb: [e.own for e in bb.events if e.kind == VEC_CRANK and e.step and e.t_us > b.events[0].t_us + 100_000]  # noqa: E731
    with_daq, without = late(b), late(cold)
    assert len(with_daq) == len(without) > 20
    assert min(x - y for x, y in zip(with_daq, without)) > 300
    assert b.windows.max() > cold.windows.max()


def test_the_xcp_master_paces_its_session_and_then_polls(tmp_path):
    pytest.importorskip("unicorn")
    from hil.budget.xcp import XcpMaster

    class _M(XcpMaster):  # the pacing alone, without an ELF (the session's bytes do not matter here)
        def __init__(self):
            self.session = [("A", b"\x01"), ("GET_SEED (DAQ)", b"\x02"), ("UNLOCK (DAQ)", None)]
            self.poll, self.cmd_id, self.period_us, self.poll_us = b"\xf4", 0x7E0, 1000, 10_000
            self.next, self.t_next, self.seed, self.last, self.sent = 0, None, b"", "", []
            self._base = self._prev = None

    m = _M()
    assert [(t, f[:1]) for t, f in m.due(2**32 - 500)] == [(2**32 - 500, b"\x01")]  # the first at once
    assert list(m.due(2**32 - 1)) == []
    assert [(t, f[:1]) for t, f in m.due(700)] == [(500, b"\x02")]  # at its own time, across the timer's wrap
    m.answer(b"\xff\x00\x11\x22\x33\x44\x00\x00")
    assert m.seed == b"\x11\x22\x33\x44"
    unlock = list(m.due(1500))
    assert len(unlock) == 1 and unlock[0][0] == 1500 and unlock[0][1][:2] == b"\xf7\x04" and len(unlock[0][1]) == 8
    assert list(m.due(2_499)) == [] and len(list(m.due(2_500))) == 1 and m.sent[-1] == "SHORT_UPLOAD 4 (poll)"
    assert list(m.due(12_499)) == [] and len(list(m.due(12_500))) == 1  # then every poll_us
    assert [t for t, _ in m.due(42_600)] == [22_500, 32_500, 42_500]  # each at its time, however late asked
    with pytest.raises(ValueError, match="period_us"):
        XcpMaster(tmp_path / "none.json", period_us=0)


def test_an_xcp_run_is_held_to_its_goal_once_the_daq_list_runs():
    from hil.budget.isr import IsrBudget, summary
    from hil.budget.report import _after_session

    events = [ev(t, VEC_CAN if t < 3000 else VEC_CRANK, c) for t, c in ((0, 5000), (1000, 5000), (2000, 400),
                                                                          (10_000, 2500), (20_000, 2600))]
    b = IsrBudget("x", events, np.array([10_000.0, 5400, 2900, 2500, 2600]), np.zeros(5), np.full(5, 0.01),
                  np.arange(5), np.arange(1, 6), 2, False)
    s = _after_session(b, summary(b, 3000.0), 2000, 3000.0)
    assert s["worst_with_session"] == 10_000 and s["worst"] == 2600 and s["within_goal"]
    assert s["mean"] == pytest.approx(2550)
    with pytest.raises(Exception, match="no window after the XCP session"):
        _after_session(b, summary(b, 3000.0), 30_000, 3000.0)
