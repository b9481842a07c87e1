"""The compiled kernel (plant.kernel) is the Python forms bit for bit: the gas path's step over wide
random states, the crank's integration over every step length, with the starter, the alternator,
the record on and off, a stall; a value that is not finite is left to the Python form."""

import math

import numpy as np
import pytest

from plant import kernel as kernel_mod
from plant.gaspath import GasPath, GasState
from plant.loads import constant_load
from plant.params import load_engine_params
from plant.scenarios import scenario

from tests.plant.test_hotpath import STEPS, SOI, _records, reference_gas_step

P = load_engine_params()


def test_the_kernel_is_built_here():
    """CI and a developer's machine have gcc: the model must not quietly run its Python forms."""
    mod = kernel_mod.kernel()
    assert mod is not None and hasattr(mod.lib, "pk_gas_step")
    assert kernel_mod.kernel() is mod  # built once, loaded once


def test_a_kernel_choice_that_is_neither_is_refused(monkeypatch):
    monkeypatch.setenv("DG_PLANT_KERNEL", "fortran")
    with pytest.raises(ValueError, match="DG_PLANT_KERNEL='fortran': choose c .* or python"):
        GasPath(P)


def _states(rng, p0, n):
    for _ in range(n):
        s = GasState(p0 * rng.uniform(0.2, 4.0), p0 * rng.choice([rng.uniform(0.2, 1.06), rng.uniform(1.0, 5.0)]),
                     float(rng.choice([0.0, rng.uniform(0.0, 3e4)])))
        dt = float(rng.choice([rng.uniform(1e-5, 0.05), 0.1, 0.015, 0.03]))
        speed = float(rng.choice([0.0, rng.uniform(50.0, 2000.0)]))
        fuel = float(rng.choice([0.0, rng.uniform(0.0, 0.05)]))
        burned = None if rng.random() < 0.5 else fuel * rng.uniform(0.0, 1.0)
        yield s, dt, speed, fuel, burned


def test_the_gas_step_is_the_python_forms_bit_for_bit(monkeypatch):
    c = GasPath(P)
    monkeypatch.setenv("DG_PLANT_KERNEL", "python")
    py = GasPath(P)
    assert c._kstep is not None and py._kstep is None
    rng = np.random.default_rng(11)
    n = 0
    for s, dt, speed, fuel, burned in _states(rng, c.p0, 20000):
        a = c.step(s, dt, speed, fuel, burned)
        b = py.step(s, dt, speed, fuel, burned)
        r = reference_gas_step(py, s, dt, speed, fuel, burned)
        assert (a.p_im_pa, a.p_em_pa, a.e_tc_j) == (b.p_im_pa, b.p_em_pa, b.e_tc_j) == (r.p_im_pa, r.p_em_pa, r.e_tc_j)
        n += 1
    assert n == 20000


def test_a_value_that_is_not_finite_is_the_python_forms_answer(monkeypatch):
    c = GasPath(P)
    monkeypatch.setenv("DG_PLANT_KERNEL", "python")
    py = GasPath(P)
    s = GasState(c.p0, c.p0, 100.0)
    with pytest.raises(ValueError):  # math.ceil(nan)
        c.step(s, math.nan, 1000.0, 0.01)
    with pytest.raises(ValueError):
        py.step(s, math.nan, 1000.0, 0.01)
    hot = GasState(c.p0, c.p0, 1e308)  # a rotor energy whose sum overflows: the Python form's inf
    a, b = c.step(hot, 0.01, 1000.0, 0.01), py.step(hot, 0.01, 1000.0, 0.01)
    assert repr((a.p_im_pa, a.p_em_pa, a.e_tc_j)) == repr((b.p_im_pa, b.p_em_pa, b.e_tc_j))


@pytest.mark.parametrize("name, res, record", [("periodic_load", 1.0, False), ("periodic_load", 1.0, True),
                                               ("start", 1.0, False), ("start", 1.0, True),
                                               ("genset_load", 1.0, False), ("load_step", 0.5, False),
                                               ("load_step", 0.5, True)])
def test_the_engine_steps_as_on_the_python_forms(monkeypatch, name, res, record):
    """Whole engines stepped through every step length (1 to 119 grid points): the same records and,
    with the record on, the same crank-angle trace, bit for bit."""
    sc = scenario(name)
    fuel = sc.initial_fuel_mg(P) or 60.0

    def run():
        eng = sc.make_engine(P, seed=5, record=record, resolution_deg=res)
        recs = _records(eng, STEPS, fuel)
        trace = {k: np.asarray(v).tobytes() for k, v in eng.trace().items()} if record else None
        return recs, trace

    fast = run()
    monkeypatch.setenv("DG_PLANT_KERNEL", "python")
    plain = run()
    assert fast[0] == plain[0]
    assert fast[1] == plain[1]


def test_a_stall_is_a_stall_on_both(monkeypatch):
    def stall(choice):
        monkeypatch.setenv("DG_PLANT_KERNEL", choice)
        eng = scenario("periodic_load").make_engine(P, seed=0, record=False)
        eng.load = constant_load(extra_nm=2e6)
        recs = [eng.advance(a) for a in (6.0, 114.0, 6.0)]
        return [(r.stalled, r.time_s, r.p_im_pa) for r in recs], eng.stalled

    fast, plain = stall("c"), stall("python")
    assert fast == plain and fast[1]


def test_no_compiler_warns_and_runs_the_python_forms(monkeypatch, tmp_path):
    """A machine without a C compiler: one warning naming why, then the Python forms."""
    monkeypatch.setattr(kernel_mod, "_STATE", {})
    monkeypatch.setattr(kernel_mod, "BUILD", tmp_path)
    monkeypatch.setattr(kernel_mod, "MODULE", "_dg_plant_kernel_nocc")
    monkeypatch.setenv("CC", "no-such-cc")
    with pytest.warns(RuntimeWarning, match="no C compiler 'no-such-cc'"):
        gas = GasPath(P)
    assert gas._kstep is None
    assert not list(tmp_path.glob("*/*.so"))


def test_a_copied_engine_steps_as_its_original(monkeypatch):
    """Engines are deep-copied (test templates) and pickled (Dask): the kernel's pointers are made
    again for the copy, on the copy's own arrays."""
    import copy
    import pickle

    eng = scenario("load_step").make_engine(P, seed=1, record=False)
    eng.advance(6.0)  # the kernel's pointers are in use
    twin, thawed = copy.deepcopy(eng), pickle.loads(pickle.dumps(eng))
    a, b, c = (_records(e, STEPS[:40], 60.0) for e in (eng, twin, thawed))
    assert a == b == c
