"""The fixed-point governor through cffi: helpers, fhan, equivalence with the float reference on
every scenario, the closed loop, limiter, start, overspeed, bad inputs, sanitizers."""

import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.observer import fhan
from hil.host.ecu import CGovernor
from tests.support.replay import replay_errors
from hil.host.build import load, sanitizer_env
from controllers.identification import identify
from hil.study.runs import simulate
from plant.params import load_engine_params
from plant.scenarios import SCENARIO_NAMES, scenario
from tests.support.c_helpers import load_test_only

P = load_engine_params()
# the release build and the test-only helpers, set by _firmware from the session's pipeline (not at
# import: collecting the tests builds nothing)
MOD = ffi = lib = TEST_ONLY = None
FX = FU = FD = FT = FV = FR = 0


@pytest.fixture(scope="module", autouse=True)
def _firmware(pipeline):
    """The release build, its formats and the test-only helpers as this module's globals."""
    global MOD, ffi, lib, TEST_ONLY, FX, FU, FD, FT, FV, FR
    MOD = load("release")
    ffi, lib = MOD.ffi, MOD.lib
    TEST_ONLY = load_test_only().lib  # dg_mul_q, dg_div_q, dg_sdiv_sat, dg_fhan_q: not in the firmware
    FX, FU, FD, FT, FV, FR = lib.DG_F_X, lib.DG_F_U, lib.DG_F_D, lib.DG_F_T, lib.DG_F_V, lib.DG_F_R0


# ------------------------------------------------------------------------ fixed point --
@pytest.mark.parametrize("v,s,expected", [(5, 1, 3), (-5, 1, -2), (4, 1, 2), (-4, 1, -2), (7, 2, 2), (-7, 2, -2),
                                          (-6, 2, -1), (-1, 1, 0), (-3, 1, -1), (1, 1, 1), (-(2**40) - 3, 20, -(2**20)),
                                          (0, 5, 0), (2**62 - 1, 62, 1), (-(2**62) + 1, 62, -1), (-(2**61), 62, 0),
                                          (-(2**61) - 1, 62, -1)])
def test_rounding_shift(v, s, expected):
    """Pins the rounding: to nearest, ties toward +infinity, negative values included (computed
    without an implementation-defined right shift)."""
    assert lib.dg_shr_round(v, s) == expected


@given(st.integers(-(2**62) + 1, 2**62 - 1), st.integers(0, 62))
@settings(max_examples=300, deadline=None, database=None)
def test_rounding_shift_is_floor_of_half_up(v, s):
    assert lib.dg_shr_round(v, s) == (v + (1 << s >> 1)) >> s


def test_saturation_and_division_by_zero():
    assert lib.dg_sat32(2**40) == 2**31 - 1 and lib.dg_sat32(-(2**40)) == -(2**31)
    fault = ffi.new("uint32_t *")
    assert TEST_ONLY.dg_div_q(123, 0, 0, 0, 0, fault) == 0 and fault[0] == 1
    assert TEST_ONLY.dg_mul_q(3 << 10, 10, -(5 << 12), 12, 8) == -(15 << 8)
    assert TEST_ONLY.dg_div_q(1 << 20, 20, 3 << 10, 10, 16, fault) == round((1 / 3) * 2**16)


@given(st.integers(0, 2**64 - 1))
@settings(max_examples=300, deadline=None, database=None)
def test_isqrt64(v):
    r = lib.dg_isqrt64(v)
    assert r * r <= v < (r + 1) * (r + 1)


@given(st.integers(0, 2**32 - 1), st.sampled_from([-1, 0, 1, "2k", "2k+1"]))
@settings(max_examples=300, deadline=None, database=None)
def test_isqrt64_next_to_squares(k, step):
    """Where the root changes (k^2 - 1, k^2, k^2 + 1, k^2 + 2k = (k+1)^2 - 1, (k+1)^2): the Newton step's
    overshoot and the fix-up loops are tested where they matter."""
    v = k * k + {"2k": 2 * k, "2k+1": 2 * k + 1}.get(step, step)
    if 0 <= v < 2**64:
        assert lib.dg_isqrt64(v) == math.isqrt(v)


@given(st.integers(1, 2**32 - 1), st.data())
@settings(max_examples=300, deadline=None, database=None)
def test_64_by_32_division_is_exact(d, data):
    """dg_udiv64_32 (two 16-bit digits on the 32-bit divide) for every quotient that fits 32 bits."""
    n = data.draw(st.integers(0, (d << 32) - 1))
    assert lib.dg_udiv64_32(n, d) == n // d


@given(st.integers(0, 2**64 - 1), st.integers(1, 2**16 - 1))
@settings(max_examples=300, deadline=None, database=None)
def test_division_by_a_16_bit_divisor_is_exact(n, d):
    assert lib.dg_udiv64_u16(n, d) == n // d


@given(st.integers(-(2**62), 2**62), st.integers(-(2**31), 2**31 - 1).filter(lambda v: v != 0))
@settings(max_examples=300, deadline=None, database=None)
def test_signed_division_truncates_toward_zero_and_saturates(n, d):
    q = abs(n) // abs(d) * (1 if (n < 0) == (d < 0) else -1)
    assert TEST_ONLY.dg_sdiv_sat(n, d) == max(-(2**31), min(2**31 - 1, q))


@given(st.integers(0, 2**32 - 1))
@settings(max_examples=300, deadline=None, database=None)
def test_step_time_is_the_exact_floor_of_h_in_seconds(h_us):
    """h in Q F_T without a 64-bit division: floor(h_us 2^F_T / 10^6), saturated."""
    assert lib.dg_gov_time_q(h_us) == min(2**31 - 1, (h_us << lib.DG_F_T) // 10**6)


def test_fhan_keeps_its_sign_when_the_root_saturates():
    fault = ffi.new("uint32_t *")
    for x1 in (2**31 - 1, -(2**31) + 1):
        got = TEST_ONLY.dg_fhan_q(x1, 0, 2**31 - 1, 1 << 20, fault)
        assert got != 0 and (got < 0) == (x1 > 0)  # fhan pushes against the error


def test_a_corrupted_table_index_is_repaired():
    g = CGovernor("DOLMMPC")
    g.start(1200.0, 150.0)
    g.g.active = 200
    out = step(g, 1200.0)
    assert out.table < lib.DG_N_TABLES and g.status & lib.DG_FAULT_ARITH


@pytest.mark.parametrize("law", ["DOLMMPC", "PID"])
def test_a_corrupted_law_code_is_repaired(law):
    """The task indexes the generated dispatch table (dg_laws[]) by the law's code: a code past it is
    repaired to the ECU's default law and flagged, never called through."""
    g = CGovernor(law)
    g.start(1200.0, 150.0)
    g.g.select = lib.DG_GOV_N_LAWS + 7
    out = step(g, 1200.0)
    assert g.g.select == lib.DG_GOV_DEFAULT == lib.DG_GOV_DOLMMPC and g.status & lib.DG_FAULT_ARITH
    assert out.mode == lib.DG_MODE_CLOSED and 0 <= out.u <= out.u_lmt


def test_an_unknown_law_at_init_is_the_default():
    g = CGovernor("PID")
    lib.dg_gov_init(g.g, lib.DG_GOV_N_LAWS, 0, 1)
    assert g.g.select == lib.DG_GOV_DEFAULT


def test_fhan_matches_the_float_law():
    rng = np.random.default_rng(0)
    fault = ffi.new("uint32_t *")
    worst = 0.0
    for _ in range(5000):
        x1, x2, h0 = rng.normal(0, 80), rng.normal(0, 3000), rng.uniform(0.1, 0.45)
        q1, q2, qh = round(x1 * 2**FX), round(x2 * 2**FD), round(h0 * 2**FT)
        ref = fhan(q1 / 2**FX, q2 / 2**FD, 6000.0, qh / 2**FT)
        got = TEST_ONLY.dg_fhan_q(q1, q2, round(6000.0 * 2**FR), qh, fault) / 2**FV
        worst = max(worst, abs(got - ref))
    assert worst < 0.01  # r/min/s^2, against a gain of 6000
    assert fault[0] == 0


# ----------------------------------------------------------------------- equivalence --
def replay(design, name, select="DOLMMPC"):
    """The float controller in closed loop on the engine; then the C governor fed the same
    inputs (h in us, boost in Pa, reference, and the fuel history applied)."""
    sc = scenario(name)
    f = simulate(select, sc, 1, design=design, params=P, ecu_inputs=True)
    u0 = design.params.cranking_fuel_mg if sc.start_from_rest else sc.initial_fuel_mg(P)
    return replay_errors(f, sc, u0, select)


@pytest.mark.parametrize("name", SCENARIO_NAMES)
@pytest.mark.parametrize("select", ["DOLMMPC", "DOLMPC", "PID"])
def test_c_output_matches_the_float_reference_at_every_step(design, name, select):
    errs, g = replay(design, name, select)
    assert errs.size > 100
    assert errs.max() <= 1e-3 * design.params.u_max_mg  # 0.1 % of u_max
    assert g.status & lib.DG_FAULT_ARITH == 0


@pytest.mark.parametrize("name", SCENARIO_NAMES)
def test_closed_loop_with_the_c_controller_follows_the_float_loop(design, name):
    sc = scenario(name)
    f = simulate("DOLMMPC", sc, 1, design=design, params=P, ecu_inputs=True)
    c = simulate(CGovernor("DOLMMPC"), sc, 1, design=design, params=P, ecu_inputs=True)
    n = min(f.t_s.size, c.t_s.size)
    assert abs(f.t_s.size - c.t_s.size) <= 1
    assert np.sqrt(np.mean((f.speed_rpm[:n] - c.speed_rpm[:n]) ** 2)) < 1.0


# ------------------------------------------------------------- limiter, start, overspeed --
def step(g, rpm, *, boost=250e3, ref=None, target=None):
    return g.step_raw(h_us=round(20e6 / rpm), ref_rpm=rpm if ref is None else ref,
                      target_rpm=(rpm if ref is None else ref) if target is None else target,
                      ramp_rpm_per_s=100.0, boost_pa=round(boost))


def test_start_mode_then_closed_loop():
    g = CGovernor("DOLMMPC")
    lib.dg_gov_init(g.g, lib.DG_GOV_DOLMMPC, 0, 0)
    for rpm in (60.0, 150.0, 299.0):
        out = step(g, rpm, ref=600.0)
        assert out.mode == lib.DG_MODE_CRANKING and out.u == lib.dg_cal.cranking_u
    out = step(g, 301.0, ref=600.0)
    assert out.mode == lib.DG_MODE_CLOSED and out.z2 == 0  # the observer starts with z2 = 0
    assert out.z1 == round(20e6 / round(20e6 / 301.0) * 2**FX) or abs(out.z1 - out.x) <= 1


def test_limiter_holds_fuel_between_zero_and_the_smoke_limit():
    g = CGovernor("DOLMMPC")
    g.start(900.0, 100.0)
    for _ in range(30):  # far below the reference: the law asks for a lot
        out = step(g, 900.0, boost=110e3, ref=1500.0, target=1500.0)
        smoke = 2350.0 / (1.25 * 14.5) * 1.10  # mg at 1.10 bar
        assert 0 <= out.u <= out.u_lmt
        assert out.u_lmt / 2**FU == pytest.approx(smoke, rel=1e-6)
    assert out.u_cmd > out.u_lmt  # it is the limiter that holds it
    for _ in range(30):  # far above: the law asks for negative fuel
        out = step(g, 1500.0, ref=900.0, target=900.0)
        assert out.u >= 0
    assert out.u == 0 and out.u_cmd < 0


def test_overspeed_cuts_fuel_with_hysteresis():
    g = CGovernor("DOLMMPC")
    g.start(1500.0, 250.0)
    rated = P.rated.speed_rpm
    out = step(g, 1.14 * rated, ref=1500.0)
    assert out.mode == lib.DG_MODE_CLOSED
    out = step(g, 1.16 * rated, ref=1500.0)
    assert out.mode == lib.DG_MODE_OVERSPEED and out.u == 0 and g.status & lib.DG_FAULT_OVERSPEED
    out = step(g, 1.12 * rated, ref=1500.0)  # inside the hysteresis band: still cut
    assert out.u == 0
    out = step(g, 1.05 * rated, ref=1500.0)
    assert out.mode == lib.DG_MODE_CLOSED


@pytest.mark.parametrize("select", ["DOLMMPC", "PID"])
def test_a_warm_start_with_a_step_too_long_for_the_time_format_gives_no_fuel(select):
    """DG_GOV_ENTER_CLOSED (a warm start enters closed loop at its first step): a first step slower than
    h_max is refused as in closed loop (it overflowed the PI integrator's int64 product before)."""
    g = ffi.new("dg_gov_t *")
    lib.dg_gov_init(g, getattr(lib, f"DG_GOV_{select}"), 150 << FU, 1)
    i = ffi.new("dg_gov_in_t *", {"h_us": 2**32 - 1, "ref_x": 900 << FX, "target_x": 900 << FX,
                                  "ramp_x": 100 << FX, "boost_pa": 250_000})
    o = ffi.new("dg_gov_out_t *")
    lib.dg_gov_step(g, i, o)
    assert o.mode == lib.DG_MODE_STOPPED and o.u == 0 and g.status & lib.DG_FAULT_BAD_INPUT
    assert g.loop == lib.DG_GOV_ENTER_CLOSED  # still to enter closed loop at the next valid step
    i.h_us = 13_333
    lib.dg_gov_step(g, i, o)
    assert o.mode == lib.DG_MODE_CLOSED and g.loop == lib.DG_GOV_CLOSED_LOOP


def test_r0_in_the_result_format_is_the_firmware_s_own_requantisation():
    """dg_cal.r0_v (codegen) equals r0 moved from Q F_R0 to Q F_V as dg_requant rounds it."""
    s = FR - FV
    assert lib.dg_cal.r0_v == ((lib.dg_cal.r0 + (1 << (s - 1))) >> s if s > 0 else lib.dg_cal.r0 << -s)


@given(h_us=st.integers(0, 2**32 - 1), ref=st.floats(-5000, 5000), target=st.floats(-5000, 5000),
       ramp=st.floats(-1e4, 1e4), boost=st.integers(0, 2**32 - 1), steps=st.integers(1, 4))
@settings(max_examples=300, deadline=None, database=None)
def test_any_input_gives_bounded_fuel_and_no_crash(h_us, ref, target, ramp, boost, steps):
    g = CGovernor("DOLMMPC")
    g.start(1200.0, 150.0)
    for _ in range(steps):
        out = g.step_raw(h_us=h_us, ref_rpm=ref, target_rpm=target, ramp_rpm_per_s=ramp, boost_pa=boost)
        assert 0 <= out.u <= lib.dg_cal.u_max
        assert 0 <= out.u <= max(out.u_lmt, 0) or out.u == 0
    if h_us == 0:
        assert out.mode == lib.DG_MODE_STOPPED and g.status & lib.DG_FAULT_BAD_INPUT


def test_sanitizers_find_nothing(design):
    env = sanitizer_env()
    if env["LD_PRELOAD"] in ("", "libasan.so"):
        pytest.skip("libasan not found (gcc -print-file-name=libasan.so)")
    code = r"""
import numpy as np
from hil.host.build import load
m = load("sanitize"); ffi, lib = m.ffi, m.lib
g = ffi.new("dg_gov_t *"); i = ffi.new("dg_gov_in_t *"); o = ffi.new("dg_gov_out_t *")
rng = np.random.default_rng(1)
lib.dg_gov_init(g, lib.DG_GOV_DOLMMPC, 150 << lib.DG_F_U, 1)
for sel in (lib.DG_GOV_DOLMMPC, lib.DG_GOV_PID, lib.DG_GOV_DOLMPC):  # warm starts at the longest step
    lib.dg_gov_init(g, sel, 150 << lib.DG_F_U, 1)
    i.h_us = 2**32 - 1; i.ref_x = i.target_x = 2 * lib.dg_cal.overspeed_x; i.ramp_x = 100 << lib.DG_F_X; i.boost_pa = 250000
    lib.dg_gov_step(g, i, o)
for k in range(20000):
    i.h_us = int(rng.choice([0, 1, 100, 13333, 33333, 2**32 - 1, int(rng.integers(0, 2**32))]))
    i.ref_x = int(rng.integers(-2**31, 2**31)); i.target_x = int(rng.integers(-2**31, 2**31))
    i.ramp_x = int(rng.integers(-2**31, 2**31)); i.boost_pa = int(rng.integers(0, 2**32))
    lib.dg_gov_step(g, i, o)
    if k % 5000 == 0:
        lib.dg_gov_init(g, int(k // 5000) % 2, int(rng.integers(0, 2**31)), 1)
e = ffi.new("dg_ecu_t *"); inj = ffi.new("dg_injection_t *")
lib.dg_ecu_init(e, 0)
t = 0
for k in range(20000):
    t = (t + int(rng.integers(0, 40000))) & 0xFFFFFFFF
    lib.dg_ecu_tooth(e, t, inj)
    if k % 97 == 0: lib.dg_ecu_cam(e, t)
    lib.dg_ecu_check(e, t)
print("ok")
"""
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "ok" in proc.stdout


def test_a_c_governor_starts_on_the_released_calibration():
    """The working page is the module's, shared by every ECU and governor of a process: a run that
    calibrated it live (an in-process campaign run, an XCP write) must leave nothing to a C governor
    started after it, as an ECU's power-up (dg_ecu_init) leaves nothing to the next ECU."""
    from hil.host.ecu import CGovernor

    gov = CGovernor("DOLMMPC")
    released = int(gov.lib.dg_cal.k_h)
    gov.lib.dg_cal.k_h = released * 2
    gov.start(1500.0, 200.0)
    assert int(gov.lib.dg_cal.k_h) == released
