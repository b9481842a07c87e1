"""The cylinder-by-cylinder mean-value engine model (paper §II-A), crank-angle resolved.

The crankshaft is simulated in the angle domain. Inside one step (at most 120° of crank) the
manifold pressures are held, so every cylinder's pressure over the step is a table look-up
(:mod:`plant.cycle`); the compound torque follows from eq (2); the speed follows from the
kinetic-energy balance ``d(J ω²/2)/dθ = M_ip − M_f − M_load (+ M_starter)`` integrated over the
grid as a cumulative sum (one predictor and one corrector pass for the speed-dependent
friction and propeller torque); time follows from ``dt = dθ/ω``. The gas path
(:mod:`plant.gaspath`) then advances by the step's duration. Nothing loops per crank degree.

Injection: a command (cylinder, start of injection, fuel) applies to that cylinder's next
combustion if it is present before the crank reaches its start-of-injection angle; a cylinder
whose injection window closes (``injector.soi_max_deg``) without a command gets no fuel that
cycle and ``counters.missed`` says so. Out-of-range commands are rejected and counted, never
clamped (the rules: :mod:`plant.injection`).

Beside this module: :mod:`plant.crankview` (a step's crank-angle geometry, cached, and the
sensor view: crank-wheel and cam edges in time, tooth jitter, the measured step) and
:mod:`plant.record` (the per-step :class:`FiringRecord` and the crank-angle log behind
:meth:`CylinderEngine.trace`).
"""

from __future__ import annotations

import math

import numpy as np

from .crankview import MAX_CACHED_SEGMENTS, Segment, SegmentCache, SensorView
from .cycle import CycleTables, fuel_efficiency, ignition_delay_deg, shared_tables
from .gaspath import GasPath, GasState
from .injection import CommandStatus, Counters, check_command, is_real
from .loads import LoadProfile, ShaftTorques, constant_load
from .params import EngineParams, ParameterError, load_engine_params
from .record import RPM_PER_RAD_S, FiringRecord, NormalStream, Recorder, steps_view
from .sensors import CrankWheel

__all__ = ["CommandStatus", "Counters", "CylinderEngine", "FiringRecord", "MAX_CACHED_SEGMENTS", "RPM_PER_RAD_S",
           "STALL_RPM", "STALL_TICK_S", "Segment", "steps_view"]

STALL_RPM = 5.0
STALL_TICK_S = 0.1


class CylinderEngine:
    """Cylinder-by-cylinder engine with an open-loop stepping API.

    Parameters
    ----------
    params : EngineParams, optional
        defaults to the packaged ``engine.toml``.
    seed : int
        seed of the measurement noise and the cycle-to-cycle variation.
    resolution_deg : float
        crank-angle grid (default 1°).
    speed_rpm : float, optional
        initial speed (default rated). The gas path starts at its equilibrium for
        ``speed_rpm`` and ``fuel_mg``, and the cylinders already past their start of injection
        hold a combustion of ``fuel_mg``.
    fuel_mg : float
        fuel per injection of that initial equilibrium (default 0).
    load : callable, optional
        ``load(t_s) -> LoadState``, sampled at the start of every step (default: propeller
        engaged, factor 1).
    angle_deg : float
        initial crank angle, degrees after TDC of cylinder 1 (default 660: 60° before the
        TDC of the first cylinder in the firing order, a fixed control phase).
    starter : bool
        start with the starter engaged (it disengages above ``starter.cutout_rpm``).
    noise : bool
        tooth jitter, speed noise and cycle-to-cycle variation on (default) or off.
    record : bool
        keep the crank-angle-resolved trace (:meth:`trace`).
    alternator : bool
        generator-set operation: the alternator's rotor is on the shaft instead of gearbox,
        shaft line and propeller (inertia :attr:`EngineParams.genset_inertia_kg_m2`), and a
        load's ``electrical_w`` asks it for P / (eta omega) at the present speed. Default off:
        propulsion, inertia :attr:`EngineParams.total_inertia_kg_m2`.
    """

    def __init__(
        self,
        params: EngineParams | None = None,
        *,
        seed: int = 0,
        resolution_deg: float = 1.0,
        speed_rpm: float | None = None,
        fuel_mg: float = 0.0,
        load: LoadProfile | None = None,
        angle_deg: float = 660.0,
        starter: bool = False,
        noise: bool = True,
        record: bool = True,
        alternator: bool = False,
    ):
        self.params = params if params is not None else load_engine_params()
        p = self.params
        try:
            self.tables = shared_tables(p, resolution_deg)
        except TypeError:  # parameters that do not hash (built by hand with lists): tables of its own
            self.tables = CycleTables(p, resolution_deg)
        self.gas = GasPath(p)
        self.shaft = ShaftTorques(p)
        self.wheel = CrankWheel(p.sensors)
        self.load = load if load is not None else constant_load()
        # independent streams: the measurement noise never changes the combustion (and the
        # combustion scatter does not depend on how the crank is stepped)
        meas_seed, comb_seed = np.random.SeedSequence(seed).spawn(2)
        self._meas_noise = NormalStream(np.random.default_rng(meas_seed))
        self._comb_noise = NormalStream(np.random.default_rng(comb_seed))
        self.noise = bool(noise)
        self.record = bool(record)
        speed_rpm = p.rated.speed_rpm if speed_rpm is None else float(speed_rpm)
        if not (STALL_RPM < speed_rpm <= 2.0 * p.rated.speed_rpm):
            raise ParameterError(
                f"initial speed_rpm = {speed_rpm!r} out of range; allowed ({STALL_RPM:g}, {2 * p.rated.speed_rpm:g}]"
            )
        if not (0.0 <= fuel_mg <= p.injector.fuel_max_mg):
            raise ParameterError(
                f"initial fuel_mg = {fuel_mg!r} out of range; allowed [0, {p.injector.fuel_max_mg:g}]"
            )
        t = self.tables
        self.n_grid = t.n
        self.res = t.res_deg
        self.steps_per_firing = int(round(120.0 / self.res))
        i0 = angle_deg / self.res
        if abs(i0 - round(i0)) > 1e-9:
            raise ParameterError(f"angle_deg = {angle_deg!r} is not on the {self.res:g} deg grid")
        self._i = int(round(i0))
        self.time_s = 0.0
        self.alternator = bool(alternator)
        self.j_total = p.shaft_inertia_kg_m2(alternator=self.alternator)
        self._e_per_rpm2 = 0.5 * self.j_total / RPM_PER_RAD_S**2
        self._energy = self._e_per_rpm2 * speed_rpm**2
        self.starter_engaged = bool(starter)
        self.stalled = False
        self.counters = Counters()

        # cylinder bookkeeping, cylinder index c = number - 1; all angles as grid indices
        order = p.geometry.firing_order
        self.n_cyl = p.geometry.cylinders
        self._tdc_off = [0] * self.n_cyl
        for pos, cyl in enumerate(order):
            self._tdc_off[cyl - 1] = pos * self.steps_per_firing
        self._firing_order = list(order)
        self._ivc_off = int(round(p.valves.ivc_deg / self.res))
        self._tdc_to_ivc = self.n_grid - self._ivc_off  # grid steps from IVC to the next TDC
        self._soi_max_steps = p.injector.soi_max_deg / self.res
        # per cylinder and psi: pressure of the closed cycle and the p(EVO) share of blowdown
        # (zero elsewhere: the open stages are weights of p_im and p_em), and the same times dV
        self._trace = np.zeros((self.n_cyl, t.n))
        self._trace_dv = np.zeros((self.n_cyl, t.n))
        self._p_ivc = np.zeros(self.n_cyl)
        self._views: list[tuple | None] = [None] * self.n_cyl  # _row_views
        self._motored_closed = t.motored_unit[: t.psi_evo]
        self._motored_evo = float(t.motored_unit[t.psi_evo])
        self._dv_bd = t.dvolume[: t.psi_bd_end]
        self._next_ivc = [0] * self.n_cyl
        self._target_tdc = [0] * self.n_cyl
        self._latched_tdc = [None] * self.n_cyl
        self._pending: list[tuple[int, float, float] | None] = [None] * self.n_cyl
        self._recent_fuel_mg = [float(fuel_mg)] * self.n_cyl
        self._recent_burned_mg = [float(fuel_mg)] * self.n_cyl  # the part that found air to burn
        self.last_lambda = math.inf
        self.last_fuel_mg = float(fuel_mg)

        fuel_flow = fuel_mg * 1e-6 * self.n_cyl * speed_rpm / 120.0
        self.gas_state: GasState = self.gas.steady_state(speed_rpm, fuel_flow)
        self._half_res_rad = 0.5 * t.res_rad
        self._e_stall = self._e_per_rpm2 * STALL_RPM**2
        self._k_e = 1.0 / self._e_per_rpm2
        self._rpm_s_per_step = 60.0 * self.res / 360.0
        self._sensors = SensorView(self._meas_noise if self.noise else None, p.sensors.tooth_jitter_us * 1e-6,
                                   p.sensors.speed_noise_rpm, self._rpm_s_per_step)
        self._air_per_pa = self.gas.trapped_air_kg(1.0)
        self._afr = p.combustion.afr_stoich

        self._q_lhv = p.combustion.q_lhv_j_per_kg
        self._cycle_cov = p.combustion.cycle_variation if self.noise else 0.0
        self._id_deg_per_rpm = ignition_delay_deg(p, 1.0)
        self._segments = SegmentCache(t, self.wheel, self.gas.p0, self._tdc_off, self._ivc_off)
        self._rec = Recorder(self.n_cyl)
        self._init_cylinders(fuel_mg, speed_rpm)
        self._update_next_event()
        if fuel_mg > 0.0:
            self.last_lambda = self._air_per_pa * self.gas_state.p_im_pa / (fuel_mg * 1e-6 * self._afr)

    # ------------------------------------------------------------------ set-up helpers --
    def _init_cylinders(self, fuel_mg: float, speed_rpm: float) -> None:
        n, i = self.n_grid, self._i
        p_im = self.gas_state.p_im_pa
        soi_nom = self.params.injector.soi_nominal_deg / self.res
        for c in range(self.n_cyl):
            ivc_res = (self._tdc_off[c] + self._ivc_off) % n
            last_ivc = i - ((i - ivc_res) % n)
            self._next_ivc[c] = last_ivc + n
            self._fill_motored(c, p_im)
            tdc = last_ivc + self._tdc_to_ivc
            if tdc + soi_nom <= i:  # this cycle's injection happened, at the nominal SOI
                if fuel_mg > 0.0:
                    self._fill_fired(c, self.params.injector.soi_nominal_deg, fuel_mg, speed_rpm, vary=False)
                self._latched_tdc[c] = tdc
            self._target_tdc[c] = tdc if tdc + self._soi_max_steps > i else tdc + n

    def _update_next_event(self) -> None:
        """The earliest grid index at which :meth:`_events` has something to do (an IVC, a pending
        injection, an injection window closing): a step ending before it skips the cylinders."""
        nxt = min(min(self._next_ivc), min(self._target_tdc) + self._soi_max_steps)
        for pend in self._pending:
            if pend is not None:
                at = pend[0] + pend[1] / self.res
                if at < nxt:
                    nxt = at
        self._next_event = nxt

    def _row_views(self, c: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Cylinder c's closed-cycle part, blowdown part and both of its trace, and the same part of
        its p dV/dtheta (views, made once)."""
        views = self._views[c]
        if views is None:
            t = self.tables
            k, kb = t.psi_evo, t.psi_bd_end
            row = self._trace[c]
            views = self._views[c] = (row[:k], row[k:kb], row[:kb], self._trace_dv[c, :kb])
        return views

    def _set_row(self, c: int, p_evo: float) -> None:
        """Cylinder c's blowdown from ``p_evo`` after its closed-cycle pressure (psi < psi_evo,
        written in place by the caller), and its p dV/dtheta over both."""
        t = self.tables
        _, blowdown, both, dv_row = self._row_views(c)
        np.multiply(t.blowdown_weight, p_evo, out=blowdown)
        np.multiply(both, self._dv_bd, out=dv_row)

    def _fill_motored(self, c: int, p_ivc: float) -> None:
        self._p_ivc[c] = p_ivc
        np.multiply(self._motored_closed, p_ivc, out=self._row_views(c)[0])  # p_ivc * m[:k]
        self._set_row(c, p_ivc * self._motored_evo)

    def _fill_fired(self, c: int, soi_deg: float, fuel_mg: float, speed_rpm: float, *, vary: bool) -> float:
        """Combustion of ``fuel_mg`` in cylinder c from ``soi_deg``; returns lambda."""
        if fuel_mg <= 0.0:
            return math.inf
        p_ivc = float(self._p_ivc[c])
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

    # ---------------------------------------------------------------------- properties --
    @property
    def angle_deg(self) -> float:
        """Cumulative crank angle, degrees after TDC of cylinder 1."""
        return self._i * self.res

    @property
    def speed_rpm(self) -> float:
        return math.sqrt(self._energy / self._e_per_rpm2) if self._energy > 0 else 0.0

    @property
    def next_cylinder(self) -> int:
        """The cylinder whose firing TDC is the next one ahead of the crank."""
        pos = (self._i // self.steps_per_firing + 1) % self.n_cyl
        return self._firing_order[pos]

    def tdc_deg(self, cylinder: int) -> float:
        """Cumulative crank angle of the TDC that ``cylinder``'s next command would target."""
        c = cylinder - 1
        tdc = self._target_tdc[c]
        if self._latched_tdc[c] == tdc:
            tdc += self.n_grid
        return tdc * self.res

    # ------------------------------------------------------------------------ commands --
    def inject(
        self, cylinder: int, soi_deg: float, *, fuel_mg: float | None = None, pulse_us: float | None = None,
        tdc_deg: float | None = None,
    ) -> CommandStatus:
        """Command the next injection of ``cylinder``: start of injection (deg after its firing
        TDC) and either a fuel mass (mg) or an injector pulse width (µs).

        Without ``tdc_deg`` the command is for that cylinder's next combustion whose injection
        window is still open. With ``tdc_deg`` (the cumulative crank angle of the firing TDC it
        is meant for, as :meth:`tdc_deg` gives it) a command for any other cycle is refused as
        ``WRONG_CYCLE``, so a command delayed past its window never fuels the cycle after.

        Never raises for bad values: the command is rejected, counted in ``counters`` and the
        status says why.
        """
        status, mass = check_command(self.params.injector, self.n_cyl, cylinder, soi_deg, fuel_mg, pulse_us)
        if status is not None:
            return self.counters.reject(status)
        c = int(cylinder) - 1
        tdc = self._target_tdc[c]
        if self._latched_tdc[c] == tdc:
            tdc += self.n_grid  # this cycle has had its injection: the command is for the next
        if tdc_deg is not None and not (is_real(tdc_deg) and abs(tdc_deg / self.res - tdc) < 0.5):
            return self.counters.reject(CommandStatus.WRONG_CYCLE)
        if tdc + soi_deg / self.res <= self._i:
            self.counters.late += 1
            return CommandStatus.LATE
        status = CommandStatus.ACCEPTED
        if self._pending[c] is not None:
            status = CommandStatus.REPLACED
            self.counters.replaced += 1
        self.counters.accepted += 1
        self._pending[c] = pend = (tdc, float(soi_deg), mass)
        at = pend[0] + pend[1] / self.res
        if at < self._next_event:
            self._next_event = at
        return status

    # ------------------------------------------------------------------------ stepping --
    def step_firing(self) -> FiringRecord:
        """Advance one firing interval (120° of crank)."""
        return self.advance(120.0)

    def advance(self, angle_deg: float) -> FiringRecord:
        """Advance the crank by ``angle_deg`` (a multiple of the resolution, at most 120°)."""
        steps = angle_deg / self.res
        if not (0 < steps <= self.steps_per_firing) or abs(steps - round(steps)) > 1e-9:
            raise ValueError(
                f"advance({angle_deg!r}): need a multiple of {self.res:g} deg in (0, 120]"
            )
        if self.stalled:
            return self._stalled_record()
        return self._run_segment(int(round(steps)))

    def _events(self, i1: int, speed_rpm: float) -> None:
        """IVC, injection and deadline events with grid index in (i, i1].

        ``last_fuel_mg`` and ``last_lambda`` follow the latest of these events in crank angle.
        """
        n = self.n_grid
        p_im = self.gas_state.p_im_pa
        latest = -math.inf
        for c in range(self.n_cyl):
            if self._next_ivc[c] <= i1:
                self._fill_motored(c, p_im)
                self._next_ivc[c] += n
            pend = self._pending[c]
            if pend is not None and pend[0] + pend[1] / self.res <= i1:
                tdc, soi, mass = pend
                self._pending[c] = None
                self._latched_tdc[c] = tdc
                self._recent_fuel_mg[c] = mass
                lam = math.inf
                if mass > 0.0:
                    lam = self._fill_fired(c, soi, mass, speed_rpm, vary=True)
                    self.counters.fired += 1
                self._recent_burned_mg[c] = mass * min(1.0, lam)
                at = tdc + soi / self.res
                if at >= latest:
                    latest, self.last_fuel_mg = at, mass
                    if mass > 0.0:
                        self.last_lambda = lam
            tdc = self._target_tdc[c]
            at = tdc + self._soi_max_steps
            if at <= i1:
                if self._latched_tdc[c] != tdc:
                    self.counters.missed += 1
                    self._recent_fuel_mg[c] = 0.0
                    self._recent_burned_mg[c] = 0.0
                    if at >= latest:
                        latest, self.last_fuel_mg = at, 0.0
                self._target_tdc[c] = tdc + n
        self._update_next_event()

    def _run_segment(self, length: int) -> FiringRecord:
        # The hot path of the model (one call per step, a few per firing): the arrays are short
        # (a step has at most 121 grid points), so the time goes to the number of numpy calls and
        # Python operations, not to arithmetic. Every array operation below is the same, in the
        # same order, as the plain form it replaces (written in the comments): the results are
        # bit for bit the same (tests/plant/test_hotpath.py).
        i0 = self._i
        i1 = i0 + length
        e0 = self._energy
        n0 = math.sqrt(e0 / self._e_per_rpm2)
        if i1 >= self._next_event:  # nothing happens before it: no cylinder to look at
            self._events(i1, n0)
        seg = self._segments.get(i0, length)
        gs = self.gas_state
        p_im, p_em = gs.p_im_pa, gs.p_em_pa
        # the load at the start of the step, and the losses at the start speed (the predictor's)
        t_start = self.time_s
        load = self.load(t_start)
        sh = self.shaft
        k_prop = sh.k_prop * load.factor if load.engaged else 0.0
        a2, a1, a0 = sh.f2 + k_prop, sh.f1, sh.f0 + load.extra_nm
        k_el = self._electrical_k(load) if load.electrical_w else 0.0  # the alternator's torque is k_el / speed
        half = self._half_res_rad
        starter = self.starter_engaged
        k_e = self._k_e
        e_stall = self._e_stall
        loss = (a2 * n0 + a1) * n0 + a0 - (sh.starter(n0) if starter else 0.0)
        if k_el:
            loss += k_el / n0
        if length <= SHORT_STEPS and not self.record and self.n_cyl == 6:  # (the sum below is written for six)
            short = self._integrate_short(seg, p_im, p_em, e0, loss, a2, a1, a0, k_el, t_start)
            if short is None:
                return self._stall()
            times, t_end, n_end, e_end = short
            return self._finish(i1, seg, length, times, t_start, t_end, n_end, e_end, k_prop, load, k_el, starter)
        # compound torque of eq (2) over the step, sum over cylinders of (p - p_amb) dV/dtheta
        # m_ip = trace_dv.take(flat).sum(axis=0); m_ip += p_im g_im; m_ip += p_em g_em; m_ip -= dv_sum_p0
        stack = seg.stack
        n_cyl = self.n_cyl
        self._trace_dv.take(seg.flat, out=stack[:n_cyl], mode="clip")  # every index is in range
        _mul(seg.g_im, p_im, out=stack[n_cyl])
        _mul(seg.g_em, p_em, out=stack[n_cyl + 1])
        m_ip = _add_reduce(stack, 0)
        # speed from the kinetic-energy balance in the angle domain: predictor with the losses
        # at the start speed, corrector with the losses along the predicted speed
        energy = np.empty(length + 1)
        energy[0] = e0
        e1 = energy[1:]
        net = m_ip - loss
        # energy[1:] = _acc(net[1:] + net[:-1]) * half + e0
        _add(net[1:], net[:-1], out=e1)
        _acc(e1, out=e1)
        e1 *= half
        e1 += e0
        if _min_reduce(energy) > e_stall:
            speed = np.sqrt(energy * k_e)
            net = m_ip - a0
            net -= (a2 * speed + a1) * speed
            if starter:
                net += sh.starter(speed)
            if k_el:
                net -= k_el / speed
            _add(net[1:], net[:-1], out=e1)
            _acc(e1, out=e1)
            e1 *= half
            e1 += e0
        if not _min_reduce(energy) > e_stall:
            return self._stall()
        speed = np.sqrt(energy * k_e)
        inv_w = RPM_PER_RAD_S / speed
        times = np.empty(length + 1)
        times[0] = t_start
        t1 = times[1:]
        # times[1:] = _acc(inv_w[1:] + inv_w[:-1]) * half + t_start
        _add(inv_w[1:], inv_w[:-1], out=t1)
        _acc(t1, out=t1)
        t1 *= half
        t1 += t_start
        return self._finish(i1, seg, length, times, t_start, times.item(length), speed.item(length),
                            energy.item(length), k_prop, load, k_el, starter,
                            (i0, speed, m_ip, p_im, p_em) if self.record else None)

    def _integrate_short(self, seg: Segment, p_im: float, p_em: float, e0: float, loss: float, a2: float,
                         a1: float, a0: float, k_el: float, t_start: float):
        """:meth:`_run_segment`'s integration for a step of a few grid points (one tooth: 7), where
        numpy's cost per call outweighs the arithmetic: the same operations in the same order on
        Python floats (IEEE double, correctly rounded as numpy's), element by element; the sum
        over cylinders in numpy's order for a reduction over the first axis (cylinder 1 first).
        Returns (times as an array, t_end, n_end, energy at the end), or None: the engine stalls."""
        g_im, g_em, dv0 = seg.lists()
        m_ip = [(((((c0 + c1) + c2) + c3) + c4) + c5 + p_im * gi) + p_em * ge - d
                for c0, c1, c2, c3, c4, c5, gi, ge, d in zip(*self._trace_dv.take(seg.flat).tolist(), g_im, g_em, dv0)]
        half = self._half_res_rad
        e_stall = self._e_stall
        energy = _cumulate([x - loss for x in m_ip], half, e0)
        if all(e > e_stall for e in energy):  # _min_reduce(energy) > e_stall (a NaN fails both)
            k_e = self._k_e
            speed = [sqrt(e * k_e) for e in energy]
            net = [(x - a0) - (a2 * v + a1) * v for x, v in zip(m_ip, speed)]
            if self.starter_engaged:  # ShaftTorques.starter, element by element
                st, free = self.shaft.starter_torque, self.shaft.starter_free
                net = [x + st * max(0.0, 1.0 - v / free) for x, v in zip(net, speed)]
            if k_el:
                net = [x - k_el / v for x, v in zip(net, speed)]
            energy = _cumulate(net, half, e0)
        if not all(e > e_stall for e in energy):
            return None
        k_e = self._k_e
        speed = [sqrt(e * k_e) for e in energy]
        times = _cumulate([RPM_PER_RAD_S / v for v in speed], half, t_start)
        return np.array(times), times[-1], speed[-1], energy[-1]

    def _finish(self, i1: int, seg: Segment, length: int, times: np.ndarray, t_start: float, t_end: float,
                n_end: float, e_end: float, k_prop: float, load, k_el: float, starter: bool,
                rec: tuple | None = None) -> FiringRecord:
        """The end of a step: the sensor view, the crank-angle log (``rec``: the step's start index,
        speed, torque and manifold pressures; None: no log), the state committed, the gas path over
        the step."""
        h = t_end - t_start
        mean_speed = self._rpm_s_per_step * length / h
        tooth_t, cam_t, measured_h, measured_speed = self._sensors.observe(seg, length, times, h)
        gs = self.gas_state
        if rec is not None:
            i0, speed, m_ip, p_im, p_em = rec
            self._rec.add(self, seg, length, times, speed, m_ip, self.shaft.starter(speed[:-1]) if starter else None,
                          (i0, k_prop, load.extra_nm, p_im, p_em, self.last_lambda,
                           self.gas.turbo_speed_rpm(gs.e_tc_j), self.last_fuel_mg, k_el), tooth_t, cam_t)
        # commit the state and advance the gas path over the step
        self._i = i1
        self.time_s = t_end
        self._energy = e_end
        per_mg = 1e-6 * mean_speed / 120.0  # kg/s per mg per cylinder per cycle
        self.gas_state = gs = self.gas.step(
            gs, h, mean_speed, sum(self._recent_fuel_mg) * per_mg, sum(self._recent_burned_mg) * per_mg
        )
        if starter and n_end > self.params.starter.cutout_rpm:
            self.starter_engaged = False
        return FiringRecord(
            t_end, i1 * self.res, n_end, h, measured_h, mean_speed, measured_speed, tooth_t, seg.tooth_id, cam_t,
            self.next_cylinder, gs.p_im_pa, gs.p_em_pa, self.last_lambda, self.gas.turbo_speed_rpm(gs.e_tc_j),
            k_prop * mean_speed * mean_speed + load.extra_nm + (k_el / mean_speed if k_el else 0.0),
        )

    def _electrical_k(self, load) -> float:
        """The alternator's torque times speed (N m r/min) for ``load``; 0 without an electrical load."""
        if not load.electrical_w:
            return 0.0
        if not self.alternator:
            raise ParameterError(
                f"an electrical load ({load.electrical_w:g} W) needs the alternator on the shaft "
                "(CylinderEngine(..., alternator=True); propulsion has none)"
            )
        return self.shaft.electrical_k(load)

    def _stall(self) -> FiringRecord:
        self.stalled = True
        self._energy = 0.0
        self.starter_engaged = False
        return self._stalled_record()

    def _stalled_record(self) -> FiringRecord:
        """A stalled crank does not turn: time goes on in ticks, the manifolds and the
        turbocharger run down, nothing else happens (:meth:`crank` restarts)."""
        self.time_s += STALL_TICK_S
        self.gas_state = self.gas.step(self.gas_state, STALL_TICK_S, 0.0, 0.0)
        empty = np.zeros(0)
        return FiringRecord(
            time_s=self.time_s, angle_deg=self.angle_deg, speed_rpm=0.0, h_s=math.inf, measured_h_s=math.inf,
            mean_speed_rpm=0.0, measured_speed_rpm=0.0, tooth_time_s=empty, tooth_id=np.zeros(0, np.int64),
            cam_time_s=empty, next_cylinder=self.next_cylinder, p_im_pa=self.gas_state.p_im_pa,
            p_em_pa=self.gas_state.p_em_pa, lambda_=self.last_lambda,
            turbo_rpm=self.gas.turbo_speed_rpm(self.gas_state.e_tc_j), load_nm=0.0, stalled=True,
        )

    def crank(self) -> None:
        """Engage the starter; a stalled engine is broken free at ``starter.initial_speed_rpm``."""
        if self.stalled:
            self.stalled = False
            self._energy = self._e_per_rpm2 * self.params.starter.initial_speed_rpm**2
        self.starter_engaged = True

    # -------------------------------------------------------------------------- output --
    def trace(self) -> dict[str, np.ndarray]:
        """The crank-angle-resolved record since creation (``record=True``).

        Keys: ``time_s, angle_deg, speed_rpm, pressure_pa`` (6 × n, row = cylinder number − 1),
        ``torque_ip_nm`` (compound torque, eq 2), ``friction_nm``, ``load_nm``, ``starter_nm``,
        ``net_torque_nm``, ``p_im_pa, p_em_pa, lambda, turbo_rpm, fuel_mg`` (held over each
        step), ``brake_power_w``; and the sensor view ``tooth_time_s, tooth_id, cam_time_s``
        (one entry per edge, not per grid point).
        """
        return self._rec.trace(self.shaft, self.res)


_acc = np.add.accumulate
_add = np.add
_mul = np.multiply
_add_reduce = np.add.reduce
_min_reduce = np.minimum.reduce
sqrt = math.sqrt
SHORT_STEPS = 12  # a step of at most this many grid points is integrated on Python floats (_integrate_short)


def _cumulate(net: list[float], half: float, start: float) -> list[float]:
    """``[start] + list(np.add.accumulate(net[1:] + net[:-1]) * half + start)`` on Python floats."""
    out = [start]
    acc = None
    prev = net[0]
    for x in net[1:]:
        y = x + prev
        acc = y if acc is None else acc + y
        out.append(acc * half + start)
        prev = x
    return out
