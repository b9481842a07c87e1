"""The type test's criteria on one trace: pure functions of time and speed arrays and the event time.

Readings (stated in the report, :data:`READINGS`):

- **speed**: the criteria read the cycle mean of the measured per-firing speed (a moving mean over
  one working cycle, six firings: :func:`hil.loop.metrics.cycle_mean`, as the study's metrics and
  the verdict's band use), which removes the cylinder-to-cylinder scatter that an alternator's
  frequency does not show; the overspeed reads the plant's true per-firing speed, unaveraged (the
  verdict's overspeed reading). The runner applies those; the functions here take any array.
- **initial and final speed**: the mean speed over a window before the event, and over the last
  ``window_s`` of the trace.
- **transient speed change**: the largest drop below the initial speed after an application (the
  largest rise above it after a rejection), in % of rated speed.
- **recovery time**: from the event until the speed enters, and then stays in, the band of
  +/- ``band_pct`` % of rated speed centred on the FINAL steady speed (inf if it is outside at the end).
- **steady-state band**: peak to peak (max - min) of the speed over the final window, in % of rated
  speed (the envelope width of ISO 8528-5's steady-state band; a +/-x % band is 2x % wide).
- **overspeed**: the largest speed after the event stays below ``factor`` x rated speed.
"""

from __future__ import annotations

import math

import numpy as np

READINGS = {
    "speed": "cycle mean of the measured per-firing speed (moving mean over one working cycle, six firings, "
             "hil.loop.metrics.cycle_mean); the overspeed reads the plant's true per-firing speed, unaveraged",
    "transient": "largest drop below (application) or rise above (rejection) the initial steady speed (mean over "
                 "the second before the event) after the event, in % of rated speed",
    "recovery": "time from the event until the speed enters and then stays in +/- band % of rated speed around "
                "the FINAL steady speed (mean over the last window of the trace); inf if outside at the end",
    "steady": "peak to peak (max - min) of the speed over the final window, in % of rated speed "
              "(ISO 8528-5's envelope width: a +/-1 % band is 2 % wide)",
    "overspeed": "largest true speed after the event below limits.overspeed_factor x rated speed "
                 "(controllers/design.toml, the firmware's fuel cut)",
}


def _window(t: np.ndarray, x: np.ndarray, t0: float, t1: float) -> np.ndarray:
    sel = (t >= t0) & (t < t1)
    if not sel.any():
        raise ValueError(f"no samples in [{t0:g}, {t1:g}) s")
    return x[sel]


def initial_speed(t, x, t_event: float, *, window_s: float = 1.0) -> float:
    """Mean speed over ``window_s`` before the event (the whole pre-event part if shorter)."""
    t, x = np.asarray(t, float), np.asarray(x, float)
    return float(np.mean(_window(t, x, max(float(t[0]), t_event - window_s), t_event)))


def final_speed(t, x, *, window_s: float = 3.0) -> float:
    """Mean speed over the last ``window_s`` of the trace: the final steady speed."""
    t, x = np.asarray(t, float), np.asarray(x, float)
    return float(np.mean(_window(t, x, float(t[-1]) - window_s, math.inf)))


def transient_pct(t, x, t_event: float, rated_rpm: float, *, kind: str, window_s: float = 1.0) -> float:
    """Largest transient speed change after the event in % of rated speed, positive in the event's
    direction: the drop below the initial speed for ``kind="application"``, the rise above it for
    ``"rejection"`` (0 if the speed never moves that way)."""
    if kind not in ("application", "rejection"):
        raise ValueError(f"kind = {kind!r}; allowed: application, rejection")
    t, x = np.asarray(t, float), np.asarray(x, float)
    x0 = initial_speed(t, x, t_event, window_s=window_s)
    after = _window(t, x, t_event, math.inf)
    dev = (x0 - after.min()) if kind == "application" else (after.max() - x0)
    return max(0.0, float(dev)) / rated_rpm * 100.0


def recovery_s(t, x, t_event: float, rated_rpm: float, *, band_pct: float, final_rpm: float | None = None,
               window_s: float = 3.0) -> float:
    """Time from the event until the speed stays within +/- ``band_pct`` % of rated speed around the
    final steady speed (``final_rpm``, default :func:`final_speed`): 0 if it never leaves, inf if it
    is outside at the end of the trace."""
    t, x = np.asarray(t, float), np.asarray(x, float)
    xf = final_speed(t, x, window_s=window_s) if final_rpm is None else final_rpm
    sel = t >= t_event
    ts, xs = t[sel], x[sel]
    if ts.size == 0:
        raise ValueError(f"no samples after the event at {t_event:g} s")
    out = np.abs(xs - xf) > band_pct / 100.0 * rated_rpm
    if not out.any():
        return 0.0
    last = int(np.flatnonzero(out)[-1])
    if last == out.size - 1:
        return math.inf
    return float(ts[last + 1] - t_event)


def steady_band_pct(t, x, rated_rpm: float, *, window_s: float = 3.0) -> float:
    """Peak-to-peak speed over the last ``window_s`` of the trace, in % of rated speed."""
    t, x = np.asarray(t, float), np.asarray(x, float)
    w = _window(t, x, float(t[-1]) - window_s, math.inf)
    return float(np.ptp(w)) / rated_rpm * 100.0


def peak_ratio(t, x, t_event: float, rated_rpm: float) -> float:
    """Largest speed after the event as a multiple of rated speed (for the overspeed criterion)."""
    t, x = np.asarray(t, float), np.asarray(x, float)
    return float(_window(t, x, t_event, math.inf).max()) / rated_rpm


def overspeed_ok(t, x, t_event: float, rated_rpm: float, *, factor: float) -> bool:
    """True if the speed after the event never reaches ``factor`` x rated speed."""
    return peak_ratio(t, x, t_event, rated_rpm) < factor
