"""The XCP slave's cross-field rules (dg_xcp_rule_t, issue 22) through its real API over guarded
buffers (the harness of test_xcp.py): a write whose page breaks a rule is refused with ERR_OUT_OF_RANGE
and dropped whole, a block at its last frame; a commit that would break one copies nothing; a
configuration with a rule outside its segments makes nothing addressable."""

from __future__ import annotations

import struct

import pytest

from tests.firmware.test_xcp import CAL, E_RANGE, OBJS, Slave, le

# two scalars and a row of the harness's layout: LESS(A, B) and SUM_MIN(ROW, 4, 10)
A = CAL + 0x60
B = CAL + 0x64
ROW = CAL + 0x70
RULE_OBJS = OBJS[:-1] + [
    (0x060, 1, 4, 1, 1, -1000, 1000),  # A
    (0x064, 1, 4, 1, 1, -1000, 1000),  # B
    (0x070, 4, 4, 1, 1, -100, 100),    # ROW
    OBJS[-1],
]


class RuleSlave(Slave):
    """The harness's slave with rules: A below B, and the sum of ROW at least 10."""

    def __init__(self, ffi, lib, rules=None):
        super().__init__(ffi, lib, objs=RULE_OBJS)
        if rules is None:
            rules = [(lib.DG_XCP_RULE_LESS, 1, A, B, 0), (lib.DG_XCP_RULE_SUM_MIN, 4, ROW, 0, 10)]
        self.rules = ffi.new("dg_xcp_rule_t[]", max(1, len(rules)))
        for i, (kind, count, a, b, mn) in enumerate(rules):
            r = self.rules[i]
            r.kind, r.count, r.a, r.b, r.min = kind, count, a, b, mn
        self.cfg.rules, self.cfg.n_rules = self.rules, len(rules)
        lib.dg_xcp_init(self.x, self.cfg)
        self.tick(0)
        # a page that keeps the rules: A = 1 < B = 5, ROW = 4 x 5
        self.poke(A, struct.pack("<ii", 1, 5))
        self.poke(ROW, struct.pack("<4i", 5, 5, 5, 5))


@pytest.fixture
def rs(firmware):
    ffi, lib = firmware
    return RuleSlave(ffi, lib).connect()


def _i32(slave, addr, n=1):
    return list(struct.unpack(f"<{n}i", slave.mem(addr, 4 * n)))


def test_a_write_that_keeps_the_rules_is_answered_and_committed(rs):
    assert [r[:1] for r in rs.download(A, le("i", 4))] == [b"\xff"]  # 4 < 5
    assert rs.commit() == 1 and _i32(rs, A) == [4]
    assert rs.x.rule_refused == 0


@pytest.mark.parametrize("value", [5, 6, 1000])
def test_a_value_that_breaks_a_less_rule_is_refused_and_the_page_untouched(rs, value):
    before = rs.x.stage_dropped
    rs.set_mta(A)
    rs.refused(E_RANGE, 0xF0, 4, *le("i", value))  # A would not be below B
    assert rs.x.stage_dropped == before + 4 and rs.x.n_runs == 0
    assert rs.commit() == 0 and _i32(rs, A) == [1]


def test_the_other_side_of_the_rule_is_held_too(rs):
    rs.set_mta(B)
    rs.refused(E_RANGE, 0xF0, 4, *le("i", 1))  # B down to A: refused
    rs.download(B, le("i", 2))  # still above A
    assert rs.commit() == 1 and _i32(rs, B) == [2]


def test_both_values_moved_in_one_transfer_are_checked_together(rs):
    """A and B lie side by side: one 8-byte block moves both, checked once at its answer."""
    out = rs.block(A, le("ii", 50, 60))  # each alone against the other's old value: A = 50 > B = 5
    assert out[0] == b"" and out[-1][:1] == b"\xff"
    assert rs.commit() == 1 and _i32(rs, A, 2) == [50, 60]
    out = rs.block(A, le("ii", 70, 60))
    assert out[-1][:2] == bytes([0xFE, E_RANGE]) and rs.commit() == 0 and _i32(rs, A, 2) == [50, 60]


def test_a_row_below_its_sum_is_refused_whole_at_the_last_frame_of_its_block(rs):
    out = rs.block(ROW, le("4i", 5, 5, -5, 4))  # 9 < 10
    assert out[0] == b"" and out[-1][:2] == bytes([0xFE, E_RANGE])
    assert rs.x.n_runs == 0 and rs.commit() == 0 and _i32(rs, ROW, 4) == [5, 5, 5, 5]
    out = rs.block(ROW, le("4i", 5, 5, -5, 5))  # exactly 10: kept
    assert out[-1][:1] == b"\xff" and rs.commit() == 1 and _i32(rs, ROW, 4) == [5, 5, -5, 5]


def test_a_row_written_element_by_element_is_checked_as_it_would_commit(rs):
    """Element by element (its own SET_MTA and DOWNLOAD each): every answer is for the page as it would
    be if the master moved on there (what it staged commits as it is): a step that leaves the sum
    below 10 is refused, the transfer dropped, what the page holds unchanged."""
    assert rs.download(ROW, le("i", 1))[0][:1] == b"\xff"  # 1 + 15 = 16
    assert rs.download(ROW + 4, le("i", 1))[0][:1] == b"\xff"  # 12
    r = rs.download(ROW + 8, le("i", -2))  # 9
    assert r[0][:2] == bytes([0xFE, E_RANGE])
    assert rs.x.n_runs == 0 and rs.commit() == 0 and _i32(rs, ROW, 4) == [5, 5, 5, 5]


def test_a_commit_that_would_break_a_rule_copies_nothing_and_counts(rs):
    """The page may change between the answer and the commit (the ECU puts the release back on an
    underspeed): A = 4 staged against B = 5, then B put back to 3: the commit refuses."""
    assert rs.download(A, le("i", 4))[0][:1] == b"\xff"
    rs.poke(B, struct.pack("<i", 3))
    dropped = rs.x.stage_dropped
    assert rs.commit() == 0 and _i32(rs, A) == [1]
    assert rs.x.rule_refused == 1 and rs.x.stage_dropped == dropped + 4 and rs.x.n_runs == 0


def test_an_unrelated_write_is_not_held_by_a_page_that_breaks_a_rule(rs):
    """Only the rules a staged byte touches are evaluated: memory alone keeps them."""
    rs.poke(A, struct.pack("<i", 9))  # A > B in memory (it could not get there by a write)
    assert rs.download(CAL + 0x30, le("i", 3))[0][:1] == b"\xff"  # the harness's int32[4], one element
    rs.ok(0xFD)  # GET_STATUS: the master moved on, the element commits as it is
    assert rs.commit() == 1 and _i32(rs, CAL + 0x30) == [3]


@pytest.mark.parametrize("bad", [
    ("kind", 7), ("count_less", 2), ("count_sum", 0), ("count_sum", 17), ("outside", 0x7000_0000), ("wrap", 0xFFFF_FFFE)])
def test_a_rule_outside_its_segments_or_malformed_fails_the_configuration(firmware, bad):
    ffi, lib = firmware
    what, v = bad
    less, summ = lib.DG_XCP_RULE_LESS, lib.DG_XCP_RULE_SUM_MIN
    rule = {"kind": (v, 1, A, B, 0), "count_less": (less, v, A, B, 0), "count_sum": (summ, v, ROW, 0, 0),
            "outside": (less, 1, v, B, 0), "wrap": (summ, 4, v, 0, 0)}[what]
    s = RuleSlave(ffi, lib, rules=[rule])
    assert s.x.cfg_ok == 0
    good = RuleSlave(ffi, lib)
    assert good.x.cfg_ok == 1
