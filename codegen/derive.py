"""The calibration values the firmware derives again after every change (``dg_cal_derive``,
firmware/src/dg_cal.c), computed here in the same integers so that the page codegen renders is the
one the firmware would derive: the rows of :mod:`codegen.calrows` whose rule is ``"derived"`` (and
the overspeed trip's margin they start from).
"""

from __future__ import annotations

import math

from .fixedpoint import FormatError, QFormat


def requant_int(q: int, frac: int, fmt: QFormat) -> int:
    """A quantised value moved to ``fmt`` as the firmware's dg_requant would (rounding to nearest,
    ties toward +infinity), so that a constant codegen precomputes equals the one the firmware
    used to derive. Raises FormatError when it does not fit."""
    s = frac - fmt.frac
    v = ((q + (1 << (s - 1))) >> s) if s > 0 else (q << -s)
    if abs(v) > 2**31 - 1:
        raise FormatError(f"{fmt.name}: {q} in Q{frac} overflows Q{fmt.frac}")
    return v


def inv_k_h(k_h_q: int, f_cd: int, f_ikh: int) -> int:
    """1/k_h in Q ``f_ikh`` from k_h quantised in Q ``f_cd``, as the firmware derives it after a
    calibration change (``dg_cal_derive``): round(2^(f_ikh + f_cd) / k_h), exact in integers."""
    if k_h_q <= 0:
        raise FormatError(f"observer k_h quantises to {k_h_q}: it must be positive")
    return (2**(f_ikh + f_cd) + k_h_q // 2) // k_h_q


def trip_period_us(overspeed_q: int, teeth: int, f_x: int) -> int:
    """The tooth period of the overspeed trip in us, from overspeed_x quantised in Q ``f_x``, as the
    firmware derives it after a calibration change (``dg_cal_derive``): the period of one tooth at
    that speed, 60e6 / (teeth x rpm), rounded up (an integer period below it is a tooth faster than
    the trip speed), exact in integers as floor(floor((60e6 2^f_x - 1) / teeth) / x) + 1."""
    if overspeed_q <= 0 or teeth <= 0:
        raise FormatError(f"overspeed_x quantises to {overspeed_q} on a wheel of {teeth} teeth: both must be positive")
    return ((60_000_000 << f_x) - 1) // teeth // overspeed_q + 1


def trip_rpm_per_mg(c_per_mg: list[float], h_s: float) -> int:
    """The overspeed trip's margin per mg of fuel already commanded, r/min per mg in Q20, rounded up:
    the speed one firing of that fuel adds, from the identified models' largest C (r/min/s per mg,
    the acceleration per mg of fuel) over one firing's time ``h_s`` at the lowest overspeed limit
    the range allows (the longest such firing). Raises FormatError when it does not fit the firmware's
    derivation (below 2^23 in Q20)."""
    a = max(float(c) for c in c_per_mg) * h_s
    q = math.ceil(a * 2**20)
    if not 0 <= q < 2**23:
        raise FormatError(f"the overspeed trip's margin {a:.4g} r/min per mg of fuel does not fit Q20 below 2^23")
    return q


def trip_us_per_mg(trip_period: int, trip_rpm_q20: int, overspeed_q: int, f_x: int) -> int:
    """How much the trip's tooth period grows per mg of fuel already commanded, us per mg in Q20, as
    the firmware derives it (``dg_cal_derive``): the period of overspeed_x times the margin per mg over
    that speed (the first-order change of 60e6 / (teeth n) at n = overspeed_x, floored),
    floor(trip_period x trip_rpm_per_mg x 2^f_x / overspeed_x)."""
    return (trip_period * trip_rpm_q20 << f_x) // overspeed_q


def trip_margin_x(trip_rpm_q20: int, u_max_q: int, f_u: int, f_x: int) -> int:
    """One firing's speed rise at u_max in Q ``f_x`` r/min, rounded up, as the firmware derives it
    (``dg_cal_derive``): ceil(trip_rpm_per_mg x u_max / 2^(20 + f_u - f_x))."""
    s = 20 + f_u - f_x
    return -((-trip_rpm_q20 * u_max_q) >> s) if s >= 0 else trip_rpm_q20 * u_max_q << -s
