"""The engine model's fast paths give the numbers of the plain forms they replace, bit for bit:
the gas path step with the compressor and turbine written out, the short step on Python floats,
the events skipped when none is due, edges on the grid taken instead of interpolated, the load
profile on lists, the constant telegraph reference. (The closed loop's records are pinned in
tests/hil/loop/test_record_digests.py.)"""

import math

import numpy as np
import pytest

import plant.engine as engine_mod
from plant.crankview import _on_grid
from plant.cylinders import Cylinders
from plant.gaspath import GasPath, GasState, MAX_STEP_S, _phi
from plant.loads import constant_load
from plant.params import load_engine_params
from plant.scenarios import LoadSchedule, Telegraph, scenario

P = load_engine_params()
SOI = P.injector.soi_nominal_deg


@pytest.fixture(autouse=True)
def python_forms(monkeypatch):
    """These tests pin the Python forms against each other; the compiled kernel (plant.kernel) is
    held to them in tests/plant/test_kernel.py."""
    monkeypatch.setenv("DG_PLANT_KERNEL", "python")


def reference_gas_step(gas: GasPath, s: GasState, dt_s, speed_rpm, fuel_kg_s, burned_kg_s=None) -> GasState:
    """GasPath.step as it was written before the hot path: through compressor, turbine and _phi."""
    n_sub = max(1, math.ceil(dt_s / MAX_STEP_S - 1e-9))
    h = dt_s / n_sub
    p_im, p_em, e_tc = s.p_im_pa, s.p_em_pa, s.e_tc_j
    w_ic_k = gas.w_ic_per_pa_rpm * speed_rpm
    burned = fuel_kg_s if burned_kg_s is None else burned_kg_s
    floor = 0.2 * gas.p0
    j_e = -2.0 * gas.c_b / gas.j_tc
    phi_e = _phi(j_e * h)
    for _ in range(n_sub):
        omega = math.sqrt(2.0 * e_tc / gas.j_tc) if e_tc > 0.0 else 0.0
        w_c, p_c, dwc = gas.compressor(p_im, omega)
        w_ic = w_ic_k * p_im
        w_ec = w_ic + fuel_kg_s
        t_em = gas.t_im + (gas.exh_heat * burned / w_ec if w_ec > 1e-9 else 0.0)
        w_t, p_t, dwt = gas.turbine(p_em, t_em)
        k_em = gas.k_em * t_em
        j_im = gas.k_im * (dwc - w_ic_k)
        j_em = -k_em * dwt
        p_im = max(floor, p_im + h * gas.k_im * (w_c - w_ic) * _phi(j_im * h))
        p_em = max(floor, p_em + h * k_em * (w_ec - w_t) * _phi(j_em * h))
        e_tc = max(0.0, e_tc + h * (p_t - p_c + j_e * e_tc) * phi_e)
    return GasState(p_im, p_em, e_tc)


def test_gas_path_step_is_the_compressor_and_turbine_written_out():
    gas = GasPath(P)
    rng = np.random.default_rng(3)
    p0 = gas.p0
    n = 0
    for _ in range(3000):
        # wide states: the compressor's and the turbine's linear continuations, a stopped rotor,
        # backflow, a stopped engine, no fuel
        s = GasState(p0 * rng.uniform(0.2, 4.0), p0 * rng.choice([rng.uniform(0.2, 1.06), rng.uniform(1.0, 5.0)]),
                     float(rng.choice([0.0, rng.uniform(0.0, 3e4)])))
        dt = float(rng.choice([rng.uniform(1e-4, 0.05), 0.1]))
        speed = float(rng.choice([0.0, rng.uniform(50.0, 2000.0)]))
        fuel = float(rng.choice([0.0, rng.uniform(0.0, 0.05)]))
        burned = None if rng.random() < 0.5 else fuel * rng.uniform(0.0, 1.0)
        a = gas.step(s, dt, speed, fuel, burned)
        b = reference_gas_step(gas, s, dt, speed, fuel, burned)
        assert (a.p_im_pa, a.p_em_pa, a.e_tc_j) == (b.p_im_pa, b.p_em_pa, b.e_tc_j)
        n += 1
    assert n == 3000


def _records(eng, steps, fuel_mg):
    """Step ``eng`` through ``steps`` (angles), one command per step; every record's fields."""
    out = []
    for k, angle in enumerate(steps):
        eng.inject(eng.next_cylinder, SOI, fuel_mg=fuel_mg * (1.0 + 0.1 * ((k % 5) - 2)))
        r = eng.advance(angle)
        out.append((r.time_s, r.angle_deg, r.speed_rpm, r.h_s, r.measured_h_s, r.mean_speed_rpm,
                    r.measured_speed_rpm, r.tooth_time_s.tobytes(), r.tooth_id.tobytes(), r.cam_time_s.tobytes(),
                    r.next_cylinder, r.p_im_pa, r.p_em_pa, r.lambda_, r.turbo_rpm, r.load_nm, r.stalled))
        if r.stalled:
            break
    return out, (eng.counters.fired, eng.counters.missed, eng.counters.late)


STEPS = [6.0, 114.0, 6.0, 6.0, 108.0, 12.0, 3.0, 105.0, 1.0, 119.0] * 40


@pytest.mark.parametrize("name, res", [("periodic_load", 1.0), ("start", 1.0), ("genset_load", 1.0),
                                       ("load_step", 1.0), ("periodic_load", 0.5)])
def test_short_steps_and_skipped_events_give_the_plain_path_numbers(monkeypatch, name, res):
    """The same engine stepped with the fast paths and with them off (every step through numpy,
    the cylinders looked at in every step): the same records, bit for bit. ``start``: the starter
    on; ``genset_load``: the alternator's torque; 0.5 deg: a tooth is 12 grid points."""
    sc = scenario(name)
    fuel = sc.initial_fuel_mg(P) or 60.0
    fast = _records(sc.make_engine(P, seed=2, record=False, resolution_deg=res), STEPS, fuel)
    monkeypatch.setattr(engine_mod, "SHORT_STEPS", 0)
    monkeypatch.setattr(Cylinders, "update_next_event", lambda self: setattr(self, "next_event", -math.inf))
    plain = _records(sc.make_engine(P, seed=2, record=False, resolution_deg=res), STEPS, fuel)
    assert fast == plain


def test_a_short_step_that_stalls_stalls_on_both_paths(monkeypatch):
    def stall(short: int):
        monkeypatch.setattr(engine_mod, "SHORT_STEPS", short)
        eng = scenario("periodic_load").make_engine(P, seed=0, record=False)
        eng.load = constant_load(extra_nm=2e6)  # a load no engine turns: stalled within a tooth or two
        recs = [eng.advance(6.0) for _ in range(3)]
        return [(r.stalled, r.time_s, r.p_im_pa) for r in recs], eng.stalled

    fast, plain = stall(12), stall(0)
    assert fast == plain and fast[1] and fast[0][0][0]


def test_edges_on_the_grid_are_the_grid_times():
    times = np.cumsum(np.random.default_rng(0).uniform(1e-4, 2e-4, 121))
    rel = np.array([3.0, 9.0, 120.0, 0.0])
    idx = _on_grid(rel, 120)
    assert idx is not None and np.array_equal(times.take(idx), np.interp(rel, np.arange(121.0), times))
    assert _on_grid(np.array([2.5]), 120) is None and _on_grid(np.array([121.0]), 120) is None


def test_the_load_profile_is_the_schedules_at_every_time():
    sched = LoadSchedule(factor=0.7, steps=((1.0, 0.2), (2.0, -0.1), (2.0, 0.3)), periodic_fraction=0.1,
                         periodic_period_s=3.0, periodic_start_s=0.5, noise_fraction=0.02)
    bound = sched.bind(2500.0, 4, 5.0)
    step_t = np.array([t for t, _ in sched.steps])
    step_v = np.array([f for _, f in sched.steps]) * 2500.0
    noise = np.random.default_rng([4, 0x10AD]).standard_normal(int(math.ceil(5.0 / 0.01)) + 2) * 0.02 * 2500.0
    for t in np.concatenate((np.linspace(0.0, 6.0, 997), [1.0, 2.0, 0.5])).tolist():
        k = int(np.searchsorted(step_t, t, side="right"))
        want = float(step_v[k - 1]) if k else 0.0
        if t >= 0.5:
            want += 0.1 * 2500.0 * math.sin(2.0 * math.pi * (t - 0.5) / 3.0)
        want += float(noise[min(int(t / 0.01), noise.size - 1)])
        assert bound.extra_nm(t) == want
        assert bound(t) == (True, 0.7, want, 0.0)


@pytest.mark.parametrize("tg", [Telegraph(1200.0), Telegraph(600.0, ((2.0, 900.0), (5.0, 600.0)))])
def test_the_reference_is_np_interp_of_its_breakpoints(tg):
    ts, rs = tg.breakpoints
    for t in [0.0, 0.1, 2.0, 3.3, 7.0, 100.0]:
        assert tg.reference_rpm(t) == np.interp(t, ts, rs)


def test_engines_share_tables_and_equilibria_and_still_build_from_unhashable_parameters():
    import dataclasses

    from plant.engine import CylinderEngine

    a, b = CylinderEngine(P, seed=1, fuel_mg=100.0), CylinderEngine(P, seed=1, fuel_mg=100.0)
    assert a.tables is b.tables and a.gas_state == b.gas_state and a.gas_state is not b.gas_state
    odd = dataclasses.replace(P, geometry=dataclasses.replace(P.geometry, firing_order=list(P.geometry.firing_order)))
    with pytest.raises(TypeError):
        hash(odd)
    c = CylinderEngine(odd, seed=1, fuel_mg=100.0)
    assert c.tables is not a.tables and c.gas_state == a.gas_state
    assert _records(c, STEPS[:40], 100.0) == _records(a, STEPS[:40], 100.0)
