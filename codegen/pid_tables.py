"""The PI gain schedules of the firmware, as codegen renders them: PID-GS's ``dg_pid_sched[]`` and
PID-W's ``dg_pidw_sched[]`` with its window (the formats of gains, slopes and the shaped error).
Computed here in plain numbers; ``generate.py`` puts them into the render context.
"""

from __future__ import annotations

import math
from dataclasses import asdict

from controllers.design import Design

from .fixedpoint import FormatError, QFormat, choose


def _coef(name: str, values, unit: str) -> QFormat:
    return choose(name, max((abs(float(v)) for v in values), default=0.0), unit=unit)


def _slope_format(name: str, slopes, x_fmt: QFormat, gain_fmt: QFormat, unit: str) -> QFormat:
    """The format of a gain's slope per r/min: |slope| < 2^30 in it (one guard bit), with more
    than the 30 fractional bits :func:`choose` stops at (slopes are small numbers: a gain's change
    over hundreds of r/min), at most 62 - F_X (the product with a speed difference in Q F_X is
    then moved to the gain's format by a right shift) and at least the gain's own."""
    bound = max((abs(v) for v in slopes), default=0.0)
    frac = 30 - max(-32, math.ceil(math.log2(bound))) if bound > 0.0 else 62 - x_fmt.frac
    frac = max(gain_fmt.frac - x_fmt.frac, min(frac, 62 - x_fmt.frac))
    if bound * 2.0**frac >= 2.0**30:
        raise FormatError(f"{name}: {bound:.6g} {unit} does not fit int32 beside the speed format Q{x_fmt.frac}")
    return QFormat(name, frac, bound, unit)


def _pid_schedule(design: Design, x_fmt: QFormat, kp_fmt: QFormat, ki_fmt: QFormat, gains=None,
                  law: str = "PID-GS") -> dict:
    """The gain-scheduled PI (PID-GS) as the firmware interpolates it (``dg_law_pid.c``): per
    reference speed s_j (``speed_x``, Q F_X) its K_p (Q F_KP) and K_i = K_p / T_i (Q F_KI), and
    the slopes of the segment [s_j, s_j+1) from the quantised end gains, K_p per r/min (Q F_KPS)
    and K_i per r/min (Q F_KIS), 0 for the last speed (held above it; below s_0 the first set is
    held). The firmware forms g_j + slope_j (r - s_j): one multiplication per gain, no division.

    Scaling and overflow: 0 <= r - s_j < s_j+1 - s_j < 2^31 (Q F_X) and |slope| < 2^31 in its
    format: the product is below 2^62; the sum lies between the segment's end gains within the
    slope's rounding times the span (a fraction of an LSB of the gain's format), inside the gain's
    format, which keeps a guard bit; the firmware still saturates it. Raises FormatError.

    ``gains`` (default the design's ``pid_schedule``) and ``law`` (the formats' names): PID-W's
    schedule is made by the same rule (:func:`_pid_window`)."""
    gains = design.pid_schedule if gains is None else gains
    speeds = design.params.speeds_rpm
    sx = [x_fmt.quantise(s) for s in speeds]
    kp = [kp_fmt.quantise(g.kp) for g in gains]
    ki = [ki_fmt.quantise(g.kp / g.ti_s) for g in gains]
    span = [(b - a) / 2.0**x_fmt.frac for a, b in zip(sx, sx[1:])]  # r/min, of the quantised speeds
    d_kp = [(b - a) / 2.0**kp_fmt.frac / w for a, b, w in zip(kp, kp[1:], span)] + [0.0]
    d_ki = [(b - a) / 2.0**ki_fmt.frac / w for a, b, w in zip(ki, ki[1:], span)] + [0.0]
    kps_fmt = _slope_format(f"{law} kp slope", d_kp, x_fmt, kp_fmt, "mg per (r/min)^2")
    kis_fmt = _slope_format(f"{law} ki slope", d_ki, x_fmt, ki_fmt, "mg per (r/min)^2 s")
    rows = [{"speed_rpm": s, "speed_x": x, "kp": p, "ki": i, "kp_slope": kps_fmt.quantise(a),
             "ki_slope": kis_fmt.quantise(b)}
            for s, x, p, i, a, b in zip(speeds, sx, kp, ki, d_kp, d_ki)]
    return {"rows": rows, "formats": {"KPS": asdict(kps_fmt), "KIS": asdict(kis_fmt)}}


# the largest gain ratio design.toml allows (controllers/config.py): the format of g - 1 holds it
GAIN_RATIO_MAX = 8.0


def pid_window_gains(design: Design) -> tuple:
    """The gain sets the firmware's PID-W runs: the design's ``pid_window_schedule``, else PID-GS's
    ``pid_schedule``, else the SIMC PI at every reference speed (as PID-GS runs without a schedule;
    the float PID-W refuses such a design, so no comparison mislabels it).

    Parameters
    ----------
    design : Design

    Returns
    -------
    tuple of PidGains
        One per reference speed.
    """
    if design.pid_window_schedule is not None:
        return tuple(design.pid_window_schedule)
    if design.pid_schedule is not None:
        return tuple(design.pid_schedule)
    return (design.pid,) * len(design.params.speeds_rpm)


def _pid_window(design: Design, x_fmt: QFormat) -> dict:
    """PID-W as the firmware runs it (``dg_law_pid_w.c``): its schedule (:func:`_pid_schedule`'s
    rule, on its own formats KPW, KIW, KPWS, KIWS, so that PID-W's gains never move the PID's and
    PID-GS's formats) and its window: w in Q F_EW (``window_x``) and g - 1 in Q F_GW (``gain_m1``).

    Scaling and overflow: the shaped error's format EW holds g x the speed format's bound
    (|e| <= X's bound: e = r - x of two speeds in 0 .. bound): |e_w| = w + g (|e| - w) <= g |e|, so
    |e_w| <= g x 3600 r/min with one guard bit; at g = 1 EW is X itself (e_w = e, no requantisation).
    g - 1 <= GAIN_RATIO_MAX - 1 = 7 in Q F_GW (Q27). Raises FormatError."""
    gains = pid_window_gains(design)
    win = design.window()
    kp_fmt = _coef("PID-W kp", [g.kp for g in gains], "mg per r/min")
    ki_fmt = _coef("PID-W kp/ti", [g.kp / g.ti_s for g in gains], "mg per r/min s")
    sched = _pid_schedule(design, x_fmt, kp_fmt, ki_fmt, gains=gains, law="PID-W")
    ew_fmt = choose("PID-W shaped error e_w", win.gain_ratio * x_fmt.bound, unit="r/min")
    gw_fmt = choose("PID-W gain ratio - 1", GAIN_RATIO_MAX - 1.0, unit="1")
    fmts = sched.pop("formats")
    formats = {"KPW": asdict(kp_fmt), "KIW": asdict(ki_fmt), "KPWS": fmts["KPS"], "KIWS": fmts["KIS"],
               "EW": asdict(ew_fmt), "GW": asdict(gw_fmt)}
    return {**sched, "window_rpm": win.window_rpm, "gain_ratio": win.gain_ratio,
            "window_x": ew_fmt.quantise(win.window_rpm), "gain_m1": gw_fmt.quantise(win.gain_ratio - 1.0),
            "tuned": design.pid_window_schedule is not None, "formats": formats}
