"""The one closed loop: the engine model stepped firing by firing, a governor plugged in.

Every runner of the bench goes through :func:`run_loop`: the float study (a float controller
deciding at the control point, :class:`hil.loop.governor.FloatGovernor`), the firmware called
directly (:class:`hil.loop.direct.DirectFirmware`), the firmware over a python-can bus in this
process, and the plant alone against an ECU on another bus (:mod:`hil.sil.transport`). The loop
owns the timing (a control point 60 deg before each TDC, one firing of 120 deg between them),
when an injection is due (:class:`hil.loop.verdict.DecoderTimeline`), the deadline (a command
counts only if it is applied before its cylinder's start of injection), the record
(:class:`hil.loop.record.Recorder`) and the verdict (:func:`hil.loop.verdict.judge`); a governor
only answers.

Two kinds of governor (:mod:`hil.loop.protocol`):

- one that decides at the control point (a :class:`~hil.loop.protocol.ControlPointGovernor`): the
  loop asks it for the next firing's fuel (``control``), injects it and steps one firing;
- one that lives on the sensor view, the firmware (a :class:`~hil.loop.protocol.SensorViewGovernor`):
  the loop feeds it every step's crank and cam edges and sensors (``feed``), moves one tooth past
  the control point and asks for the command of the next cylinder (``command``);
  while none has come and a whole tooth is left before that cylinder's start of injection it
  goes on tooth by tooth (the ECU steps at the first tooth it gets when its control tooth was
  lost); then to the next control point.

A warm run of the firmware starts governing: before t = 0 the governor is given a pre-roll
(:func:`preroll_segments`) of the engine's crank and cam edges at its initial speed, so that the
decoder has sync and phase at t = 0 and the first firing gets its command, as the float study's
does. A cold start (the ``start`` scenario) finds sync on its own.

Hooks: ``on_row(row)`` sees every row as it is recorded (a dict of :data:`hil.loop.record.FIELDS`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from controllers.config import load_design_params
from controllers.design import step_speed_rpm, step_time_s
from plant.engine import CylinderEngine
from plant.params import EngineParams
from plant.scenarios import Scenario

from hil.loop.protocol import (Command, ControlPointGovernor, Decision, Governor,  # noqa: F401  (the loop's names)
                               SensorViewGovernor, Status)
from hil.loop.record import FIELD_NAMES, Recorder, Run
from hil.loop.verdict import DecoderTimeline, Expect, Limits, Timeline, judge

PREROLL_CYCLES = 2  # 720-deg cycles of pre-roll: a gap and a cam edge in each, whatever the phase


@dataclass
class LoopResult:
    """A run of :func:`run_loop`: the judged run, and how it went.

    Attributes
    ----------
    run : Run
        The record, its counters and timeline, judged (``run.verdict``).
    wall_s : float
        The wall-clock time of the loop, s (the governor's ``begin`` to its ``close``).
    startup_firings : int
        Firings, due or not, before the governor's first applied command (0 for a governor at the
        control point: every firing is due from the first).
    """

    run: Run
    wall_s: float
    startup_firings: int  # due-or-not firings before the governor's first applied command


@dataclass(frozen=True)
class PrerollSegment:
    """A stretch of the crank before t = 0 at constant speed: what the sensor view of a firing
    record gives (edge times, tooth ids, cam edges, boost), nothing else."""

    time_s: float
    tooth_time_s: np.ndarray
    tooth_id: np.ndarray
    cam_time_s: np.ndarray
    p_im_pa: float


def preroll_start_s(eng: CylinderEngine, cycles: int = PREROLL_CYCLES) -> float:
    """When the pre-roll of :func:`preroll_segments` starts (its first edge is after it)."""
    return -cycles * 720.0 / (6.0 * eng.speed_rpm)


class LoopConfigError(ValueError):
    """The design's timing is not the engine's: the loop cannot step it."""


@dataclass(frozen=True)
class Timing:
    """The fixed-phase control of ``[timing]`` in controllers/design.toml.

    Attributes
    ----------
    phase_deg : float
        How far before each TDC the control point is, crank deg.
    interval_deg : float
        One control interval (one firing: 720 deg / cylinders), crank deg.
    """

    phase_deg: float
    interval_deg: float

    @classmethod
    def of(cls, eng: CylinderEngine, dp=None) -> "Timing":
        """The timing of ``controllers/design.toml`` (or ``dp``), checked against the engine.

        Parameters
        ----------
        eng : plant.engine.CylinderEngine
            The engine the loop steps.
        dp : controllers.config.DesignParams, optional
            The design's parameters (default: ``controllers/design.toml``).

        Returns
        -------
        Timing
            The control phase and interval.

        Raises
        ------
        LoopConfigError
            If the control interval is not the engine's firing interval.
        """
        dp = dp if dp is not None else load_design_params()
        firing = eng.steps_per_firing * eng.res  # the plant's firing interval (720 deg / cylinders)
        if abs(dp.control_interval_deg - firing) > 1e-9:
            raise LoopConfigError(f"timing.control_interval_deg = {dp.control_interval_deg:g} is not the engine's "
                                  f"firing interval ({firing:g} deg): one control step per firing")
        return cls(dp.control_phase_deg, dp.control_interval_deg)

    @staticmethod
    def check(eng: CylinderEngine, timing: "Timing") -> "Timing":
        """A governor's own timing (the firmware's), checked against the engine's firing interval.

        Parameters
        ----------
        eng : plant.engine.CylinderEngine
            The engine the loop steps.
        timing : Timing
            The governor's timing.

        Returns
        -------
        Timing
            ``timing`` itself.

        Raises
        ------
        LoopConfigError
            If its control interval is not the engine's firing interval.
        """
        firing = eng.steps_per_firing * eng.res
        if abs(timing.interval_deg - firing) > 1e-9:
            raise LoopConfigError(f"the governor's control interval ({timing.interval_deg:g} deg) is not the engine's "
                                  f"firing interval ({firing:g} deg): generate the firmware for this engine")
        return timing

    @classmethod
    def of_firmware(cls, lib) -> "Timing":
        """The timing the firmware was generated with (DG_TDC_AHEAD_DEG10, DG_CTRL_INTERVAL_DEG10).

        Parameters
        ----------
        lib : cffi library
            The loaded host build.

        Returns
        -------
        Timing
            Its control phase and interval.
        """
        return cls(lib.DG_TDC_AHEAD_DEG10 / 10.0, lib.DG_CTRL_INTERVAL_DEG10 / 10.0)

    def speed_rpm(self, h_s: float) -> float:
        """The mean speed over one control interval that took ``h_s``.

        Parameters
        ----------
        h_s : float
            The interval's duration, s.

        Returns
        -------
        float
            Speed, r/min.
        """
        return step_speed_rpm(h_s, self.interval_deg)


def preroll_segments(eng: CylinderEngine, cycles: int = PREROLL_CYCLES) -> list[PrerollSegment]:
    """The crank and cam edges of the ``cycles`` 720-deg cycles before the engine's start (t = 0,
    its initial crank angle), at its initial speed: one segment per firing ending at each control
    point, the last one's edges strictly before t = 0, then one segment of what lies exactly at
    t = 0 (the control tooth of the first firing); no noise (the bench brings the ECU to the
    running engine; the run's noise starts at 0)."""
    n0 = eng.speed_rpm
    a0 = eng.angle_deg
    deg_per_s = 6.0 * n0
    boost = eng.gas_state.p_im_pa
    out = []
    firing = eng.steps_per_firing * eng.res
    firings = int(round(cycles * 720.0 / firing))
    for k in range(firings, 0, -1):
        start, stop = a0 - k * firing, a0 - (k - 1) * firing
        angles, ids = eng.wheel.edges_between(start, stop)
        cams = eng.wheel.cam_between(start, stop)
        if k == 1:  # what lies at t = 0 comes after the takeover, in a segment of its own
            now, now_cam = angles >= a0, cams >= a0
            last = [(angles[~now], ids[~now], cams[~now_cam]), (angles[now], ids[now], cams[now_cam])]
        else:
            last = [(angles, ids, cams)]
        for a, i, c in last:
            out.append(PrerollSegment((stop - a0) / deg_per_s, (a - a0) / deg_per_s, i, (c - a0) / deg_per_s, boost))
    return out


def run_loop(gov: Governor, controller: str, scenario: Scenario, seed: int, *, params: EngineParams,
             expect: Expect, limits: Limits | None = None, recorder: Recorder | None = None,
             preroll: bool = True, on_row: Callable[[dict], None] | None = None,
             profile: dict[str, float] | None = None) -> LoopResult:
    """Close the loop of ``gov`` on ``scenario``'s engine (noise seeded by ``seed``) and judge it.

    Parameters
    ----------
    gov : Governor
        A :class:`~hil.loop.protocol.ControlPointGovernor` or a
        :class:`~hil.loop.protocol.SensorViewGovernor`; the loop closes it at the end.
    controller : str
        The law's name (the run's name is ``"<controller>-<gov.label>"``).
    scenario : plant.scenarios.Scenario
        The operating condition.
    seed : int
        The plant's noise seed.
    params : plant.params.EngineParams
        The engine.
    expect : Expect
        The documented outcome the verdict is judged against.
    limits : Limits, optional
        The verdict's band and overspeed limit (default :class:`Limits`).
    recorder : Recorder, optional
        Where the rows go (default: a new one, kept in memory).
    preroll : bool
        Give a firmware governor the pre-roll on a warm start (see the module docstring).
    on_row : callable, optional
        Sees every row as it is recorded (a dict of :data:`hil.loop.record.FIELDS`).
    profile : dict, optional
        The run's wall time is added to it by part (the plant model, the governor's inputs, its
        answers, the loop and the record), for ``dieselgov bench``.

    Returns
    -------
    LoopResult
        The judged run, its wall time and the firings before the governor's first applied command.
    """
    rec_out = recorder if recorder is not None else Recorder()
    eng = scenario.make_engine(params, seed=seed, record=False)
    if profile is not None:
        for name in ("advance", "step_firing", "inject"):
            time_calls(eng, name, profile, "plant model")
        if isinstance(gov, SensorViewGovernor):
            time_calls(gov, "feed", profile, "governor: sensor view in")
        for name in ("command", "status", "control"):
            if hasattr(gov, name):
                time_calls(gov, name, profile, "governor: answers out")
    t_wall = time.perf_counter()
    try:
        at_control_point = isinstance(gov, ControlPointGovernor)
        do_preroll = preroll and not at_control_point and not scenario.start_from_rest
        gov.begin(eng, scenario, params, preroll_start_s(eng) if do_preroll else 0.0)
        if at_control_point:
            stalled_at, first_due = _loop_at_control_point(gov, eng, scenario, params, rec_out, on_row)
            first_tooth, startup = None, 0  # every firing is due, from the first
        else:
            decoder = DecoderTimeline()
            stalled_at, startup = _loop_on_edges(gov, eng, scenario, params, decoder, rec_out, on_row, do_preroll)
            first_tooth, first_due = decoder.first_tooth_s, decoder.first_due_s
    finally:
        wall = time.perf_counter() - t_wall
        gov.close()
        if recorder is None:
            rec_out.close()
    if profile is not None:
        profile["loop and record"] = profile.get("loop and record", 0.0) + wall - sum(
            v for k, v in profile.items() if k in _LOOP_PARTS)
    timeline = Timeline(scenario.duration_s, params.rated.speed_rpm, first_tooth, first_due, stalled_at, gov.error,
                        expect, limits if limits is not None else Limits(), gov.ecu_report(), scenario.event_times_s)
    c = eng.counters
    name = f"{controller}-{gov.label}" if gov.label else controller
    run = Run(name, scenario, seed, rec_out.columns(),
              {"fired": c.fired, "missed": c.missed, "rejected": c.rejected_total, "late": c.late,
               "rejected_by": dict(c.rejected)}, timeline)
    run.verdict = judge(run)
    return LoopResult(run, wall, startup)


_LOOP_PARTS = ("plant model", "governor: sensor view in", "governor: answers out")


def time_calls(obj: object, name: str, profile: dict[str, float], part: str) -> None:
    """Add the wall time of every call of ``obj.name`` to ``profile[part]`` (the instance's
    attribute is replaced by a timing wrapper; the class is not touched)."""
    inner = getattr(obj, name)
    clock = time.perf_counter
    profile.setdefault(part, 0.0)

    def timed(*args, **kwargs):
        t0 = clock()
        try:
            return inner(*args, **kwargs)
        finally:
            profile[part] += clock() - t0

    setattr(obj, name, timed)


def _emit(rec_out: Recorder, on_row, row: dict) -> None:
    rec_out.add(**row)
    if on_row is not None:
        on_row(row)


def _loop_at_control_point(gov: Governor, eng: CylinderEngine, scenario: Scenario, params: EngineParams,
                           rec_out: Recorder, on_row) -> tuple[float | None, float | None]:
    """A governor deciding at the control point: decide, inject, one firing; the row at the
    control point with what it was given. Returns (when the engine stalled or None, the first
    row's time or None)."""
    soi = params.injector.soi_nominal_deg
    eng.inject(eng.next_cylinder, soi, fuel_mg=gov.first_fuel_mg(scenario, params))
    rec = eng.step_firing()
    first = rec.time_s if rec.time_s < scenario.duration_s else None
    while rec.time_s < scenario.duration_s and gov.error is None:
        d = gov.control(rec, scenario)
        _emit(rec_out, on_row, dict(
            t_s=rec.time_s, speed_rpm=d.speed_rpm, true_speed_rpm=rec.mean_speed_rpm,
            ref_rpm=float(scenario.reference_rpm(rec.time_s)), u_cmd_mg=d.u_cmd_mg, u_mg=d.fuel_mg, u_lmt_mg=d.u_lmt_mg,
            closed_loop=d.closed_loop, z2=d.z2, z1=d.z1, compute_s=d.compute_s, load_nm=rec.load_nm, h_s=d.h_s,
            boost_pa=d.boost_pa, due=True, applied=True))
        if rec.stalled:
            return rec.time_s, first
        eng.inject(rec.next_cylinder, soi, fuel_mg=d.fuel_mg)
        rec = eng.step_firing()
    return (rec.time_s if rec.stalled else None), first


def _loop_on_edges(gov: Governor, eng: CylinderEngine, scenario: Scenario, params: EngineParams,
                   decoder: DecoderTimeline, rec_out: Recorder, on_row, preroll: bool) -> tuple[float | None, int]:
    """The firmware: fed the sensor view, asked for its command (see the module docstring).
    Returns (when the engine stalled or None, firings before the first applied command)."""
    pitch = 360.0 / params.sensors.teeth
    timing = Timing.check(eng, gov.timing) if getattr(gov, "timing", None) is not None else Timing.of(eng)
    soi_angle = timing.phase_deg + params.injector.soi_nominal_deg  # control point to SOI, deg
    tg = scenario.telegraph
    rec, meas_h, true_h, boost, load_nm = _first_control_point(gov, eng, scenario, params, decoder, timing, preroll)
    startup, in_business = 0, False
    stalled_at = None
    while rec.time_s < scenario.duration_s and gov.error is None:
        t_ctrl = rec.time_s
        n_ctrl = timing.speed_rpm(true_h) if true_h > 0 else 0.0
        moved, cmd, due, cyl, tdc = _past_control_point(gov, eng, decoder, pitch, soi_angle, t_ctrl, n_ctrl)
        if moved[-1].stalled:
            stalled_at = moved[-1].time_s
            break
        if gov.error is not None:
            break
        if math.isnan(load_nm):  # the pre-roll's control point: the load there is the plant's at t = 0
            load_nm = moved[0].load_nm
        applied, fuel = _apply(eng, params, cyl, tdc, cmd)
        if applied:
            in_business = True
        elif not in_business:  # before its first command the ECU is still finding sync and phase
            startup += 1
        st_ecu = gov.status()
        row = (t_ctrl, timing.speed_rpm(meas_h), timing.speed_rpm(true_h), float(tg.reference_rpm(t_ctrl)),
               fuel, fuel, math.nan, st_ecu.closed_loop, st_ecu.z2, math.nan, 0.0, load_nm, meas_h, boost, due, applied)
        if on_row is None:
            rec_out.add_values(row)  # the fields of hil.loop.record.FIELDS, in order
        else:
            _emit(rec_out, on_row, dict(zip(FIELD_NAMES, row)))
        rec = eng.advance(timing.interval_deg - pitch * len(moved))  # to the next control point
        if rec.stalled:
            stalled_at = rec.time_s
            break
        if len(moved) == 1:  # sum([x]) is 0.0 + x
            meas_h = (0.0 + moved[0].measured_h_s) + rec.measured_h_s
            true_h = (0.0 + moved[0].h_s) + rec.h_s
        else:
            meas_h = sum(r.measured_h_s for r in moved) + rec.measured_h_s
            true_h = sum(r.h_s for r in moved) + rec.h_s
        boost, load_nm = rec.p_im_pa, rec.load_nm
        decoder.observe(rec)
        gov.feed(rec, sensors=True, control=True)
    return stalled_at, startup


def _first_control_point(gov: Governor, eng: CylinderEngine, scenario: Scenario, params: EngineParams,
                         decoder: DecoderTimeline, timing: Timing, preroll: bool):
    """Up to the first control point: the pre-roll (a warm start: the takeover at t = 0) or the
    engine's first firing. Returns (its last segment, measured and true step time s, boost Pa, load
    N m: nan after a pre-roll, the plant's at t = 0 is taken at the first tooth)."""
    if preroll:
        segs = preroll_segments(eng)
        for k, seg in enumerate(segs):
            if k == len(segs) - 1:
                gov.takeover(scenario, params)  # the ECU takes over the running engine at t = 0
            decoder.observe(seg)
            gov.feed(seg, sensors=True, control=True)
            if k < len(segs) - 1:
                decoder.due(seg.time_s)
        h = step_time_s(eng.speed_rpm, timing.interval_deg)
        return segs[-1], h, h, eng.gas_state.p_im_pa, math.nan
    rec = eng.step_firing()  # up to the first control point
    decoder.observe(rec)
    gov.feed(rec, sensors=True, control=True)
    return rec, rec.measured_h_s, rec.h_s, rec.p_im_pa, rec.load_nm


def _past_control_point(gov: Governor, eng: CylinderEngine, decoder: DecoderTimeline, pitch: float,
                        soi_angle: float, t_ctrl: float, n_ctrl: float):
    """One tooth past the control point, well before the next start of injection (a command
    triggered by this tooth, its control tooth lost, is still in time), then tooth by tooth while a
    due command has not come and a whole tooth is left before that cylinder's start of injection.
    Returns (the segments moved, the command or None, due, cylinder, its TDC deg); it stops early
    (the caller looks at the last segment's ``stalled`` and the governor's ``error``)."""
    seg = eng.advance(pitch)
    if seg.stalled:
        return [seg], None, False, None, None
    decoder.observe(seg)
    gov.feed(seg, sensors=False, control=False)
    if gov.error is not None:
        return [seg], None, False, None, None
    due = decoder.due(t_ctrl)
    cyl = seg.next_cylinder
    tdc = eng.tdc_deg(cyl)
    t_soi = t_ctrl + soi_angle / (6.0 * max(n_ctrl, 1.0))
    cmd = gov.command(cyl, tdc, t_soi)
    moved: list = [seg]
    while due and cmd is None and (len(moved) + 1) * pitch < soi_angle:
        seg = eng.advance(pitch)
        moved.append(seg)
        if seg.stalled:
            break
        decoder.observe(seg)
        gov.feed(seg, sensors=False, control=False)
        if gov.error is not None:
            break
        cmd = gov.command(cyl, tdc, t_soi)
    return moved, cmd, due, cyl, tdc


def _apply(eng: CylinderEngine, params: EngineParams, cyl, tdc, cmd: Command | None) -> tuple[bool, float]:
    """The command injected, if the engine accepts it: (applied, fuel mg)."""
    if cmd is None:
        return False, 0.0
    st = eng.inject(cyl, cmd.soi_deg, pulse_us=cmd.pulse_us, fuel_mg=cmd.fuel_mg, tdc_deg=tdc)
    if not st.accepted:
        return False, 0.0
    return True, cmd.fuel_mg if cmd.fuel_mg is not None else params.injector.fuel_mg_from_pulse(cmd.pulse_us)


def segments_in_order(seg, cyclic: Sequence[tuple[float, str, dict]] = ()) -> list[tuple[float, int, object]]:
    """The events of a step in time order: (time, kind, payload) with kind 0 a cyclic frame
    (payload: its signals; first at the same instant), 1 a crank tooth (payload: tooth id), 2 a
    cam edge (payload None)."""
    events = [(t, 0, sig) for t, _, sig in cyclic]
    events += [(float(t), 1, int(i)) for t, i in zip(seg.tooth_time_s, seg.tooth_id)]
    events += [(float(t), 2, None) for t in seg.cam_time_s]
    events.sort(key=lambda e: (e[0], e[1]))
    return events
