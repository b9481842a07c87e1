"""The claim's comparison: entries parsed with clear errors, the best PID per scenario, the goal
checked as the issue states it."""

import argparse
from pathlib import Path

import pytest

from hil.tuning.claim import Entry, _entry, summary, table


def test_an_entry_is_label_law_and_design_file(tmp_path):
    f = tmp_path / "d.json"
    f.write_text("{}")
    assert _entry(f"X=PID-GS:{f}") == Entry("X", "PID-GS", f)
    with pytest.raises(argparse.ArgumentTypeError, match="LABEL=GOVERNOR:DESIGN_FILE"):
        _entry("PID-GS")
    with pytest.raises(argparse.ArgumentTypeError, match="'PID-X' is not a registry law"):
        _entry(f"X=PID-X:{f}")
    with pytest.raises(argparse.ArgumentTypeError, match="no design file"):
        _entry(f"X=PID-GS:{tmp_path / 'none.json'}")


def test_the_goal_is_against_the_best_pid_of_each_scenario():
    entries = [Entry("A", "PID-GS", Path("a")), Entry("B", "PID-W", Path("b")), Entry("M", "DOLMMPC", Path("m"))]
    # (IAE, fuel activity, fluct std, failed) per (scenario, engine, seed)
    res = {"A": {("load_step", "nominal", 1): (10.0, 1.0, 1.0, False), ("steady", "nominal", 1): (5.0, 1.0, 1.0, False)},
           "B": {("load_step", "nominal", 1): (8.0, 1.2, 1.0, False), ("steady", "nominal", 1): (6.0, 0.5, 0.9, False)},
           "M": {("load_step", "nominal", 1): (5.6, 1.2, 1.0, False), ("steady", "nominal", 1): (9.0, 1.0, 0.8, False)}}
    s = summary(res, entries)
    rows = {(r.split("|")[1].strip(), r.split("|")[2].strip()): r for r in table(s, entries).splitlines()[2:]}
    assert "**B** (best PID)" in rows[("load_step", "**B** (best PID)")]
    assert rows[("load_step", "M")].rstrip(" |").endswith("met")  # 5.6 = 0.7 x 8.0 at the same fuel activity
    # steady: the best PID by IAE is A; M's fluctuation and fuel activity are no higher than A's
    assert rows[("steady", "M")].rstrip(" |").endswith("met")
    res["M"][("load_step", "nominal", 1)] = (5.6, 1.3, 1.0, False)  # more fuel activity than the best PID's
    rows = {(r.split("|")[1].strip(), r.split("|")[2].strip()): r for r in table(summary(res, entries), entries).splitlines()[2:]}
    assert rows[("load_step", "M")].rstrip(" |").endswith("missed")


def test_the_bounds_table_puts_each_figure_in_its_column():
    from hil.tuning.claim import bounds_table

    entries = [Entry("A", "PID-GS", Path("a")), Entry("M", "DOLMMPC", Path("m"))]
    # {scenario: {label: (IAE, fuel activity, fluct std, failed, share at the limit)}}
    summ = {"load_step": {"A": (50.0, 1.0, 1.0, 0, 0.7), "M": (55.0, 1.0, 1.0, 0, 0.6)},
            "first_loading": {"A": (10.0, 1.0, 1.0, 0, 0.0), "M": (9.0, 1.0, 1.0, 0, 0.0)},
            "steady": {"A": (9.0, 1.0, 1.0, 0, 0.0), "M": (9.0, 1.0, 1.0, 0, float("nan"))}}
    # (oracle bound, causal bound, oracle limit governor's run, causal one's)
    bounds = {"load_step": (20.0, 40.0, 45.0, 60.0), "first_loading": (8.0, 9.0, 12.0, 13.0)}
    rows = {r.split("|")[1].strip(): [c.strip() for c in r.split("|")[2:-1]] for r in
            bounds_table(summ, bounds, entries, frozenset({"steady"})).splitlines()[2:]}
    assert rows["load_step"][:6] == ["A 50.0", "20.0 (0.40)", "40.0 (0.80)", "45.0 (0.90)", "60.0 (1.20)",
                                     "excluded if causal"]
    assert rows["load_step"][6:] == ["0.70", "0.60"]
    assert rows["first_loading"][5] == "excluded"  # even the oracle bound is above 0.7 x the best PID's IAE
    assert rows["steady"][1:6] == ["–"] * 4 + ["no bound (no discrete event)"] and rows["steady"][-1] == "–"
