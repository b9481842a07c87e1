"""Every run has a verdict (DESIGN.md): governed, degraded or lost, computed from the run's record
by one function, :func:`judge`, for every runner (the study's float loop, ``run_direct``,
``run_sil`` on any interface, ``run_plant``).

The record is a :class:`hil.study.runs.Run`: its per-firing trace (``t_s``, ``speed_rpm``,
``true_speed_rpm``, ``ref_rpm``, ``u_mg``, ``due``, ``applied``) and its :class:`Timeline` (the
few instants and facts of the run that are not per firing). Nothing else is consulted.

Causes, checked in this order (:data:`CAUSE_KINDS`); each makes the run *lost* or *degraded*:

``node died`` (lost)
    an exception in the ECU node (its receive thread) ended the run; the message is kept.
``never fuelled`` (lost)
    no firing of the run was given fuel by a command (no due injection got fuel).
``stalled`` (lost)
    the engine stopped before the end of the scenario (when: ``Timeline.stalled_at_s``).
``overspeed`` (lost)
    the true speed went above ``Limits.overspeed_factor`` × rated (1.15: the firmware's cut).
``off band`` (lost or degraded)
    the cycle-mean speed off ±``Limits.band_pct`` % of the reference, judged over the whole run from
    its first due firing in the band (a start is allowed to reach it), each scenario event
    (``Timeline.events_s``: a load step, a telegraph move, the gearbox, an electrical step, the sea's
    onset) allowed ``Limits.allowance_s`` off the band uncounted. Lost if it never came into the band;
    if more than ``Limits.lost_share`` of the counted due firings, or of their time, are off it; if
    one excursion off it (consecutive due firings, its counted time) lasts longer than
    ``Limits.lost_excursion_s``; or if one still open at the end of the run has lasted longer than
    ``Limits.allowance_s`` and its deviation did not come down over its last half allowance.
    Degraded if any counted due firing is off the band. The figures are the verdict's
    (``off_share``, ``off_time_share``, ``longest_excursion_s``); the limits are ``[verdict]`` of
    ``controllers/design.toml``.
``deadline misses`` (degraded)
    due injections that got no command in time (missing, refused, for another cycle, late).

**The first due injection** (``Timeline.first_due_s``, the per-firing ``due`` flags): an
injection is due from the first control point at which the ECU's decoder could have been
synchronised and phased, taken from the engine's own timeline (the plant's truth, whatever the
bus delivered): the first gap of the crank wheel that comes at least
:data:`SYNC_MIN_EDGES` edges after the first tooth (the decoder confirms its period reference
first), then the first cam edge after that gap (phase), then :data:`PHASE_SLACK_FIRINGS` more
control point. That bounds the start-up to 3 edges + one revolution (the gap) + two revolutions
(the cam) + 240° after the first tooth: at most 11 firings, for a start from rest as for a warm
start (the firmware finds sync and phase in both; a warm start only starts its governor closed
loop). Every later injection is due, also while the ECU has lost sync (after a bus silence, say):
the engine needs its fuel whatever the ECU knows. The study's float loop has no decoder: every
firing is due from the first. :class:`DecoderTimeline` computes this from the firing records.

**Expectations** (:class:`Expect`, written as text by :func:`parse_expect`):

``governed``
    the run must be governed (the default for a run without faults or effects);
``degraded``
    the run may be governed or degraded (the default for a run with faults or effects);
``lost`` or ``lost:<cause>[,<cause>...]``
    an expected failure: the run passes only if it is lost, every named cause kind is among its
    causes, and (unless named) the ECU node did not die -- a node death is a bench failure, never
    a fault's documented reaction. It fails if it governs, is only degraded, or fails another way;
``degraded:<cause>[,<cause>...]``
    the run must be degraded with (at least) these causes.

e.g. ``Faults(cam_loss=True, expect="lost:never fuelled")`` or ``dieselgov sil --cam-loss
--expect "lost:never fuelled"``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np

from controllers.config import load_design_params

from hil.canbus import load_database

from hil.loop.metrics import cycle_mean  # the band is judged on the mean over one working cycle, as the metrics

OUTCOMES = ("governed", "degraded", "lost")
CAUSE_KINDS = ("node died", "never fuelled", "stalled", "overspeed", "off band", "deadline misses")
SYNC_MIN_EDGES = 3  # edges before the first gap the decoder can recognise (period reference confirmed)
PHASE_SLACK_FIRINGS = 1  # control points after the first phasing cam edge before an injection is due


class ExpectError(ValueError):
    """An expectation that cannot be parsed (unknown outcome or cause)."""


@functools.lru_cache(maxsize=None)
def _design_limit(name: str) -> float:
    """A limit of the packaged design parameters (controllers/design.toml), read once."""
    return getattr(load_design_params(), name)


@dataclass(frozen=True)
class Limits:
    """What a run allows (see the module docstring).

    The defaults are ``[verdict]`` and ``limits.overspeed_factor`` of ``controllers/design.toml``.

    Attributes
    ----------
    band_pct : float
        The cycle-mean speed's allowed deviation from the reference, % of the reference.
    overspeed_factor : float
        True speed limit as a multiple of the rated speed (the firmware's cut).
    allowance_s : float
        After each scenario event the speed may be off the band this long uncounted.
    lost_share : float
        Lost above this share of the counted due firings, or of their time, off the band.
    lost_excursion_s : float
        Lost when one excursion off the band lasts longer (its counted time).
    """

    band_pct: float = field(default_factory=lambda: _design_limit("band_pct"))
    # the firmware's cut: limits.overspeed_factor of controllers/design.toml
    overspeed_factor: float = field(default_factory=lambda: _design_limit("overspeed_factor"))
    allowance_s: float = field(default_factory=lambda: _design_limit("allowance_s"))
    lost_share: float = field(default_factory=lambda: _design_limit("lost_share"))
    lost_excursion_s: float = field(default_factory=lambda: _design_limit("lost_excursion_s"))

    def __post_init__(self) -> None:
        if not (self.band_pct > 0 and math.isfinite(self.band_pct)):
            raise ValueError(f"band_pct = {self.band_pct} must be a positive number")
        if not (self.overspeed_factor > 1 and math.isfinite(self.overspeed_factor)):
            raise ValueError(f"overspeed_factor = {self.overspeed_factor} must be above 1")
        for name in ("allowance_s", "lost_excursion_s"):
            v = getattr(self, name)
            if not (v >= 0 and math.isfinite(v)):
                raise ValueError(f"{name} = {v} must be a number >= 0")
        if not 0.0 <= self.lost_share <= 1.0:
            raise ValueError(f"lost_share = {self.lost_share} must be in [0, 1]")


@dataclass(frozen=True)
class Expect:
    """The documented outcome of a run (see the module docstring for the rules).

    Attributes
    ----------
    outcome : str
        One of :data:`OUTCOMES`: ``"governed"`` (the default), ``"degraded"`` or ``"lost"``.
    causes : tuple of str
        Cause kinds (:data:`CAUSE_KINDS`) the run must have among its causes; none for
        ``"governed"``.

    Raises
    ------
    ExpectError
        If the outcome or a cause is unknown, or a governed run is given causes.
    """

    outcome: str = "governed"
    causes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.outcome not in OUTCOMES:
            raise ExpectError(f"expected outcome {self.outcome!r} is not one of {', '.join(OUTCOMES)}")
        bad = [c for c in self.causes if c not in CAUSE_KINDS]
        if bad:
            raise ExpectError(f"unknown cause {', '.join(map(repr, bad))}; causes: {', '.join(CAUSE_KINDS)}")
        if self.causes and self.outcome == "governed":
            raise ExpectError("a governed run has no causes")

    def __str__(self) -> str:
        return self.outcome + (":" + ",".join(self.causes) if self.causes else "")

    def admits(self, v: "Verdict") -> bool:
        """Whether the verdict is what this expectation documents.

        Parameters
        ----------
        v : Verdict
            A run's verdict.

        Returns
        -------
        bool
            True if its outcome (and, if given, its causes) are the documented ones.
        """
        kinds = {c.kind for c in v.causes}
        if self.outcome == "governed":
            return v.outcome == "governed"
        if self.outcome == "degraded" and not self.causes:
            return v.outcome in ("governed", "degraded")
        if v.outcome != self.outcome or not set(self.causes) <= kinds:
            return False
        return "node died" in self.causes or "node died" not in kinds


def parse_expect(text: "str | Expect | None") -> Expect | None:
    """``"lost:never fuelled"`` → ``Expect("lost", ("never fuelled",))``; None stays None."""
    if text is None or isinstance(text, Expect):
        return text
    outcome, _, causes = str(text).partition(":")
    return Expect(outcome.strip().lower(), tuple(c.strip().lower() for c in causes.split(",") if c.strip()))


@dataclass(frozen=True)
class Timeline:
    """The facts of a run record that are not per firing.

    duration_s : the scenario's duration (the run should have reached it)
    rated_rpm : the engine's rated speed (the overspeed limit is relative to it)
    first_tooth_s : the first crank edge (None: the plant produced none; the float study: None)
    first_due_s : the first due injection's control point (None: none came due)
    stalled_at_s : when the engine stalled (None: it did not)
    node_error : the exception that killed the ECU node, as text (None: it lived)
    expect : the documented outcome (None: the default for the run, see :func:`default_expect`)
    limits : the band and the overspeed limit
    ecu_report : what the ECU last reported (its mode and fault word, :func:`ecu_report`), shown with
        a lost run's causes ("the engine is never left without fuel silently"); None: no ECU
    events_s : the scenario's events (:attr:`plant.scenarios.Scenario.event_times_s`), each followed
        by ``Limits.allowance_s`` off the band uncounted
    """

    duration_s: float
    rated_rpm: float
    first_tooth_s: float | None = None
    first_due_s: float | None = None
    stalled_at_s: float | None = None
    node_error: str | None = None
    expect: Expect | None = None
    limits: Limits = field(default_factory=Limits)
    ecu_report: str | None = None
    events_s: tuple[float, ...] = ()


def mode_names() -> dict[int, str]:
    """EcuMode.Mode's value table in the DBC (the firmware's DG_MODE_*): value -> name."""
    sig = load_database().get_message_by_name("EcuMode").get_signal_by_name("Mode")
    return {int(v): str(n) for v, n in sig.choices.items()}


def ecu_report(mode: int, fault_word: int) -> str:
    """``"mode STOPPED, faults 0x0104"``: the ECU's last mode and fault word as the verdict shows them."""
    name = mode_names().get(mode, str(mode))
    return f"ECU mode {name}, faults 0x{fault_word & 0xFFFF:04X}"


@dataclass(frozen=True)
class Cause:
    kind: str  # one of CAUSE_KINDS
    detail: str = ""
    t_s: float | None = None  # when it happened (first time), where it applies
    lost: bool = True  # False: it degrades the run only

    def __str__(self) -> str:
        return self.kind + (f" ({self.detail})" if self.detail else "")


@dataclass(frozen=True)
class Verdict:
    """The outcome of one run, its causes, the figures they come from, and the expectation.

    Attributes
    ----------
    outcome : str
        ``"governed"``, ``"degraded"`` or ``"lost"``.
    causes : tuple of Cause
        Its causes, in the order of :data:`CAUSE_KINDS`.
    expect : Expect
        The expectation it was judged against.
    due : int
        Injections due.
    fuelled : int
        Due injections that got fuel.
    misses : int
        Due injections without a command in time (deadline misses).
    first_due_s : float or None
        The first due injection's control point, s, as in the :class:`Timeline` (None: none came due).
    stalled_at_s : float or None
        When the engine stalled, s, as in the :class:`Timeline` (None: it did not).
    max_dev_pct : float
        Largest deviation of the cycle-mean speed from the reference after the first due injection,
        % of the reference (NaN: no firing due).
    max_speed_rpm : float
        Largest true speed, r/min.
    off_share : float
        The share of the counted due firings off the band, in [0, 1] (counted: from the first in
        the band on, outside the events' allowances; NaN: none counted).
    off_time_share : float
        The share of the counted due firings' time off the band, in [0, 1] (NaN: none counted).
    longest_excursion_s : float
        The longest excursion off the band, its counted time, s.
    """

    outcome: str
    causes: tuple[Cause, ...]
    expect: Expect
    due: int = 0
    fuelled: int = 0
    misses: int = 0
    first_due_s: float | None = None
    stalled_at_s: float | None = None
    max_dev_pct: float = math.nan
    max_speed_rpm: float = math.nan
    off_share: float = math.nan
    off_time_share: float = math.nan
    longest_excursion_s: float = 0.0

    @property
    def passed(self) -> bool:
        """The run did what its expectation documents."""
        return self.expect.admits(self)

    @property
    def kinds(self) -> tuple[str, ...]:
        """The kinds of its causes (:data:`CAUSE_KINDS`), in their order, e.g. ``("stalled",)``."""
        return tuple(c.kind for c in self.causes)

    def summary(self) -> str:
        """One line for tables and messages, e.g. ``lost: never fuelled (...); stalled (at 5.31 s)``.

        Returns
        -------
        str
            The outcome and its causes.
        """
        return self.outcome + (": " + "; ".join(map(str, self.causes)) if self.causes else "")

    def __str__(self) -> str:
        return f"{self.summary()} [expected {self.expect}: {'pass' if self.passed else 'FAIL'}]"


def default_expect(*, faults: bool) -> Expect:
    """The expectation of a run that documents none: governed, or at worst degraded where faults
    or semi-physical effects are injected."""
    return Expect("degraded") if faults else Expect("governed")


def judge(run) -> Verdict:
    """The verdict of a run record (a :class:`hil.study.runs.Run` with its ``timeline``).

    Parameters
    ----------
    run : hil.study.runs.Run
        Uses ``t_s``, ``speed_rpm`` (cycle mean for the band), ``true_speed_rpm`` (overspeed),
        ``ref_rpm``, ``u_mg``, ``due`` and ``applied`` (per firing; None: every firing) and
        ``timeline``.

    Returns
    -------
    Verdict
    """
    tl: Timeline = run.timeline
    lim = tl.limits
    expect = tl.expect if tl.expect is not None else default_expect(faults=False)
    t = np.asarray(run.t_s, dtype=float)
    n = t.size
    due = np.ones(n, bool) if getattr(run, "due", None) is None else np.asarray(run.due, bool)
    applied = np.ones(n, bool) if getattr(run, "applied", None) is None else np.asarray(run.applied, bool)
    u = np.asarray(run.u_mg, dtype=float)
    fuelled_rows = applied & (u > 0.0)
    causes: list[Cause] = []

    if tl.node_error is not None:
        causes.append(Cause("node died", tl.node_error))
    n_due = int(due.sum())
    n_fuelled = int((due & fuelled_rows).sum())
    said = f"; {tl.ecu_report}" if tl.ecu_report else ""
    if n_fuelled == 0:  # no due injection got fuel
        end = float(t[-1]) if n else 0.0
        causes.append(Cause("never fuelled", (f"{n_due} injections due from {tl.first_due_s:.2f} s"
                            if n_due and tl.first_due_s is not None else f"no injection came due by {end:.2f} s") + said))
    if tl.stalled_at_s is not None:
        causes.append(Cause("stalled", f"at {tl.stalled_at_s:.2f} s{said}", tl.stalled_at_s))
    vmax = float(np.max(run.true_speed_rpm)) if n else math.nan
    limit = lim.overspeed_factor * tl.rated_rpm
    if n and vmax > limit:
        k = int(np.argmax(np.asarray(run.true_speed_rpm) > limit))
        causes.append(Cause("overspeed", f"{vmax:.0f} r/min, limit {limit:.0f}, from {t[k]:.2f} s", float(t[k])))
    band = _band(t, due, np.asarray(run.speed_rpm, dtype=float), np.asarray(run.ref_rpm, dtype=float), tl.events_s,
                 lim)
    causes.extend(band.causes)
    misses = int((due & ~applied).sum())
    if misses:
        k = int(np.argmax(due & ~applied))
        causes.append(Cause("deadline misses", f"{misses} of {n_due} due, first at {t[k]:.2f} s", float(t[k]),
                            lost=False))
    outcome = "lost" if any(c.lost for c in causes) else ("degraded" if causes else "governed")
    return Verdict(outcome, tuple(causes), expect, n_due, n_fuelled, misses, tl.first_due_s, tl.stalled_at_s,
                   band.max_dev_pct, vmax, band.off_share, band.off_time_share, band.longest_excursion_s)


@dataclass(frozen=True)
class Band:
    """The band part of a verdict: its figures and its cause (none, or one ``off band``)."""

    causes: tuple[Cause, ...] = ()
    max_dev_pct: float = math.nan
    off_share: float = math.nan
    off_time_share: float = math.nan
    longest_excursion_s: float = 0.0


def _band(t: np.ndarray, due: np.ndarray, speed: np.ndarray, ref: np.ndarray, events_s, lim: Limits) -> Band:
    """The band over the whole run (see the module docstring): the due firings from the first in the
    band on, each event's allowance uncounted; the shares, the excursions, and the cause."""
    sel = np.flatnonzero(due)
    if not sel.size:
        return Band()
    dev_all = np.abs(cycle_mean(speed) - ref) / np.maximum(ref, 1e-9) * 100.0
    dev = np.where(np.isfinite(dev_all[sel]), dev_all[sel], np.inf)
    inside = dev <= lim.band_pct
    if not inside.any():
        return Band((Cause("off band", f"never within {lim.band_pct:g} % of the reference"),), float(np.max(dev)))
    k0 = int(np.argmax(inside))
    ts, dev, inside = t[sel][k0:], dev[k0:], inside[k0:]
    # each firing's time: to the next due one (the last: the one before it)
    dt = np.diff(ts, append=ts[-1] + (ts[-1] - ts[-2] if ts.size > 1 else 0.0))
    excused = np.zeros(ts.size, bool)
    for e in events_s:
        excused |= (ts >= e) & (ts < e + lim.allowance_s)
    counted, off = ~excused, ~inside
    off_counted = off & counted
    n_counted, time_counted = int(counted.sum()), float(dt[counted].sum())
    share = off_counted.sum() / n_counted if n_counted else math.nan
    time_share = float(dt[off_counted].sum()) / time_counted if time_counted > 0 else math.nan
    max_dev = float(np.max(dev))
    # excursions: runs of consecutive due firings off the band
    edges = np.flatnonzero(np.diff(np.r_[0, off.astype(np.int8), 0]))
    runs = list(zip(edges[::2], edges[1::2]))  # [start, end) in the firings counted from k0
    lengths = [float(dt[a:b][counted[a:b]].sum()) for a, b in runs]
    longest = max(lengths, default=0.0)
    if not off_counted.any():
        return Band((), max_dev, share, time_share, longest)
    worst = int(np.argmax(lengths))
    t_first = float(ts[np.argmax(off_counted)])
    figures = (f"{100 * share:.0f} % of the due firings and {100 * time_share:.0f} % of their time off "
               f"{lim.band_pct:g} %, the longest excursion {longest:.2f} s from {ts[runs[worst][0]]:.2f} s, "
               f"{max_dev:.1f} % off at worst")
    lost = []
    if share > lim.lost_share or time_share > lim.lost_share:
        lost.append(f"more than {100 * lim.lost_share:g} % off")
    if longest > lim.lost_excursion_s:
        lost.append(f"an excursion longer than {lim.lost_excursion_s:g} s")
    a, b = runs[-1]
    if b == ts.size:  # an excursion open at the end of the run
        open_s = float(ts[-1] - ts[a]) + float(dt[-1])
        if open_s > lim.allowance_s and not _coming_back(ts[a:], dev[a:], lim.allowance_s / 2.0):
            lost.append(f"off at the end for {open_s:.2f} s, not coming back")
    detail = figures + (f" ({'; '.join(lost)})" if lost else "")
    return Band((Cause("off band", detail, t_first, lost=bool(lost)),), max_dev, share, time_share, longest)


def _coming_back(ts: np.ndarray, dev: np.ndarray, span_s: float) -> bool:
    """Did the deviation come down over the last ``span_s`` of an excursion (its mean over the last
    half of that span below its mean over the first half)?"""
    end = ts[-1]
    last = dev[ts > end - span_s / 2.0]
    before = dev[(ts > end - span_s) & (ts <= end - span_s / 2.0)]
    return bool(last.size and before.size and np.mean(last) < np.mean(before))


class DecoderTimeline:
    """When injections come due in a run of the firmware: fed every firing record of the engine
    in order (:meth:`observe`), it finds the first gap the decoder can recognise and the first cam
    edge after it, from the plant's truth (``tooth_time_s``, ``tooth_id``, ``cam_time_s``); an
    injection is due from the :data:`PHASE_SLACK_FIRINGS`-th control point after that cam edge
    on (:meth:`due`). See the module docstring."""

    def __init__(self) -> None:
        self.first_tooth_s: float | None = None
        self.sync_s: float | None = None
        self.phase_s: float | None = None
        self.first_due_s: float | None = None
        self._edges = 0
        self._ctrl_after_phase = 0

    def observe(self, rec) -> None:
        teeth, ids = rec.tooth_time_s, rec.tooth_id
        if self.sync_s is None and len(teeth):
            if self.first_tooth_s is None:
                self.first_tooth_s = float(teeth[0])
            for t, i in zip(teeth, ids):
                if i == 0 and self._edges >= SYNC_MIN_EDGES:
                    self.sync_s = float(t)
                    break
                self._edges += 1
        if self.sync_s is not None and self.phase_s is None:
            later = [float(c) for c in rec.cam_time_s if c > self.sync_s]
            if later:
                self.phase_s = later[0]

    def due(self, t_ctrl_s: float) -> bool:
        """Is the injection decided at the control point ``t_ctrl_s`` due? (Call once per control
        point, in order, after observing the records up to it.)"""
        if self.first_due_s is not None:
            return True
        if self.phase_s is None or t_ctrl_s <= self.phase_s:
            return False
        self._ctrl_after_phase += 1
        if self._ctrl_after_phase > PHASE_SLACK_FIRINGS:
            self.first_due_s = t_ctrl_s
            return True
        return False
