"""Metrics of one closed-loop run (paper §IV-A comparisons).

Speeds are per-firing measurements; where a metric compares against a step, the speed is first
averaged over one working cycle (six firings, a moving mean), which removes the
cylinder-to-cylinder scatter that no governor acts on (its size is what ``fluct_*`` report).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from hil.loop.record import Run

BAND = 0.01  # settling band: +/-1 % of the reference
FIRINGS_PER_CYCLE = 6


def cycle_mean(x: np.ndarray) -> np.ndarray:
    """Moving mean over one working cycle (centred where possible; shorter at the ends)."""
    k = FIRINGS_PER_CYCLE
    x = np.asarray(x)
    c = np.cumsum(np.concatenate(([0.0], x)))
    i = np.arange(x.size)
    lo, hi = np.maximum(0, i - k // 2), np.minimum(x.size, i - k // 2 + k)
    return ((c[hi] - c[lo]) / (hi - lo)).astype(np.result_type(x, float), copy=False)


@dataclass(frozen=True)
class Metrics:
    controller: str
    scenario: str
    iae_rpm_s: float  # integral of |reference - speed| over the closed-loop part
    overshoot_pct: float  # largest overshoot past a telegraph step, % of that step
    settling_s: float  # longest time from a step's end of ramp (or a load change) into +/-1 % for good
    max_dev_rpm: float  # largest deviation after a load change
    recovery_s: float  # longest time after a load change back into +/-1 % for good
    fluct_std_rpm: float  # steady-state fluctuation: std of per-firing speed (last hold, or whole steady run)
    fluct_p2p_rpm: float
    fuel_g: float
    fuel_activity_mg: float  # mean |u(k) - u(k-1)| per firing over the closed-loop part (actuator wear, smoke)
    max_transient_pct: float  # largest |cycle-mean speed - reference| once first within the band, % of rated
    at_limit_pct: float  # share of closed-loop steps where the limiter cut the command
    compute_us_mean: float
    compute_us_max: float

    def to_dict(self) -> dict:
        return asdict(self)


def _time_to_band(t, x, ref, t0, t1) -> float:
    """Time after t0 until |x - ref| stays within the band up to t1 (inf if never)."""
    sel = (t >= t0) & (t < t1)
    if not sel.any():
        return float("nan")
    out = np.abs(x[sel] - ref[sel]) > BAND * ref[sel]
    if not out.any():
        return 0.0
    last = np.flatnonzero(out)[-1]
    if last == out.size - 1:
        return float("inf")
    return float(t[sel][last + 1] - t0)


def firing_dt_s(t_s) -> np.ndarray:
    """Each firing's time since the firing before, s (0 for the first): the weight of a firing in the
    IAE and its windowed forms (:mod:`hil.study.bound`)."""
    t = np.asarray(t_s)
    return np.diff(np.concatenate((t[:1], t)))


def iae_rpm_s(run) -> float:
    """IAE over the closed-loop part of ``run``, r/min s: |reference - speed| summed over the
    closed-loop firings, each for the time since the firing before (NaN for an empty record)."""
    t = np.asarray(run.t_s)
    if t.size == 0:
        return float("nan")
    cl = np.asarray(run.closed_loop, dtype=bool)
    dt = firing_dt_s(t)
    return float(np.sum(np.abs(run.ref_rpm - run.speed_rpm)[cl] * dt[cl]))


def fuel_activity_mg(u_mg: np.ndarray, closed_loop: np.ndarray) -> float:
    """Mean |u(k) - u(k-1)| per firing over the consecutive closed-loop firings (mg): how hard the
    governor works the rack (wear, smoke); NaN without two closed-loop firings in a row."""
    u = np.asarray(u_mg, dtype=float)
    cl = np.asarray(closed_loop, dtype=bool)
    both = cl[1:] & cl[:-1]
    return float(np.mean(np.abs(np.diff(u))[both])) if both.any() else float("nan")


def max_transient_pct(xm: np.ndarray, ref: np.ndarray, closed_loop: np.ndarray, rated_rpm: float) -> float:
    """The largest transient speed change: max |cycle-mean speed - reference| in % of rated speed,
    over the closed-loop firings from the first one within the settling band of its reference (a
    start's run-up to idle is not a transient); NaN if never within it."""
    xm, ref = np.asarray(xm, dtype=float), np.asarray(ref, dtype=float)
    inside = np.asarray(closed_loop, dtype=bool) & (np.abs(xm - ref) <= BAND * ref)
    if not inside.any():
        return float("nan")
    k0 = int(np.argmax(inside))
    sel = np.asarray(closed_loop, dtype=bool)[k0:]
    return float(np.max(np.abs(xm[k0:] - ref[k0:])[sel]) / rated_rpm * 100.0)


def compute(run: Run) -> Metrics:
    sc = run.scenario
    t, x, ref = run.t_s, run.speed_rpm, run.ref_rpm
    if t.size == 0:  # a run that ended before its first firing was logged (its verdict says why)
        nan = float("nan")
        return Metrics(run.controller, sc.name, nan, nan, nan, nan, nan, nan, nan, 0.0, nan, nan, nan, 0.0, 0.0)
    cl = run.closed_loop
    xm = cycle_mean(x)
    iae = iae_rpm_s(run)
    # telegraph steps: overshoot and settling from the end of each ramp
    overs, settles = [0.0], []
    ts, rs = sc.telegraph.breakpoints
    prev = sc.telegraph.initial_rpm
    cmds = list(sc.telegraph.commands)
    for i, (t_cmd, target) in enumerate(cmds):
        t_next = cmds[i + 1][0] if i + 1 < len(cmds) else sc.duration_s
        step = target - prev
        if step:
            t_end = t_cmd + abs(step) / sc.telegraph.ramp_rpm_per_s
            sel = (t > t_cmd) & (t < t_next) & cl
            if sel.any():
                overs.append(max(0.0, float(np.max(np.sign(step) * (xm[sel] - target)))) / abs(step) * 100.0)
            settles.append(_time_to_band(t, xm, ref, t_end, t_next))
        prev = target
    if sc.start_from_rest:  # the start: overshoot past idle and settling from closed-loop entry
        sel = cl
        if sel.any():
            idle = sc.telegraph.initial_rpm
            overs.append(max(0.0, float(np.max(xm[sel] - idle))) / idle * 100.0)
            settles.append(_time_to_band(t, xm, ref, float(t[cl][0]), sc.duration_s))
    # load changes: torque steps, engagement, electrical steps (plant.scenarios: change_times_s); periodic start
    changes = list(sc.load.change_times_s)
    devs, recs = [0.0], []
    for i, tc in enumerate(sorted(changes)):
        later = [c for c in sorted(changes) if c > tc]
        t_next = later[0] if later else sc.duration_s
        sel = (t >= tc) & (t < t_next)
        if sel.any():
            devs.append(float(np.max(np.abs(xm[sel] - ref[sel]))))
            recs.append(_time_to_band(t, xm, ref, tc, t_next))
    if sc.load.periodic_fraction:
        sel = t >= sc.load.periodic_start_s
        if sel.any():  # a run that ends before the sea starts has no deviation from it
            devs.append(float(np.max(np.abs(xm[sel] - ref[sel]))))
    # steady-state fluctuation: the last 3 s before the end or the next event
    t_quiet_end = sc.duration_s
    t_quiet_start = max(t_quiet_end - 3.0, float(t[cl][0]) if cl.any() else 0.0)
    sel = (t >= t_quiet_start) & (t < t_quiet_end)
    fl = x[sel]
    limited = (run.u_cmd_mg != run.u_mg) & cl
    activity = fuel_activity_mg(run.u_mg, cl)
    transient = max_transient_pct(xm, ref, cl, run.timeline.rated_rpm if run.timeline is not None else float(ref.max()))
    ct = run.compute_s[cl] * 1e6
    finite = [s for s in settles if np.isfinite(s)]
    return Metrics(
        controller=run.controller, scenario=sc.name, iae_rpm_s=iae, overshoot_pct=max(overs),
        settling_s=max(settles) if settles and len(finite) == len(settles) else (float("inf") if settles else 0.0),
        max_dev_rpm=max(devs), recovery_s=max(recs) if recs else 0.0,
        fluct_std_rpm=float(np.std(fl)) if fl.size else float("nan"),
        fluct_p2p_rpm=float(np.ptp(fl)) if fl.size else float("nan"),
        fuel_g=float(np.sum(run.u_mg) * 1e-3), fuel_activity_mg=activity, max_transient_pct=transient,
        at_limit_pct=float(limited.sum() / max(cl.sum(), 1) * 100.0),
        compute_us_mean=float(ct.mean()) if ct.size else 0.0, compute_us_max=float(ct.max()) if ct.size else 0.0,
    )
