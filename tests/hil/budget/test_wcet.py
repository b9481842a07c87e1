"""The static bound (hil/budget/wcet.py): exact on a loop counted by hand, an error for a loop or an
indirect call it cannot bound, and above what the replays measure."""

import shutil

import pytest

pytest.importorskip("unicorn")
if shutil.which("powerpc-linux-gnu-gcc") is None:
    pytest.skip("powerpc-linux-gnu-gcc not installed (apt-get install gcc-powerpc-linux-gnu; .ci/run does)",
                allow_module_level=True)

from hil.budget import Emulator, build_elf  # noqa: E402
from hil.budget.memory import MemoryConfig, MemoryModel  # noqa: E402
from hil.budget.wcet import Analysis, AnalysisError, prices  # noqa: E402
from hil.budget.wcet_check import check_replay  # noqa: E402
from plant.scenarios import scenario  # noqa: E402
from tests.hil.budget.test_budget import LISTING  # noqa: E402

# dg_b_sum's longest path, counted from LISTING: n > 16 runs the CTR loop (mtctr 8) to its end:
# or., beq (not taken) = 2; the set-up (lis .. mtctr) = 7; 8 iterations of 13 (9 to the first beqlr,
# lwz, add, beqlr, bdnz); the last bdnz falls through to blr = 1.
HAND_WORST = 2 + 7 + 8 * 13 + 1


@pytest.fixture(scope="module")
def elf():
    return build_elf()


def test_a_small_loop_bounds_exactly(elf):
    a = Analysis(elf, prices(memory=False))
    a.prepare("dg_b_sum")
    b = a.bound("dg_b_sum")
    emu = Emulator(elf)
    start = emu.symbols["dg_b_sum"]
    from capstone import CS_ARCH_PPC, CS_MODE_32, CS_MODE_BIG_ENDIAN, Cs

    code = bytes(emu.uc.mem_read(start, 4 * len(LISTING)))
    assert [i.mnemonic for i in Cs(CS_ARCH_PPC, CS_MODE_32 | CS_MODE_BIG_ENDIAN).disasm(code, start)] == LISTING
    (lp,) = a.function("dg_b_sum").loops
    assert lp.bound == 8 and lp.source.startswith("count register")
    assert b.instructions == HAND_WORST
    emu.write("dg_b_vec", b"".join((i + 1).to_bytes(4, "big") for i in range(16)))
    for n in (0, 1, 5, 16, 17, 1000):
        emu.reset_counts()
        emu.call("dg_b_sum", n)
        assert emu.instructions <= b.instructions and emu.cycles <= b.cycles
        if n > 16:  # the longest path: the bound is reached, instruction for instruction and cycle for cycle
            assert emu.instructions == b.instructions and emu.cycles == b.cycles


def test_always_miss_bounds_the_cold_measure(elf):
    a = Analysis(elf, prices())
    a.prepare("dg_b_sum")
    b = a.bound("dg_b_sum")
    mem = MemoryModel(MemoryConfig())
    emu = Emulator(elf, memory=mem)
    mem.invalidate()
    emu.reset_counts()
    emu.call("dg_b_sum", 1000)
    assert emu.mem_cycles > 0 and emu.total_cycles <= b.cycles
    # every run of a block fetches all its lines: the loop's 3 lines again at each of the 8 iterations
    assert b.cycles > emu.total_cycles + 7 * 2 * 4


def test_a_loop_without_a_bound_is_an_error_naming_the_function_and_address(elf):
    a = Analysis(elf, prices(memory=False), loop_bounds={})
    head = min(lp.header for lp in __import__("hil.budget.loops", fromlist=["find_loops"]).find_loops(
        a.function("can_tx.constprop.0")))
    with pytest.raises(AnalysisError, match=rf"can_tx\.constprop\.0 at {head:#x} \(dg_port_isr\.c:\d+\)"):
        a.prepare("can_tx.constprop.0")


def test_an_indirect_call_outside_the_tables_is_an_error(elf, monkeypatch):
    import hil.budget.cfg as cfg

    monkeypatch.setattr(cfg, "INDIRECT_CALLS", {"dg_ivor4": "dg_port_vectors"})
    a = Analysis(elf, prices(memory=False))
    with pytest.raises(AnalysisError, match=r"indirect call \(bctrl\) in dg_gov_step at 0x[0-9a-f]+"):
        a.function("dg_gov_step")


def test_the_vector_table_and_the_law_table_are_resolved(elf):
    a = Analysis(elf, prices(memory=False))
    ivor = a.function("dg_ivor4")
    assert {c for b in ivor.blocks.values() for c in b.calls} == {"dg_isr_crank", "dg_isr_can", "dg_isr_pit",
                                                                  "dg_isr_spurious"}
    gov = a.function("dg_gov_step")
    assert {"dg_law_dolmmpc_step", "dg_law_pid_step"} <= {c for b in gov.blocks.values() for c in b.calls}


@pytest.fixture(scope="module")
def replay(elf):
    return check_replay("DOLMMPC", scenario("steady", duration_s=1.0), elf=elf)


def test_the_loops_run_within_their_bounds_on_a_short_replay(replay):
    """Each bounded loop's head runs per entry, counted in the replay, within its bound; the decoder's
    drain loop (one source loop that gcc split into two) is entered at every control point."""
    assert not replay.violations
    drain = [x for x in replay.loops if x[0] == "dg_isr_crank"]
    assert len(drain) == 1 and drain[0][2] == 71 and 2 <= drain[0][3] <= 71
    rows = {r.handler: r for r in replay.rows}
    assert rows["dg_isr_crank"].events > 50 and rows["dg_isr_crank"].measured > rows["dg_isr_pit"].measured > 0


def test_every_handler_is_bounded_above_its_measured_worst(replay):
    """Without an XCP tool (the replays have none): every handler has a bound, at or above the worst the
    replay measured, and none of the calls the bound leaves out ran."""
    assert not replay.unbounded and not replay.xcp_tool
    for r in replay.rows:  # the spurious handler (every source the port never enables) never runs in a replay
        assert r.bound is not None and r.bound.cycles >= r.measured
        assert (r.measured > 0) == (r.handler != "dg_isr_spurious")
    assert replay.excluded and all(runs == 0 for _, runs in replay.excluded.values())


def test_with_a_tool_attached_the_xcp_slaves_loops_are_named_unbounded(elf):
    from hil.budget.wcet import handler_bounds

    a = Analysis(elf, prices(memory=False), xcp_tool=True)
    with pytest.raises(AnalysisError, match=r"without a bound: .*run_remove at 0x[0-9a-f]+ \(dg_xcp_stage\.c:\d+\)"):
        handler_bounds(a, law="dg_law_dolmmpc_step")


def test_a_call_left_out_that_runs_is_a_violation(replay):
    """The check fails when a call the no-tool bound leaves out ran (here made up on a copy of the report)."""
    import dataclasses

    name = next(iter(replay.excluded))
    bad = dataclasses.replace(replay, excluded={**replay.excluded, name: (replay.excluded[name][0], 1)})
    assert any(name in v for v in bad.violations) and not replay.violations


def test_a_loop_bound_below_what_the_replay_runs_is_a_violation(elf):
    """A wrong bound in the table (the drain loop at 5 edges) is caught by the count on the replay."""
    from hil.budget.wcet import LOOP_BOUNDS

    wrong = {**LOOP_BOUNDS, "dg_isr_crank": (5, "wrong on purpose", "one")}
    r = check_replay("DOLMMPC", scenario("steady", duration_s=0.5), elf=elf, loop_bounds=wrong)
    assert any("in dg_isr_crank" in v and "> its bound 6" in v for v in r.violations)


def test_an_access_priced_above_the_bounds_assumption_is_caught(elf, replay):
    """The replay's fetches and accesses all within the bound's prices; an analysis that assumed a free
    memory system (zero prices) is caught on a cold run of dg_b_sum (its fetches and SRAM loads)."""
    from hil.budget.wcet_check import AccessCheck

    assert replay.accesses[0] > 10_000 and replay.accesses[1] == 0 and not replay.access_over
    a = Analysis(elf, prices(memory=False))
    a.prepare("dg_b_sum")
    emu = Emulator(elf, memory=MemoryModel(MemoryConfig()))
    check = AccessCheck(emu, a, ["dg_b_sum"])
    emu.memory.invalidate()
    emu.call("dg_b_sum", 16)
    assert check.checked > 0 and any(o.startswith("fetch of") for o in check.over)


def test_the_drain_loop_is_one_source_loop_entered_at_two_heads(elf):
    """gcc threads dg_isr_crank's drain loop: a region inside it is entered at two heads (not a natural
    loop); it is bounded with the outer loop as one source loop, its back edges counted there."""
    a = Analysis(elf, prices(memory=False))
    a.prepare("dg_isr_crank")
    loops = a.function("dg_isr_crank").loops
    outer = [lp for lp in loops if lp.parent is None]
    inner = [lp for lp in loops if lp.parent is not None]
    assert len(outer) == 1 and outer[0].bound == 71
    assert inner and all(lp.part_of is outer[0] for lp in inner) and any(len(lp.heads) == 2 for lp in inner)
    assert set(outer[0].counted) > set(outer[0].back)


def test_a_jump_table_is_read_from_the_elf(elf):
    """The switch of dg_xcp_rx: its bctr's targets are the table's entries, blocks of the function."""
    a = Analysis(elf, prices(memory=False))
    fn = a.function("dg_xcp_rx")
    (b,) = [b for b in fn.blocks.values() if b.ins[-1].flow == "ijump"]
    targets = [t for t, _ in b.succs]
    assert len(targets) >= 3 and all(t in fn.blocks and fn.start <= t < fn.end for t in targets)


def test_the_horizon_bounds_come_from_the_generated_headers(elf):
    from hil.host.build import GENERATED

    text = (GENERATED / "dg_formats.h").read_text()
    p = int(next(ln.split()[2].rstrip("U") for ln in text.splitlines() if ln.startswith("#define DG_P ")))
    a = Analysis(elf, prices(memory=False))
    n, reason = a.table["dg_law_dolmpc.c: for (i = 0U; i < DG_P; i++)"][:2]
    assert n == p and f"DG_P = {p}" in reason


def test_the_budget_fails_when_a_measured_interrupt_exceeds_its_bound(elf):
    """dieselgov budget's check (hil.budget.wcet_check.budget_over): the bounds against the worst interrupt
    of each kind over the report's runs; a run that measured more than a bound is named."""
    import dataclasses
    from types import SimpleNamespace

    from hil.budget.isr import measure_isr
    from hil.budget.report import IsrRow
    from hil.budget.wcet_check import budget_bounds, budget_over, budget_section, worst_by_kind

    b = measure_isr("DOLMMPC", scenario("steady", duration_s=0.5), emulator=Emulator(elf, memory=MemoryModel(MemoryConfig())))
    row = IsrRow("steady", {}, {}, [], {}, worst_by_kind(b))
    bounds, message = budget_bounds("DOLMMPC", elf)
    assert not message and set(bounds) == set(row.worst_kind) == {"control point", "CAN receive", "timer"}
    report = SimpleNamespace(wcet=(bounds, message), honest=[row])
    assert not budget_over(report) and "| control point |" in budget_section(report)
    low = {k: dataclasses.replace(v, cycles=row.worst_kind[k] - 1) for k, v in bounds.items()}
    over = budget_over(SimpleNamespace(wcet=(low, ""), honest=[row]))
    assert len(over) == 3 and any(o.startswith("control point: measured") for o in over)


def test_the_bound_by_function_adds_up_to_the_bound(elf):
    from hil.budget.wcet import by_function, handler_bounds

    a = Analysis(elf, prices())
    for b in handler_bounds(a, law="dg_law_dolmmpc_step").values():
        parts = by_function(b)
        assert sum(parts.values()) == b.cycles and all(v >= 0 for v in parts.values())


def test_the_transmit_search_loop_runs_within_its_own_bound_when_every_buffer_is_busy(elf):
    """can_tx has two loops (the frames, the search for a free buffer): each its own bound from its source
    line, and with every transmit buffer still sending the search runs all its 24 tries (a per-function
    bound of 11 frames would have been exceeded)."""
    from hil.budget.isr import INTC_IACKR, STM_CNT, VEC_PIT
    from hil.budget.wcet_check import LoopCounter

    a = Analysis(elf, prices())
    a.prepare("dg_isr_pit")
    name = next(n for n in a.reachable("dg_isr_pit") if n.startswith("can_tx"))
    bounds = sorted(lp.bound for lp in a.function(name).loops if lp.part_of is None)  # head runs: iterations + 1
    assert bounds == [12, 25]
    emu = Emulator(elf, memory=MemoryModel())
    counter = LoopCounter(emu, a, [name])
    emu.boot()
    for mb in range(8, 32):
        emu.write_u32(0xFFFC0080 + 16 * mb, 0x0C080000)
    emu.write_u32(INTC_IACKR, emu.symbols["dg_port_vectors"] + 4 * VEC_PIT)
    emu.write_u32(STM_CNT, 1000)
    emu.interrupt()  # the background's EcuMode finds no free buffer
    assert emu.read_u32(emu.symbols["dg_port_tx_dropped"]) == 1
    runs = sorted(counter.worst.values())
    assert runs[-1] >= 24 and all(r <= b for r, b in zip(runs, bounds))  # every one of the 24 buffers tried
