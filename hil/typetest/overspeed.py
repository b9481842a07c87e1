"""The overspeed cut forced (:class:`~hil.typetest.events.ForcedOverspeed`): one run past the cut over
any transport (:func:`run_forced_overspeed`) and the check of the cut (:class:`CutResult`)."""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controllers.config import load_design_params
from controllers.design import Design
from plant.params import EngineParams, load_engine_params

from hil.canbus import choice_value
from hil.canbus.logs import read_log
from hil.host.ecu import FAULT_NAMES
from hil.loop.record import Run
from hil.loop.verdict import Limits, parse_expect
from hil.sil.switch import close_loop
from hil.sil.transport import mode_number
from hil.typetest import criteria as cr
from hil.typetest.events import ForcedOverspeed, forced_overspeed_scenario, loop_request


@dataclass
class CutResult:
    """The forced overspeed of one governor over one transport, and the check of its cut.

    Its trace, and where the governor said its cut was on (:class:`~hil.typetest.events.ForcedOverspeed`).

    Attributes
    ----------
    forced : ForcedOverspeed
        The event that forced it.
    governor : str
        The law that governed.
    transport : str
        The transport it ran over (:data:`hil.loop.transport.TRANSPORTS`: ``"float"``, ``"direct"``,
        ``"sil"``).
    run : Run
        The judged record.
    rated_rpm : float
        The engine's rated speed, r/min.
    cut_rpm : float
        The overspeed cut's speed (``limits.overspeed_factor`` x rated), r/min.
    resume_rpm : float
        The speed below which fuel is given again (``overspeed_resume_factor`` x rated), r/min.
    t_s : numpy.ndarray
        The time of each row of the record, s.
    speed_rpm : numpy.ndarray
        The measured per-firing speed, r/min: what the cut reads (dg_gov.c's x).
    true_rpm : numpy.ndarray
        The engine's true speed per row, r/min.
    u_mg : numpy.ndarray
        The fuel applied to each firing, mg.
    cut_on : numpy.ndarray
        Bool per row of the record: the float governor's cut state after its step
        (:class:`hil.loop.governor.FloatGovernor` ``cut``), the firmware's mode after its step
        (called directly: ``DG_MODE_OVERSPEED``), or the Mode of the last EcuMode frame on the bus at
        the row's control point (SIL: read back from the frame log).
    faults : tuple of str
        The fault bits the firmware reported (:data:`hil.host.ecu.FAULT_NAMES`; direct: its status
        word; SIL: every FaultWord of its EcuMode frames), () for float.
    """

    forced: ForcedOverspeed
    governor: str
    transport: str
    run: Run
    rated_rpm: float
    cut_rpm: float
    resume_rpm: float
    t_s: np.ndarray
    speed_rpm: np.ndarray  # the measured per-firing speed: what the cut reads (dg_gov.c's x)
    true_rpm: np.ndarray
    u_mg: np.ndarray  # the fuel applied to each firing
    cut_on: np.ndarray  # bool per row
    faults: tuple[str, ...] = ()

    @property
    def peak_ratio(self) -> float:
        """The highest true speed of the run as a multiple of the rated speed (a ratio, e.g. 1.2)."""
        return float(self.true_rpm.max()) / self.rated_rpm

    @property
    def forced_past_cut(self) -> bool:
        """The measured speed went above the cut (else the test did not force anything)."""
        return bool((self.speed_rpm > self.cut_rpm).any())

    def _first_above(self) -> int:
        return int(np.flatnonzero(self.speed_rpm > self.cut_rpm)[0])

    def _first_below_resume(self) -> int | None:
        """The first row after the cut first engaged with the speed below the resume speed."""
        k0 = self._first_above()
        below = np.flatnonzero(self.speed_rpm[k0:] < self.resume_rpm)
        return k0 + int(below[0]) if below.size else None

    @property
    def fuel_above_cut_mg(self) -> float:
        """The most fuel given to any firing decided above the cut speed (0: the cut held)."""
        sel = self.speed_rpm > self.cut_rpm
        return float(self.u_mg[sel].max()) if sel.any() else math.nan

    @property
    def fuel_in_hysteresis_mg(self) -> float:
        """The most fuel from the cut's first engagement until the speed first falls below the
        resume speed (0: the cut held through the hysteresis band)."""
        if not self.forced_past_cut:
            return math.nan
        k0, k1 = self._first_above(), self._first_below_resume()
        return float(self.u_mg[k0:k1].max())

    @property
    def resume(self) -> tuple[float, float] | None:
        """(time s, measured speed r/min) of the first firing fuelled again after the cut, or None."""
        k1 = self._first_below_resume() if self.forced_past_cut else None
        if k1 is None:
            return None
        fuelled = np.flatnonzero(self.u_mg[k1:] > 0.0)
        if not fuelled.size:
            return None
        k = k1 + int(fuelled[0])
        return float(self.t_s[k]), float(self.speed_rpm[k])

    @property
    def cut_reported(self) -> bool:
        """The governor said its cut was on above the cut speed (float: its state; firmware: Mode
        OVERSPEED, and the DG_FAULT_OVERSPEED bit in its fault word)."""
        said = bool(self.cut_on[self.speed_rpm > self.cut_rpm].any()) if self.forced_past_cut else False
        return said and (self.transport == "float" or "OVERSPEED" in self.faults)

    @property
    def cut_released(self) -> bool:
        """The cut was off again at the end of the run (the governor left OVERSPEED below resume)."""
        return not bool(self.cut_on[-5:].any())

    @property
    def final_rpm(self) -> float:
        """The mean measured speed over the last 2 s of the run, r/min."""
        return cr.final_speed(self.t_s, self.speed_rpm, window_s=2.0)

    @property
    def governed_back(self) -> bool:
        """The speed over the last 2 s is within 1 % of rated of the rated speed."""
        return abs(self.final_rpm - self.rated_rpm) <= 0.01 * self.rated_rpm

    def failures(self) -> list[str]:
        """Why the check fails.

        Returns
        -------
        list of str
            One line per failed part of the check ([] when the cut acts).
        """
        out = []
        if not self.forced_past_cut:
            return [f"not forced: the measured speed never passed the cut ({self.speed_rpm.max():.0f} r/min, "
                    f"cut {self.cut_rpm:.0f})"]
        if self.fuel_above_cut_mg > 0.0:
            out.append(f"fuel {self.fuel_above_cut_mg:.2f} mg above the cut")
        if self.fuel_in_hysteresis_mg > 0.0:
            out.append(f"fuel {self.fuel_in_hysteresis_mg:.2f} mg before the speed fell below the resume speed")
        if not self.cut_reported:
            out.append("the cut was not reported" + ("" if self.transport == "float" else
                                                     f" (faults {', '.join(self.faults) or 'none'})"))
        if self.resume is None:
            out.append("no fuel again below the resume speed")
        if not self.cut_released:
            out.append("the cut still on at the end")
        if not self.governed_back:
            out.append(f"final speed {self.final_rpm:.0f} r/min, not back within 1 % of rated")
        return out

    @property
    def ok(self) -> bool:
        """The cut acted: every part of the check passed (:meth:`failures` is empty)."""
        return not self.failures()


def _sil_modes(log_path, t_s: np.ndarray) -> np.ndarray:
    """Per row, whether the last EcuMode frame sent at or before the row's time said OVERSPEED."""
    over = choice_value("EcuMode", "Mode", "OVERSPEED")
    frames = [(d.timestamp, mode_number(d.signals["Mode"]) == over) for d in read_log(log_path) if d.name == "EcuMode"]
    if not frames:
        return np.zeros(t_s.shape, bool)
    ft = np.array([f[0] for f in frames])
    fm = np.array([f[1] for f in frames])
    k = np.searchsorted(ft, t_s, side="right") - 1
    return np.where(k >= 0, fm[np.clip(k, 0, None)], False)


def run_forced_overspeed(governor: str, seed: int, *, transport: str = "float", design: Design | None = None,
                         params: EngineParams | None = None, forced: ForcedOverspeed | None = None) -> CutResult:
    """Force ``governor`` past its overspeed cut and record where it cut.

    The cut speeds are the design's (``limits.overspeed_factor`` and ``overspeed_resume_factor`` x
    rated speed; for the firmware the generated calibration of the same values).

    Parameters
    ----------
    governor : str
        A law ``transport`` runs.
    seed : int
        The plant's noise seed.
    transport : str
        As :func:`run_event`.
    design : Design, optional
        The float law's design (float: required).
    params : plant.params.EngineParams, optional
        The engine.
    forced : ForcedOverspeed, optional
        The event (default :class:`~hil.typetest.events.ForcedOverspeed`).

    Returns
    -------
    CutResult
        The trace and the check of the cut.

    Raises
    ------
    TypeTestError
        If the transport cannot run the law, or the float transport has no design.
    """
    params = params if params is not None else load_engine_params()
    forced = forced if forced is not None else ForcedOverspeed()
    sc = forced_overspeed_scenario(forced, params)
    limits = Limits(band_pct=50.0)
    expect = parse_expect("lost:overspeed")
    cut_on: list[bool] = []

    def watch(gov):  # per row: the float governor's cut state, the firmware's mode after its step
        if transport == "float":
            return lambda _row: cut_on.append(gov.cut)
        over = int(gov.ecu.lib.DG_MODE_OVERSPEED)
        return lambda _row: cut_on.append(gov.ecu.mode == over)

    faults: tuple[str, ...] = ()
    with tempfile.TemporaryDirectory(prefix="dieselgov-forced-") as tmp:
        log = Path(tmp) / "forced.asc" if transport == "sil" else None
        req = loop_request(transport, governor, sc, seed, design=design, params=params, limits=limits, expect=expect,
                       log=log, on_row=None if transport == "sil" else watch)
        out = close_loop(req)
        run = out.run
        if transport == "sil":  # the Mode of the EcuMode frames on the bus, read back from the frame log
            cut_on = list(_sil_modes(log, np.asarray(run.t_s, float)))
    if transport == "direct":
        faults = tuple(out.governor.ecu.faults)
    elif transport == "sil":
        word = int(out.sil.extra["faults_reported"])
        faults = tuple(n for bit, n in enumerate(FAULT_NAMES) if word >> bit & 1)
    dp = design.params if design is not None else load_design_params(None)
    rated = float(params.rated.speed_rpm)
    t = np.asarray(run.t_s, float)
    return CutResult(forced, governor, transport, run, rated, dp.overspeed_factor * rated,
                     dp.overspeed_resume_factor * rated, t, np.asarray(run.speed_rpm, float),
                     np.asarray(run.true_speed_rpm, float), np.asarray(run.u_mg, float),
                     np.asarray(cut_on[:t.size], bool), faults)
