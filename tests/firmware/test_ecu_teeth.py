"""dg_ecu_teeth (a buffer of crank edges in one call) is dg_ecu_tooth called for each edge: the same
steps, the same last injection, the same ECU state after every buffer; and Ecu.teeth, which the
direct loop feeds through it, answers as Ecu.tooth called edge by edge."""

import numpy as np
import pytest

from hil.host.build import load
from hil.host.ecu import Ecu
from plant.engine import CylinderEngine
from plant.params import load_engine_params

# the release build, set by _firmware from the session's pipeline (not at import: collecting the tests
# builds nothing)
ffi = lib = None
P = load_engine_params()


@pytest.fixture(scope="module", autouse=True)
def _firmware(pipeline):
    """The release build's ffi and lib as this module's globals."""
    global ffi, lib
    mod = load("release")
    ffi, lib = mod.ffi, mod.lib


def engine_edges_us(seed: int, firings: int = 240) -> list[tuple[list[int], list[int]]]:
    """The crank and cam edges of a warm engine on a constant fuel (jitter and noise on), one pair
    of lists per 40-deg step, on the 1 us capture timer."""
    fuel_mg = 0.45 * P.injector.fuel_max_mg
    eng = CylinderEngine(P, seed=seed, speed_rpm=1200.0, fuel_mg=fuel_mg, record=False)
    out = []
    for k in range(firings * 3):
        if k % 3 == 0:  # open loop on a constant fuel: the next firing's command
            eng.inject(eng.next_cylinder, P.injector.soi_nominal_deg, fuel_mg=fuel_mg)
        rec = eng.advance(40.0)
        out.append(tuple([int(np.floor(t * 1e6)) % 2**32 for t in ts.tolist()]
                         for ts in (rec.tooth_time_s, rec.cam_time_s)))
    return out


def noisy_edges_us(seed: int, n: int = 4000) -> list[tuple[list[int], list[int]]]:
    """Edges a sick pickup gives: periods from noise to a stop, the timer wrapping, batches of 0 to 12."""
    rng = np.random.default_rng(seed)
    t, out = int(rng.integers(0, 2**32)), []
    while n > 0:
        k = int(rng.integers(0, 13))
        batch = []
        for _ in range(k):
            t = (t + int(rng.choice([0, 1, 300, 1600, 1700, 5000, int(rng.integers(0, 200000))]))) % 2**32
            batch.append(t)
        out.append((batch, [t] if k and rng.random() < 0.1 else []))
        n -= k
    return out


def _fresh():
    e = ffi.new("dg_ecu_t *")
    lib.dg_ecu_init(e, 0)
    return e


@pytest.mark.parametrize("batches", [engine_edges_us(3), engine_edges_us(11), noisy_edges_us(5)],
                         ids=["engine-3", "engine-11", "noisy"])
def test_a_buffer_of_edges_is_each_edge_as_dg_ecu_tooth(batches):
    one, many = _fresh(), _fresh()
    inj_one, inj_many = ffi.new("dg_injection_t *"), ffi.new("dg_injection_t *")
    for k, (batch, cams) in enumerate(batches):
        steps, last = 0, None
        for t in batch:
            if lib.dg_ecu_tooth(one, t, inj_one):
                steps += 1
                last = bytes(ffi.buffer(inj_one))
        got = lib.dg_ecu_teeth(many, batch, len(batch), inj_many)
        assert got == steps, f"batch {k}"
        if steps:
            assert bytes(ffi.buffer(inj_many)) == last, f"batch {k}: the last step's injection"
        assert bytes(ffi.buffer(many)) == bytes(ffi.buffer(one)), f"batch {k}: the ECU state"
        for e in (one, many):  # the cam edges and the background check between buffers, on both
            for t in cams:
                lib.dg_ecu_cam(e, t)
            if batch:
                lib.dg_ecu_check(e, batch[-1])


def test_the_engine_edges_run_control_steps():
    """The engine's edges find sync and run the governor (the comparison above covers steps)."""
    e, inj = _fresh(), ffi.new("dg_injection_t *")
    lib.dg_ecu_warm_start(e, 1000)
    steps = 0
    for teeth, cams in engine_edges_us(3):
        steps += lib.dg_ecu_teeth(e, teeth, len(teeth), inj)
        for t in cams:
            lib.dg_ecu_cam(e, t)
    assert steps > 200  # of 240 firings


def test_no_edges_run_nothing_and_leave_out_alone():
    e, inj = _fresh(), ffi.new("dg_injection_t *")
    inj.cylinder, inj.pulse_us = 5, 1234
    before = bytes(ffi.buffer(e))
    assert lib.dg_ecu_teeth(e, [], 0, inj) == 0
    assert bytes(ffi.buffer(e)) == before
    assert (inj.cylinder, inj.pulse_us) == (5, 1234)


def test_ecu_teeth_answers_as_tooth_edge_by_edge():
    a, b = Ecu("DOLMMPC"), Ecu("DOLMMPC")
    a.warm_start(30.0)
    b.warm_start(30.0)
    answers = 0
    for teeth, cams in engine_edges_us(7):
        last = None
        for t in teeth:
            last = a.tooth(t) or last
        got = b.teeth(teeth)
        assert got == last
        answers += got is not None
        for t in cams:
            a.cam(t)
            b.cam(t)
    assert answers > 200  # of 240 firings
