"""The classic mean-value engine model (MVEM) of the same engine, for the paper's Fig. 4.

Same parameters, same gas path, same friction and propeller as the cylinder-by-cylinder model;
the only difference is the torque: the mean compound torque of a cycle from the mean fuel, with
no cylinder events. Its cycle work ``c_im p_im + c_em p_em + c_q Q`` comes from the very cycle
tables of the cylinder model (:meth:`plant.cycle.CycleTables.work_coeffs`), which is the
calibration the paper describes ("the fuel conversion efficiency was calibrated to make the
cylinder-by-cylinder MVEM have the same speed response ... as the MVEM") done by construction.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Callable

import numpy as np

from .cycle import CycleTables, fuel_efficiency, ignition_delay_deg
from .gaspath import GasPath, GasState
from .loads import LoadProfile, LoadState, ShaftTorques, constant_load
from .params import EngineParams, ParameterError, load_engine_params

RPM_PER_RAD_S = 30.0 / math.pi


class MeanValueEngine:
    """Time-domain mean-value engine.

    Parameters
    ----------
    params : EngineParams, optional
    speed_rpm, fuel_mg : float
        initial speed and the fuel per injection whose gas-path equilibrium is the initial state.
    load : callable, optional
        ``load(t_s) -> LoadState``.
    soi_deg : float, optional
        start of injection (default ``injector.soi_nominal_deg``).
    resolution_deg : float
        grid of the cycle tables the mean torque is taken from (as the cylinder model's).
    """

    def __init__(
        self,
        params: EngineParams | None = None,
        *,
        speed_rpm: float | None = None,
        fuel_mg: float = 0.0,
        load: LoadProfile | None = None,
        soi_deg: float | None = None,
        resolution_deg: float = 1.0,
    ):
        self.params = p = params if params is not None else load_engine_params()
        self.tables = CycleTables(p, resolution_deg)
        self.gas = GasPath(p)
        self.shaft = ShaftTorques(p)
        self.load = load if load is not None else constant_load()
        self.soi_deg = p.injector.soi_nominal_deg if soi_deg is None else float(soi_deg)
        self.speed_rpm = p.rated.speed_rpm if speed_rpm is None else float(speed_rpm)
        if not (0.0 <= fuel_mg <= p.injector.fuel_max_mg):
            raise ParameterError(f"fuel_mg = {fuel_mg!r} out of range; allowed [0, {p.injector.fuel_max_mg:g}]")
        self.time_s = 0.0
        self.gas_state = self.gas.steady_state(self.speed_rpm, self.fuel_flow(fuel_mg, self.speed_rpm))

    def fuel_flow(self, fuel_mg: float, speed_rpm: float) -> float:
        """Mean fuel mass flow of ``fuel_mg`` per injection at ``speed_rpm``.

        Parameters
        ----------
        fuel_mg : float
            fuel per injection, mg.
        speed_rpm : float
            engine speed, r/min.

        Returns
        -------
        float
            the flow of every cylinder together, kg/s.
        """
        return fuel_mg * 1e-6 * self.params.geometry.cylinders * speed_rpm / 120.0

    def compound_torque(self, fuel_mg: float, speed_rpm: float, gas: GasState) -> tuple[float, float]:
        """Mean compound torque M_ip and the air-fuel ratio.

        Parameters
        ----------
        fuel_mg : float
            fuel per injection, mg.
        speed_rpm : float
            engine speed, r/min.
        gas : GasState
            the manifolds and the turbocharger.

        Returns
        -------
        tuple of float
            (M_ip in N m, lambda).
        """
        return mean_compound_torque(self.params, self.tables, fuel_mg, speed_rpm, gas, self.soi_deg)

    def step(self, dt_s: float, fuel_mg: float) -> None:
        """Advance by ``dt_s`` with ``fuel_mg`` per injection (explicit Euler on speed).

        Parameters
        ----------
        dt_s : float
            the time step, s.
        fuel_mg : float
            fuel per injection, mg.
        """
        n = self.speed_rpm
        m_ip, _ = self.compound_torque(fuel_mg, n, self.gas_state)
        load = self.load(self.time_s)
        m_net = m_ip - self.shaft.friction(n) - self.shaft.load_torque(n, load)
        self.gas_state = self.gas.step(self.gas_state, dt_s, n, self.fuel_flow(fuel_mg, n))
        self.speed_rpm = max(0.0, n + dt_s * m_net / self.params.total_inertia_kg_m2 * RPM_PER_RAD_S)
        self.time_s += dt_s

    def run(self, duration_s: float, fuel_mg: float | Callable[[float], float], *, dt_s: float = 0.002) -> dict:
        """Simulate ``duration_s`` with a constant fuel or ``fuel_mg(t)``.

        Parameters
        ----------
        duration_s : float
            simulated time, s.
        fuel_mg : float or callable
            fuel per injection (mg), or ``fuel_mg(t_s)``.
        dt_s : float
            the time step, s.

        Returns
        -------
        dict of str to numpy.ndarray
            ``time_s, speed_rpm, p_im_pa, p_em_pa, turbo_rpm, fuel_mg``, one entry per step and the start.
        """
        steps = int(round(duration_s / dt_s))
        out = {k: np.empty(steps + 1) for k in ("time_s", "speed_rpm", "p_im_pa", "p_em_pa", "turbo_rpm", "fuel_mg")}
        fuel_fn = fuel_mg if callable(fuel_mg) else (lambda t, f=float(fuel_mg): f)
        for k in range(steps + 1):
            f = fuel_fn(self.time_s)
            out["time_s"][k] = self.time_s
            out["speed_rpm"][k] = self.speed_rpm
            out["p_im_pa"][k] = self.gas_state.p_im_pa
            out["p_em_pa"][k] = self.gas_state.p_em_pa
            out["turbo_rpm"][k] = self.gas.turbo_speed_rpm(self.gas_state.e_tc_j)
            out["fuel_mg"][k] = f
            if k < steps:
                self.step(dt_s, f)
        return out


def mean_compound_torque(
    params: EngineParams, tables: CycleTables, fuel_mg: float, speed_rpm: float, gas: GasState, soi_deg: float
) -> tuple[float, float]:
    """Cycle-mean compound torque (N m) and lambda for a fuel per injection."""
    c = params.combustion
    m_f = fuel_mg * 1e-6
    air = tables_air(params) * gas.p_im_pa
    lam = air / (m_f * c.afr_stoich) if m_f * c.afr_stoich > 0 else math.inf
    q = fuel_efficiency(params, speed_rpm, lam) * m_f * c.q_lhv_j_per_kg if lam < math.inf else 0.0
    soc = soi_deg + ignition_delay_deg(params, speed_rpm)
    c_im, c_em, c_q = tables.work_coeffs(tables.soc_key(soc))
    work = c_im * gas.p_im_pa + c_em * gas.p_em_pa + c_q * q
    return params.geometry.cylinders * work / (4.0 * math.pi), lam


@lru_cache(maxsize=64)
def tables_air(params: EngineParams) -> float:
    """Trapped air per cylinder per cycle per pascal of inlet pressure (kg/Pa)."""
    return GasPath(params).trapped_air_kg(1.0)


def equilibrium_fuel_mg(
    params: EngineParams, speed_rpm: float, load: LoadState, *, soi_deg: float | None = None
) -> tuple[float, GasState]:
    """Fuel per injection that holds ``speed_rpm`` against ``load`` in steady state.

    The mean-value balance, a secant iteration on the fuel (kept per arguments: a campaign's two
    governors on one variant share it).

    Parameters
    ----------
    params : EngineParams
        the engine.
    speed_rpm : float
        the speed to hold, r/min.
    load : LoadState
        the load on the shaft.
    soi_deg : float, optional
        start of injection (default the injector's nominal), deg after TDC.

    Returns
    -------
    tuple
        (fuel per injection in mg, the gas path's state there).

    Raises
    ------
    ParameterError
        no steady state within the injector's fuel range.
    """
    return _equilibrium(params, float(speed_rpm), load, params.injector.soi_nominal_deg if soi_deg is None else soi_deg)


@lru_cache(maxsize=256)
def _equilibrium(params: EngineParams, speed_rpm: float, load: LoadState, soi_deg: float) -> tuple[float, GasState]:
    tables = _tables(params)
    gas = GasPath(params)
    shaft = ShaftTorques(params)
    need = float(shaft.friction(speed_rpm) + shaft.load_torque(speed_rpm, load))
    flow = lambda f: f * 1e-6 * params.geometry.cylinders * speed_rpm / 120.0  # noqa: E731
    state = gas.steady_state(speed_rpm, flow(0.3 * params.rated.fuel_mg))

    def excess(f: float) -> float:
        nonlocal state
        for _ in range(3):
            state = gas.steady_state(speed_rpm, flow(f), settle_s=4.0, start=state)
        return mean_compound_torque(params, tables, f, speed_rpm, state, soi_deg)[0] - need

    f0, f1 = 0.2 * params.rated.fuel_mg, 0.6 * params.rated.fuel_mg
    e0, e1 = excess(f0), excess(f1)
    for _ in range(40):
        if abs(e1) < 0.05 or e1 == e0:
            break
        f0, f1, e0 = f1, max(0.0, f1 - e1 * (f1 - f0) / (e1 - e0)), e1
        e1 = excess(f1)
    if abs(e1) > 1.0 or not (0.0 <= f1 <= params.injector.fuel_max_mg):
        raise ParameterError(
            f"no steady state at {speed_rpm:g} r/min against this load within fuel 0..{params.injector.fuel_max_mg:g} mg"
        )
    return f1, state


@lru_cache(maxsize=16)
def _tables(params: EngineParams) -> CycleTables:
    return CycleTables(params, 1.0)
