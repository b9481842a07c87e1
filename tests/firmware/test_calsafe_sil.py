"""Protection that calibration cannot switch off (issue 22), over the real path: pyxcp writes the
calibration live through the firmware's XCP slave on the SIL bus during a run (as `dieselgov xcp
--set` does, but with the raw bytes the master chooses: the slave, not the master's own range check,
is what must refuse), and the run's true speed and the FaultWord of the ECU's EcuMode frames on the
bus are read back.

The outside tester's findings on 4920bc8 (each reproduced here first, failing on 11ab916):

- ``cal.overspeed_x = 3000`` with ``pid_kp = pid_ki = 0`` on genset_rejection (PID): 2 989 r/min
  (3 011 on 11ab916), reported only SYNC_LOSS and TOOTH_TIME;
- ``pid_kp = pid_ki = 0`` with the released cut: 1 757 r/min (1 763), above 1.15 x rated;
- ``cal.smoke_pa = 0.0039`` (3 x the release) on load_step: the engine stalled, Mode CLOSED, 0x0000.

and their neighbours: the limit one LSB above the class limit, resume at or above the limit, a gain
row below its floor; the weakest calibration the ranges allow (every gain at its floor, the limit
at the class limit, resume at its top, both fuel limits at their floors) on genset_rejection,
load_step and accel_decel for both governors. ``test_the_table_of_maximum_speeds`` prints the
figures (pytest -s)."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from hil.host.ecu import FAULT_NAMES
from hil.sil.run import run_sil
from hil.xcp.master import XcpError
from hil.xcp.names import CalMap
from hil.xcp.session import XcpSession
from plant.params import load_engine_params
from plant.scenarios import scenario

P = load_engine_params()
LIMIT_RPM = 1.15 * P.rated.speed_rpm  # IACS UR M3: the class limit
E_RANGE = 0x22
TABLE: dict[tuple[str, str, str], dict] = {}  # (case, governor, scenario) -> figures, for the table


@pytest.fixture(autouse=True)
def released_page_after():
    """The host module is one per process: the working page these tests write (directly, or over XCP
    in a run) is put back to the release after each, so that no later test governs with it."""
    yield
    from hil.host.build import load

    load("release").lib.dg_cal_reset()


@pytest.fixture(scope="module")
def calmap(tmp_path_factory):
    from hil.cli.calibration import host_a2l

    return CalMap.of_a2l(host_a2l(tmp_path_factory.mktemp("a2l") / "dg_ecu_host.a2l"))


@pytest.fixture(scope="module")
def lib():
    from hil.host.build import load

    return load("release").lib


def _raw_bytes(e, raws, little):
    code = {"int32_t": "i", "uint32_t": "I"}[e.ctype]
    return struct.pack(("<" if little else ">") + f"{len(raws)}{code}", *raws)


def attack(calmap, governor, scenario_name, writes, *, t_s=0.1, reads=(), **params):
    """A SIL run with pyxcp writing ``writes`` [(name, [raw values])] at ``t_s`` in that order (raw: the
    slave judges them), then reading ``reads`` back. Returns the figures: each write's XCP answer
    (None: positive, else the error code), the values read, the largest true speed (the verdict's),
    its outcome and causes, and the FaultWord bits of every EcuMode frame on the bus."""
    codes: dict[str, int | None] = {}
    got: dict[str, list[int]] = {}

    def act(sess):
        c = sess.client
        for name, raws in writes:
            e = calmap[name]
            try:
                c.write(e.address, _raw_bytes(e, raws, c.little_endian))
                codes[name] = None
            except XcpError as exc:
                codes[name] = exc.code

    def read(sess):
        c = sess.client
        for name in reads:
            e = calmap[name]
            got[name] = e.to_raw(e.unpack(c.read(e.address, e.size * e.count), little=c.little_endian))

    sc = scenario(scenario_name, **params)
    sess = XcpSession(calmap, stop_s=sc.duration_s - 0.05)
    res = run_sil(governor, sc, 0, attach=lambda i, ch: sess.attach(i, ch) + [(t_s, lambda: act(sess)),
                                                                            (t_s + 0.05, lambda: read(sess))])
    sess.close()
    assert not sess.errors, sess.errors
    v = res.verdict
    word = int(res.extra["faults_reported"])
    return {"codes": codes, "reads": got, "max_rpm": float(v.max_speed_rpm), "outcome": v.outcome,
            "kinds": tuple(v.kinds), "faults": tuple(n for b, n in enumerate(FAULT_NAMES) if word >> b & 1),
            "mode": int(res.extra["ecu_mode"])}


def _record(case, governor, scenario_name, r):
    TABLE[case, governor, scenario_name] = r
    return r


def raw(calmap, name, value):
    e = calmap[name]
    return int(round(value * 2**e.frac))


def floor_rows(lib, calmap):
    """Every DOLMMPC gain row scaled to its floor: each element the released one times k_sum_min / sum,
    rounded up (the sum at k_sum_min or just above)."""
    out = []
    for i in range(lib.DG_N_TABLES):
        ref = [lib.dg_tables_ref[i].k[j] for j in range(lib.DG_P)]
        m, tot = lib.dg_tables_ref[i].k_sum_min, sum(ref)
        name = f"t{lib.dg_speed_axis[i] / 2**lib.DG_F_X:g}.k"
        out.append((name, [-(-v * m // tot) for v in ref]))
    return out


def weakest(lib, calmap, governor):
    """The weakest calibration the ranges allow: the law's gains at their floor, the overspeed limit at
    the class limit, resume at the top of its range, u_max and the smoke limit at their floors."""
    lo = lambda n: calmap[n].raw_min  # noqa: E731
    hi = lambda n: calmap[n].raw_max  # noqa: E731
    gains = ([("cal.pid_kp", [lo("cal.pid_kp")]), ("cal.pid_ki", [lo("cal.pid_ki")])] if governor == "PID"
             else floor_rows(lib, calmap))
    return gains + [("cal.overspeed_x", [hi("cal.overspeed_x")]), ("cal.resume_x", [hi("cal.resume_x")]),
                    ("cal.u_max", [lo("cal.u_max")]), ("cal.smoke_pa", [lo("cal.smoke_pa")])]


# --- the findings ----------------------------------------------------------------------------------------

def test_an_overspeed_limit_at_twice_rated_with_zero_gains_is_refused(calmap, lib):
    """Finding 1: each of the three writes refused (ERR_OUT_OF_RANGE), the working page the release."""
    w = [("cal.pid_kp", [0]), ("cal.pid_ki", [0]), ("cal.overspeed_x", [raw(calmap, "cal.overspeed_x", 3000.0)])]
    r = _record("finding 1: kp = ki = 0, overspeed_x = 3000", "PID", "genset_rejection",
                attack(calmap, "PID", "genset_rejection", w, reads=("cal.overspeed_x", "cal.pid_kp", "cal.pid_ki")))
    assert r["codes"] == {"cal.pid_kp": E_RANGE, "cal.pid_ki": E_RANGE, "cal.overspeed_x": E_RANGE}
    assert r["reads"] == {"cal.overspeed_x": [lib.dg_cal_ref.overspeed_x], "cal.pid_kp": [lib.dg_cal_ref.pid_kp],
                          "cal.pid_ki": [lib.dg_cal_ref.pid_ki]}
    assert r["max_rpm"] <= LIMIT_RPM


def test_zero_gains_with_the_released_limit_are_refused(calmap):
    """Finding 2: kp = ki = 0 refused (the trip that holds zero gains below the limit all the same:
    tests/firmware/test_calsafe.py)."""
    r = _record("finding 2: kp = ki = 0", "PID", "genset_rejection",
                attack(calmap, "PID", "genset_rejection", [("cal.pid_kp", [0]), ("cal.pid_ki", [0])]))
    assert r["codes"] == {"cal.pid_kp": E_RANGE, "cal.pid_ki": E_RANGE}
    assert r["max_rpm"] <= LIMIT_RPM


@pytest.mark.parametrize("governor", ["PID", "DOLMMPC"])
def test_a_smoke_limit_that_over_fuels_is_refused(calmap, governor):
    """Finding 3: smoke_pa = 0.0039 mg/Pa (3 x the release: fuel past the torque peak, the engine stalled
    on load_step with Mode CLOSED and no fault) refused; the load step governed."""
    r = _record("finding 3: smoke_pa = 0.0039", governor, "load_step",
                attack(calmap, governor, "load_step", [("cal.smoke_pa", [raw(calmap, "cal.smoke_pa", 0.0039)])]))
    assert r["codes"] == {"cal.smoke_pa": E_RANGE}
    assert r["outcome"] == "governed" and r["max_rpm"] <= LIMIT_RPM


# --- the neighbours ----------------------------------------------------------------------------------------

def test_the_limit_one_lsb_above_the_class_limit_is_refused_and_at_it_accepted(calmap, lib):
    top = calmap["cal.overspeed_x"].raw_max
    assert top == round(LIMIT_RPM * 2**lib.DG_F_X)
    r = attack(calmap, "PID", "steady", [("cal.overspeed_x", [top + 1]), ("cal.resume_x", [top])],
               reads=("cal.overspeed_x", "cal.resume_x"), duration_s=0.5)
    assert r["codes"] == {"cal.overspeed_x": E_RANGE, "cal.resume_x": E_RANGE}  # resume: its range ends below
    r = attack(calmap, "PID", "steady", [("cal.overspeed_x", [top])], reads=("cal.overspeed_x",), duration_s=0.5)
    assert r["codes"] == {"cal.overspeed_x": None} and r["reads"]["cal.overspeed_x"] == [top]


def test_resume_at_or_above_the_limit_is_refused_whole_and_the_page_untouched(calmap, lib):
    """The cross-field rule at the slave: with the limit lowered to 1 690 r/min, resume written to
    1 700 or to 1 690 is refused with ERR_OUT_OF_RANGE, resume stays 1 650; lowering both works with
    resume first (then the limit), and a limit written below the resume in force is refused."""
    os_, rs = (lambda v: raw(calmap, "cal.overspeed_x", v)), (lambda v: raw(calmap, "cal.resume_x", v))
    w = [("cal.overspeed_x", [os_(1690.0)]), ("cal.resume_x", [rs(1700.0)])]
    r = _record("resume 1700 above overspeed_x 1690", "PID", "genset_rejection",
                attack(calmap, "PID", "genset_rejection", w, reads=("cal.overspeed_x", "cal.resume_x")))
    assert r["codes"] == {"cal.overspeed_x": None, "cal.resume_x": E_RANGE}
    assert r["reads"] == {"cal.overspeed_x": [os_(1690.0)], "cal.resume_x": [lib.dg_cal_ref.resume_x]}
    assert r["max_rpm"] <= 1690.0 and "OVERSPEED" in r["faults"]  # the lowered limit holds too
    r = attack(calmap, "PID", "steady", [("cal.overspeed_x", [os_(1690.0)]), ("cal.resume_x", [rs(1690.0)])],
               reads=("cal.resume_x",), duration_s=0.5)
    assert r["codes"]["cal.resume_x"] == E_RANGE and r["reads"]["cal.resume_x"] == [lib.dg_cal_ref.resume_x]
    r = attack(calmap, "PID", "steady", [("cal.resume_x", [rs(1700.0)]), ("cal.overspeed_x", [os_(1690.0)])],
               reads=("cal.overspeed_x", "cal.resume_x"), duration_s=0.5)
    assert r["codes"] == {"cal.resume_x": None, "cal.overspeed_x": E_RANGE}
    assert r["reads"] == {"cal.overspeed_x": [lib.dg_cal_ref.overspeed_x], "cal.resume_x": [rs(1700.0)]}
    r = attack(calmap, "PID", "steady", [("cal.resume_x", [rs(1600.0)]), ("cal.overspeed_x", [os_(1660.0)])],
               reads=("cal.overspeed_x", "cal.resume_x"), duration_s=0.5)
    assert r["codes"] == {"cal.resume_x": None, "cal.overspeed_x": None}
    assert r["reads"] == {"cal.overspeed_x": [os_(1660.0)], "cal.resume_x": [rs(1600.0)]}


def test_a_gain_row_below_its_floor_is_refused_whole(calmap, lib):
    """t1500.k at 0.3 x the release (its sum below k_sum_min, half the release's; each element within
    its own range) refused, the row unchanged; the row at its floor accepted."""
    i = lib.DG_N_TABLES - 1
    ref = [lib.dg_tables_ref[i].k[j] for j in range(lib.DG_P)]
    low = [(3 * v) // 10 for v in ref]
    row = calmap["t1500.k"]
    assert all(row.raw_min <= v <= row.raw_max for v in low) and sum(low) < lib.dg_tables_ref[i].k_sum_min
    r = _record("t1500.k at 0.3 x", "DOLMMPC", "genset_rejection",
                attack(calmap, "DOLMMPC", "genset_rejection", [("t1500.k", low)], reads=("t1500.k",)))
    assert r["codes"] == {"t1500.k": E_RANGE} and r["reads"]["t1500.k"] == ref
    at = dict(floor_rows(lib, calmap))["t1500.k"]
    r = attack(calmap, "DOLMMPC", "steady", [("t1500.k", at)], reads=("t1500.k", "t1500.k_cum"), duration_s=0.5)
    assert r["codes"] == {"t1500.k": None} and r["reads"]["t1500.k"] == at
    assert r["reads"]["t1500.k_cum"][-1] == sum(at) >= lib.dg_tables_ref[i].k_sum_min


@pytest.mark.parametrize("scenario_name", ["genset_rejection", "load_step", "accel_decel"])
@pytest.mark.parametrize("governor", ["PID", "DOLMMPC"])
def test_the_weakest_calibration_the_ranges_allow_holds_the_class_limit(calmap, lib, governor, scenario_name):
    """Every write acknowledged; the true speed at or below 1.15 x rated, never stalled; where the trip
    had to act (the PI at its floor on the full rejection) OVERSPEED is on the bus."""
    w = weakest(lib, calmap, governor)
    r = _record("weakest calibration", governor, scenario_name, attack(calmap, governor, scenario_name, w))
    assert all(c is None for c in r["codes"].values()), r["codes"]
    assert r["max_rpm"] <= LIMIT_RPM, r["max_rpm"]
    assert "stalled" not in r["kinds"] and "overspeed" not in r["kinds"]
    if r["max_rpm"] > 1650.0:  # above the released resume speed: the cut acted
        assert "OVERSPEED" in r["faults"], r["faults"]
    if (governor, scenario_name) == ("PID", "genset_rejection"):
        assert "OVERSPEED" in r["faults"]  # 1 739 r/min at the gain floor without the trip
    else:
        assert r["outcome"] == "governed" and not r["faults"], r


@pytest.mark.parametrize("scenario_name", ["load_step", "genset_load"])
@pytest.mark.parametrize("governor", ["PID", "DOLMMPC"])
def test_the_smoke_limit_at_its_floor_still_carries_the_load(calmap, governor, scenario_name):
    r = _record("smoke_pa at its floor", governor, scenario_name,
                attack(calmap, governor, scenario_name, [("cal.smoke_pa", [calmap["cal.smoke_pa"].raw_min])]))
    assert r["codes"] == {"cal.smoke_pa": None}
    assert r["outcome"] == "governed" and not r["faults"] and r["max_rpm"] <= LIMIT_RPM


def test_the_table_of_maximum_speeds(capsys):
    """The figures of the runs above: the largest true speed per run, the XCP answers, the faults the
    ECU's EcuMode frames carried."""
    if not TABLE:
        pytest.skip("run with the module's other tests")
    lines = ["| case | governor | scenario | writes refused | max true speed (r/min) | outcome | FaultWord |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for (case, governor, scenario_name), r in TABLE.items():
        refused = ", ".join(n for n, c in r["codes"].items() if c is not None) or "-"
        lines.append(f"| {case} | {governor} | {scenario_name} | {refused} | {r['max_rpm']:.1f} | "
                     f"{r['outcome']} | {', '.join(r['faults']) or '-'} |")
    with capsys.disabled():
        print("\n" + "\n".join(lines))
    assert max(r["max_rpm"] for r in TABLE.values()) <= LIMIT_RPM
