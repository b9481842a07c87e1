"""The six cylinders of :class:`plant.engine.CylinderEngine`: their pressures and their events.

Each cylinder holds the pressure trace of its present cycle over the crank-angle grid (a table
look-up, :mod:`plant.cycle`: motored from its inlet-valve closing, fired from an injection) and
the same times dV/dθ, which the crank integration sums into the compound torque of eq (2). The
events of a cycle — the inlet valve closing (the trapped air at the intake manifold's pressure),
an injection command becoming due at its start of injection, an injection window closing without
one (a missed firing) — are kept as grid indices, with the earliest of them (:attr:`next_event`)
so that a step that ends before it does not look at the cylinders at all.

A command (cylinder, start of injection, fuel) is accepted here (:meth:`Cylinders.command`) for
that cylinder's next combustion whose window is still open; the checks that need no engine state
are :func:`plant.injection.check_command`'s.
"""

from __future__ import annotations

import math

import numpy as np

from .cycle import CycleTables, fuel_efficiency, ignition_delay_deg
from .injection import CommandStatus, Counters, is_real
from .params import EngineParams
from .record import NormalStream

__all__ = ["Cylinders"]


class Cylinders:
    """The cylinders' pressure traces, events and injection commands (cylinder index c = number - 1;
    every angle a grid index of the crank).

    Parameters
    ----------
    params : EngineParams
        the engine.
    tables : CycleTables
        the crank-angle tables of its cycle (grid, motored and fired pressure shapes).
    i_now : int
        the crank's present grid index.
    p_im_pa : float
        the intake manifold's pressure at the start (every cylinder's trapped charge).
    fuel_mg : float
        the fuel of the combustions already under way at the start (those past their start of
        injection), at ``speed_rpm``; 0: none.
    speed_rpm : float
        the initial speed (their ignition delay and efficiency).
    air_per_pa : float
        trapped air per pascal of intake pressure, kg/Pa (:meth:`plant.gaspath.GasPath.trapped_air_kg`).
    comb_noise : NormalStream or None
        the cycle-to-cycle variation's stream (None: no variation).
    """

    def __init__(self, params: EngineParams, tables: CycleTables, *, i_now: int, p_im_pa: float, fuel_mg: float,
                 speed_rpm: float, air_per_pa: float, comb_noise: NormalStream | None):
        p, t = params, tables
        self.params, self.tables = p, t
        self.n = p.geometry.cylinders
        self.n_grid, self.res = t.n, t.res_deg
        self.steps_per_firing = int(round(120.0 / self.res))
        self.tdc_off = [0] * self.n
        for pos, cyl in enumerate(p.geometry.firing_order):
            self.tdc_off[cyl - 1] = pos * self.steps_per_firing
        self.firing_order = list(p.geometry.firing_order)
        self.ivc_off = int(round(p.valves.ivc_deg / self.res))
        self._tdc_to_ivc = self.n_grid - self.ivc_off  # grid steps from IVC to the next TDC
        self.soi_max_steps = p.injector.soi_max_deg / self.res
        # per cylinder and psi: pressure of the closed cycle and the p(EVO) share of blowdown
        # (zero elsewhere: the open stages are weights of p_im and p_em), and the same times dV
        self.trace = np.zeros((self.n, t.n))
        self.trace_dv = np.zeros((self.n, t.n))
        self._p_ivc = [0.0] * self.n  # (a list: read back at every combustion, a float)
        self._views: list[tuple | None] = [None] * self.n  # _row_views
        self._motored_closed = t.motored_unit[: t.psi_evo]
        self._motored_evo = float(t.motored_unit[t.psi_evo])
        self._dv_bd = t.dvolume[: t.psi_bd_end]
        self.next_ivc = [0] * self.n
        self.target_tdc = [0] * self.n
        self.latched_tdc: list[int | None] = [None] * self.n
        self.pending: list[tuple[int, float, float] | None] = [None] * self.n
        self.recent_fuel_mg = [float(fuel_mg)] * self.n
        self.recent_burned_mg = [float(fuel_mg)] * self.n  # the part that found air to burn
        self.last_lambda = math.inf
        self.last_fuel_mg = float(fuel_mg)
        self.counters = Counters()
        self._air_per_pa = air_per_pa
        self._afr = p.combustion.afr_stoich
        self._q_lhv = p.combustion.q_lhv_j_per_kg
        self._comb_noise = comb_noise
        self._cycle_cov = p.combustion.cycle_variation if comb_noise is not None else 0.0
        self._id_deg_per_rpm = ignition_delay_deg(p, 1.0)
        self._start(i_now, p_im_pa, fuel_mg, speed_rpm)
        self.update_next_event()
        if fuel_mg > 0.0:
            self.last_lambda = air_per_pa * p_im_pa / (fuel_mg * 1e-6 * self._afr)

    def _start(self, i: int, p_im: float, fuel_mg: float, speed_rpm: float) -> None:
        """Every cylinder at crank index ``i``: its last IVC behind it, its charge trapped, a combustion
        of ``fuel_mg`` where this cycle's injection (at the nominal SOI) is already past."""
        n = self.n_grid
        soi_nom = self.params.injector.soi_nominal_deg / self.res
        for c in range(self.n):
            ivc_res = (self.tdc_off[c] + self.ivc_off) % n
            last_ivc = i - ((i - ivc_res) % n)
            self.next_ivc[c] = last_ivc + n
            self._fill_motored(c, p_im)
            tdc = last_ivc + self._tdc_to_ivc
            if tdc + soi_nom <= i:  # this cycle's injection happened, at the nominal SOI
                if fuel_mg > 0.0:
                    self._fill_fired(c, self.params.injector.soi_nominal_deg, fuel_mg, speed_rpm, vary=False)
                self.latched_tdc[c] = tdc
            self.target_tdc[c] = tdc if tdc + self.soi_max_steps > i else tdc + n

    # ------------------------------------------------------------------- the traces --
    def __getstate__(self) -> dict:
        """Copies and pickles: the row views are made again on the copy's own traces (a copied view
        would be an array of its own, written to in vain)."""
        return {**self.__dict__, "_views": [None] * self.n}

    def _row_views(self, c: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Cylinder c's closed-cycle part, blowdown part and both of its trace, and the same part of
        its p dV/dtheta (views, made once)."""
        views = self._views[c]
        if views is None:
            t = self.tables
            k, kb = t.psi_evo, t.psi_bd_end
            row = self.trace[c]
            views = self._views[c] = (row[:k], row[k:kb], row[:kb], self.trace_dv[c, :kb])
        return views

    def _set_row(self, c: int, p_evo: float) -> None:
        """Cylinder c's blowdown from ``p_evo`` after its closed-cycle pressure (psi < psi_evo,
        written in place by the caller), and its p dV/dtheta over both."""
        _, blowdown, both, dv_row = self._row_views(c)
        np.multiply(self.tables.blowdown_weight, p_evo, out=blowdown)
        np.multiply(both, self._dv_bd, out=dv_row)

    def _fill_motored(self, c: int, p_ivc: float) -> None:
        self._p_ivc[c] = float(p_ivc)
        np.multiply(self._motored_closed, p_ivc, out=self._row_views(c)[0])  # p_ivc * m[:k]
        self._set_row(c, p_ivc * self._motored_evo)

    def _fill_fired(self, c: int, soi_deg: float, fuel_mg: float, speed_rpm: float, *, vary: bool) -> float:
        """Combustion of ``fuel_mg`` in cylinder c from ``soi_deg``; returns lambda."""
        if fuel_mg <= 0.0:
            return math.inf
        p_ivc = self._p_ivc[c]
        m_f = fuel_mg * 1e-6
        if m_f * self._afr <= 0.0:  # a denormal command: no fuel to speak of
            return math.inf
        lam = self._air_per_pa * p_ivc / (m_f * self._afr)
        q = fuel_efficiency(self.params, speed_rpm, lam) * m_f * self._q_lhv
        if vary and self._cycle_cov > 0.0:
            q *= max(0.0, 1.0 + self._cycle_cov * self._comb_noise.one())
        soc = soi_deg + self._id_deg_per_rpm * speed_rpm
        r_unit, h_unit = self.tables.fired_unit(self.tables.soc_key(soc))
        k = self.tables.psi_evo
        closed = self._row_views(c)[0]
        np.multiply(r_unit[:k], p_ivc, out=closed)  # closed = r_unit[:k] * p_ivc
        closed += q * h_unit[:k]
        self._set_row(c, p_ivc * float(r_unit[k]) + q * float(h_unit[k]))
        return lam

    # --------------------------------------------------------------------- events --
    def update_next_event(self) -> None:
        """The earliest grid index at which :meth:`events` has something to do (an IVC, a pending
        injection, an injection window closing): a step ending before it skips the cylinders."""
        nxt = min(min(self.next_ivc), min(self.target_tdc) + self.soi_max_steps)
        for pend in self.pending:
            if pend is not None:
                at = pend[0] + pend[1] / self.res
                if at < nxt:
                    nxt = at
        self.next_event = nxt

    def events(self, i1: int, speed_rpm: float, p_im_pa: float) -> None:
        """IVC, injection and deadline events with grid index in (i, i1], at ``speed_rpm`` (the
        step's start speed) and intake pressure ``p_im_pa``.

        ``last_fuel_mg`` and ``last_lambda`` follow the latest of these events in crank angle.
        """
        n = self.n_grid
        latest = -math.inf
        # the lists read for every cylinder, looked up once (they are never rebound)
        next_ivc, pending, target_tdc, latched_tdc = self.next_ivc, self.pending, self.target_tdc, self.latched_tdc
        res, soi_max_steps = self.res, self.soi_max_steps
        for c in range(self.n):
            if next_ivc[c] <= i1:
                self._fill_motored(c, p_im_pa)
                next_ivc[c] += n
            pend = pending[c]
            if pend is not None and pend[0] + pend[1] / res <= i1:
                tdc, soi, mass = pend
                pending[c] = None
                latched_tdc[c] = tdc
                self.recent_fuel_mg[c] = mass
                lam = math.inf
                if mass > 0.0:
                    lam = self._fill_fired(c, soi, mass, speed_rpm, vary=True)
                    self.counters.fired += 1
                self.recent_burned_mg[c] = mass * min(1.0, lam)
                at = tdc + soi / res
                if at >= latest:
                    latest, self.last_fuel_mg = at, mass
                    if mass > 0.0:
                        self.last_lambda = lam
            tdc = target_tdc[c]
            at = tdc + soi_max_steps
            if at <= i1:
                if latched_tdc[c] != tdc:
                    self.counters.missed += 1
                    self.recent_fuel_mg[c] = 0.0
                    self.recent_burned_mg[c] = 0.0
                    if at >= latest:
                        latest, self.last_fuel_mg = at, 0.0
                target_tdc[c] = tdc + n
        self.update_next_event()

    # ------------------------------------------------------------------- commands --
    def tdc_index(self, c: int) -> int:
        """The grid index of the firing TDC that cylinder c's next command would target."""
        tdc = self.target_tdc[c]
        if self.latched_tdc[c] == tdc:
            tdc += self.n_grid  # this cycle has had its injection: the command is for the next
        return tdc

    def command(self, c: int, i_now: int, soi_deg: float, mass_mg: float, tdc_deg: float | None) -> CommandStatus:
        """Cylinder c's next injection (a command that passed :func:`plant.injection.check_command`)
        at crank index ``i_now``: accepted, replacing a pending one, late, or for the wrong cycle
        (``tdc_deg`` given and not the TDC of :meth:`tdc_index`)."""
        tdc = self.tdc_index(c)
        if tdc_deg is not None and not (is_real(tdc_deg) and abs(tdc_deg / self.res - tdc) < 0.5):
            return self.counters.reject(CommandStatus.WRONG_CYCLE)
        if tdc + soi_deg / self.res <= i_now:
            self.counters.late += 1
            return CommandStatus.LATE
        status = CommandStatus.ACCEPTED
        if self.pending[c] is not None:
            status = CommandStatus.REPLACED
            self.counters.replaced += 1
        self.counters.accepted += 1
        self.pending[c] = pend = (tdc, float(soi_deg), mass_mg)
        at = pend[0] + pend[1] / self.res
        if at < self.next_event:
            self.next_event = at
        return status
