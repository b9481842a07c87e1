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

The engine is put together from its parts: :mod:`plant.cylinders` (the cylinders' pressure
traces, their events — inlet valve closing, injection, a window closing without one — and the
acceptance of injection commands), :mod:`plant.crank` (the crank's integration over a step: the
compound torque, the speed, the time), :mod:`plant.gaspath` (manifolds and turbocharger),
:mod:`plant.crankview` (a step's crank-angle geometry, cached, and the sensor view: crank-wheel
and cam edges in time, tooth jitter, the measured step) and :mod:`plant.record` (the per-step
:class:`FiringRecord` and the crank-angle log behind :meth:`CylinderEngine.trace`).
"""

from __future__ import annotations

import math

import numpy as np

from .crank import SHORT_STEPS, STALLED, Crank
from .crankview import MAX_CACHED_SEGMENTS, Segment, SegmentCache, SensorView
from .cycle import CycleTables, shared_tables
from .cylinders import Cylinders
from .gaspath import GasPath, GasState
from .injection import CommandStatus, Counters, check_command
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
        self.params = p = params if params is not None else load_engine_params()
        speed_rpm = _checked_start(p, speed_rpm, fuel_mg)
        try:
            self.tables = t = shared_tables(p, resolution_deg)
        except TypeError:  # parameters that do not hash (built by hand with lists): tables of its own
            self.tables = t = CycleTables(p, resolution_deg)
        self.gas = GasPath(p)
        self.shaft = ShaftTorques(p)
        self.wheel = CrankWheel(p.sensors)
        self.load = load if load is not None else constant_load()
        # independent streams: the measurement noise never changes the combustion (and the
        # combustion scatter does not depend on how the crank is stepped)
        meas_seed, comb_seed = np.random.SeedSequence(seed).spawn(2)
        meas_noise = NormalStream(np.random.default_rng(meas_seed))
        comb_noise = NormalStream(np.random.default_rng(comb_seed))
        self.noise, self.record = bool(noise), bool(record)
        self.n_grid, self.res = t.n, t.res_deg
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
        self.n_cyl = p.geometry.cylinders
        fuel_flow = fuel_mg * 1e-6 * self.n_cyl * speed_rpm / 120.0
        self.gas_state: GasState = self.gas.steady_state(speed_rpm, fuel_flow)
        self.cylinders = cyl = Cylinders(p, t, i_now=self._i, p_im_pa=self.gas_state.p_im_pa, fuel_mg=fuel_mg,
                                         speed_rpm=speed_rpm, air_per_pa=self.gas.trapped_air_kg(1.0),
                                         comb_noise=comb_noise if self.noise else None)
        self.counters: Counters = cyl.counters
        self._trace_dv = cyl.trace_dv  # the torque's source, read at every step (never rebound)
        self._crank = Crank(self.shaft, t.res_rad, self._e_per_rpm2, self._e_per_rpm2 * STALL_RPM**2)
        self._rpm_s_per_step = 60.0 * self.res / 360.0
        self._sensors = SensorView(meas_noise if self.noise else None, p.sensors.tooth_jitter_us * 1e-6,
                                   p.sensors.speed_noise_rpm, self._rpm_s_per_step)
        self._segments = SegmentCache(t, self.wheel, self.gas.p0, cyl.tdc_off, cyl.ivc_off)
        self._rec = Recorder(self.n_cyl)

    # ---------------------------------------------------------------------- properties --
    @property
    def angle_deg(self) -> float:
        """Cumulative crank angle, degrees after TDC of cylinder 1."""
        return self._i * self.res

    @property
    def speed_rpm(self) -> float:
        """The crank's instantaneous speed, r/min."""
        return math.sqrt(self._energy / self._e_per_rpm2) if self._energy > 0 else 0.0

    @property
    def last_lambda(self) -> float:
        """The air-fuel equivalence ratio of the latest injection (inf before the first fuelled one)."""
        return self.cylinders.last_lambda

    @property
    def last_fuel_mg(self) -> float:
        """The fuel of the latest injection event in crank angle (0 for a window closed without one)."""
        return self.cylinders.last_fuel_mg

    @property
    def next_cylinder(self) -> int:
        """The cylinder whose firing TDC is the next one ahead of the crank."""
        pos = (self._i // self.steps_per_firing + 1) % self.n_cyl
        return self.cylinders.firing_order[pos]

    def tdc_deg(self, cylinder: int) -> float:
        """Cumulative crank angle of the TDC that ``cylinder``'s next command would target.

        Parameters
        ----------
        cylinder : int
            the cylinder's number, 1 to 6.

        Returns
        -------
        float
            degrees after TDC of cylinder 1, cumulative.
        """
        return self.cylinders.tdc_index(cylinder - 1) * self.res

    # ------------------------------------------------------------------------ commands --
    def inject(
        self, cylinder: int, soi_deg: float, *, fuel_mg: float | None = None, pulse_us: float | None = None,
        tdc_deg: float | None = None,
    ) -> CommandStatus:
        """Command the next injection of ``cylinder``.

        Without ``tdc_deg`` the command is for that cylinder's next combustion whose injection
        window is still open. With ``tdc_deg`` (the cumulative crank angle of the firing TDC it
        is meant for, as :meth:`tdc_deg` gives it) a command for any other cycle is refused as
        ``WRONG_CYCLE``, so a command delayed past its window never fuels the cycle after.
        Never raises for bad values: the command is rejected, counted in ``counters`` and the
        status says why.

        Parameters
        ----------
        cylinder : int
            the cylinder's number, 1 to 6.
        soi_deg : float
            start of injection, deg after its firing TDC.
        fuel_mg, pulse_us : float, optional
            a fuel mass (mg) or an injector pulse width (µs): one of them.
        tdc_deg : float, optional
            the firing TDC the command is meant for (cumulative crank angle).

        Returns
        -------
        CommandStatus
            accepted, replaced, late, or the reason it was rejected.
        """
        status, mass = check_command(self.params.injector, self.n_cyl, cylinder, soi_deg, fuel_mg, pulse_us)
        if status is not None:
            return self.counters.reject(status)
        return self.cylinders.command(int(cylinder) - 1, self._i, soi_deg, mass, tdc_deg)

    # ------------------------------------------------------------------------ stepping --
    def step_firing(self) -> FiringRecord:
        """Advance one firing interval (120° of crank).

        Returns
        -------
        FiringRecord
            the step's record (sensor view, speed, manifolds).
        """
        return self.advance(120.0)

    def advance(self, angle_deg: float) -> FiringRecord:
        """Advance the crank by ``angle_deg``.

        Parameters
        ----------
        angle_deg : float
            a multiple of the resolution, at most 120°.

        Returns
        -------
        FiringRecord
            the step's record (a stalled engine's: time goes on in ticks).

        Raises
        ------
        ValueError
            an angle off the grid or outside (0, 120].
        """
        steps = angle_deg / self.res
        if not (0 < steps <= self.steps_per_firing) or abs(steps - round(steps)) > 1e-9:
            raise ValueError(
                f"advance({angle_deg!r}): need a multiple of {self.res:g} deg in (0, 120]"
            )
        if self.stalled:
            return self._stalled_record()
        return self._run_segment(int(round(steps)))

    def _run_segment(self, length: int) -> FiringRecord:
        """One step of ``length`` grid points: the cylinders' events, the crank's integration
        (:class:`plant.crank.Crank`), then :meth:`_finish`."""
        i0 = self._i
        i1 = i0 + length
        e0 = self._energy
        n0 = math.sqrt(e0 / self._e_per_rpm2)
        cyl = self.cylinders
        gs = self.gas_state
        p_im, p_em = gs.p_im_pa, gs.p_em_pa
        if i1 >= cyl.next_event:  # nothing happens before it: no cylinder to look at
            cyl.events(i1, n0, p_im)
        seg = self._segments.get(i0, length)
        # the load at the start of the step, and the losses at the start speed (the predictor's)
        t_start = self.time_s
        load = self.load(t_start)
        sh = self.shaft
        k_prop = sh.k_prop * load.factor if load.engaged else 0.0
        a2, a1, a0 = sh.f2 + k_prop, sh.f1, sh.f0 + load.extra_nm
        k_el = self._electrical_k(load) if load.electrical_w else 0.0  # the alternator's torque is k_el / speed
        starter = self.starter_engaged
        loss = (a2 * n0 + a1) * n0 + a0 - (sh.starter(n0) if starter else 0.0)
        if k_el:
            loss += k_el / n0
        out = self._crank.integrate_kernel(seg, self._trace_dv, self.n_cyl, length, p_im, p_em, e0, loss, a2, a1,
                                           a0, k_el, starter, t_start)
        if out is STALLED:
            return self._stall()
        if out is not None:  # None: no compiled kernel, or a value it leaves to the Python forms
            times, speed, energy, m_ip = out
            return self._finish(i1, seg, length, times, t_start, times.item(length), speed.item(length),
                                energy.item(length), k_prop, load, k_el, starter,
                                (i0, speed, m_ip, p_im, p_em) if self.record else None)
        if length <= SHORT_STEPS and not self.record and self.n_cyl == 6:  # (the short sum is written for six)
            short = self._crank.integrate_short(seg, self._trace_dv, p_im, p_em, e0, loss, a2, a1, a0, k_el,
                                                starter, t_start)
            if short is None:
                return self._stall()
            times, t_end, n_end, e_end = short
            return self._finish(i1, seg, length, times, t_start, t_end, n_end, e_end, k_prop, load, k_el, starter)
        out = self._crank.integrate(seg, self._trace_dv, self.n_cyl, length, p_im, p_em, e0, loss, a2, a1, a0, k_el,
                                    starter, t_start)
        if out is None:
            return self._stall()
        times, speed, energy, m_ip = out
        return self._finish(i1, seg, length, times, t_start, times.item(length), speed.item(length),
                            energy.item(length), k_prop, load, k_el, starter,
                            (i0, speed, m_ip, p_im, p_em) if self.record else None)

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
        cyl = self.cylinders
        if rec is not None:
            i0, speed, m_ip, p_im, p_em = rec
            self._rec.add(self, seg, length, times, speed, m_ip, self.shaft.starter(speed[:-1]) if starter else None,
                          (i0, k_prop, load.extra_nm, p_im, p_em, cyl.last_lambda,
                           self.gas.turbo_speed_rpm(gs.e_tc_j), cyl.last_fuel_mg, k_el), tooth_t, cam_t)
        # commit the state and advance the gas path over the step
        self._i = i1
        self.time_s = t_end
        self._energy = e_end
        per_mg = 1e-6 * mean_speed / 120.0  # kg/s per mg per cylinder per cycle
        self.gas_state = gs = self.gas.step(
            gs, h, mean_speed, sum(cyl.recent_fuel_mg) * per_mg, sum(cyl.recent_burned_mg) * per_mg
        )
        if starter and n_end > self.params.starter.cutout_rpm:
            self.starter_engaged = False
        return FiringRecord(
            t_end, i1 * self.res, n_end, h, measured_h, mean_speed, measured_speed, tooth_t, seg.tooth_id, cam_t,
            self.next_cylinder, gs.p_im_pa, gs.p_em_pa, cyl.last_lambda, self.gas.turbo_speed_rpm(gs.e_tc_j),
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

        Returns
        -------
        dict of str to numpy.ndarray
            ``time_s, angle_deg, speed_rpm, pressure_pa`` (6 × n, row = cylinder number − 1),
            ``torque_ip_nm`` (compound torque, eq 2), ``friction_nm``, ``load_nm``, ``starter_nm``,
            ``net_torque_nm``, ``p_im_pa, p_em_pa, lambda, turbo_rpm, fuel_mg`` (held over each
            step), ``brake_power_w``; and the sensor view ``tooth_time_s, tooth_id, cam_time_s``
            (one entry per edge, not per grid point).
        """
        return self._rec.trace(self.shaft, self.res)


def _checked_start(p: EngineParams, speed_rpm: float | None, fuel_mg: float) -> float:
    """The initial speed (rated when None), refused with the engine's limits when out of range."""
    speed_rpm = p.rated.speed_rpm if speed_rpm is None else float(speed_rpm)
    if not (STALL_RPM < speed_rpm <= 2.0 * p.rated.speed_rpm):
        raise ParameterError(
            f"initial speed_rpm = {speed_rpm!r} out of range; allowed ({STALL_RPM:g}, {2 * p.rated.speed_rpm:g}]"
        )
    if not (0.0 <= fuel_mg <= p.injector.fuel_max_mg):
        raise ParameterError(
            f"initial fuel_mg = {fuel_mg!r} out of range; allowed [0, {p.injector.fuel_max_mg:g}]"
        )
    return speed_rpm
