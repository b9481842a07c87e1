"""How a signal's raw value relates to the firmware's integer units: the DBC's scale as a shift
(a power of two) or as an integer factor, so that the C reads generated macros instead of
restating a scale (``codegen.can_c`` renders them into ``dg_can_map.h``).

A scale the firmware cannot use exactly (not a power of two where it shifts, not an integer
ratio where it multiplies, a non-zero offset) is a :class:`ScaleError` naming the signal and
what would fit.
"""

from __future__ import annotations

import math

from cantools.database.can import Database, Signal

from .database import _message

__all__ = ["MAX_FRAC", "ScaleError", "raw_per_unit", "scale_frac", "units_per_raw"]

MAX_FRAC = 31  # a raw value is at most an int32's worth of fractional bits


class ScaleError(ValueError):
    """A signal's scale or offset is not one the firmware can use exactly (the message names it)."""


def _signal(frame: str, signal: str, db: Database | None) -> Signal:
    message = _message(frame, db)
    try:
        sig = message.get_signal_by_name(signal)
    except KeyError:
        raise KeyError(f"frame {frame} has no signal {signal!r} in the CAN database") from None
    if sig.offset != 0:
        raise ScaleError(f"{frame}.{signal} has offset {sig.offset:g}: the firmware converts only signals without "
                         "an offset; make it 0 in the DBC")
    return sig


def scale_frac(frame: str, signal: str, db: Database | None = None) -> int:
    """The fractional bits of a signal's raw value: ``n`` with scale ``== 2**-n``.

    The firmware moves such a value into or out of a Q format by a shift (e.g. TargetSpeed in
    0.125 r/min: 3, so a raw value becomes Q ``F_X`` by ``<< (F_X - 3)``).

    Parameters
    ----------
    frame, signal : str
        Frame and signal names in the DBC.
    db : cantools.database.can.Database, optional
        Default the bench's DBC.

    Returns
    -------
    int
        ``n`` in ``[0, MAX_FRAC]``.

    Raises
    ------
    ScaleError
        If the scale is not ``2**-n`` for such an ``n`` or the offset is not 0.
    KeyError
        For an unknown frame or signal.
    """
    sig = _signal(frame, signal, db)
    scale = float(sig.scale)
    n = -math.log2(scale) if scale > 0.0 else math.nan
    if not (math.isfinite(n) and n == round(n) and 0 <= n <= MAX_FRAC):
        raise ScaleError(f"{frame}.{signal} has scale {scale:g}: the firmware shifts it into a fixed-point format, "
                         f"so it must be a power of two 2^-n with 0 <= n <= {MAX_FRAC} (e.g. 0.125)")
    return int(round(n))


def units_per_raw(frame: str, signal: str, units_per_dbc_unit: float = 1.0, db: Database | None = None) -> int:
    """How many of the firmware's units one raw step of a signal is (it multiplies a received value).

    E.g. BoostPressure in 0.01 kPa, held by the firmware in Pa (1000 per kPa): 10.

    Parameters
    ----------
    frame, signal : str
        Frame and signal names in the DBC.
    units_per_dbc_unit : float
        The firmware's units in one of the DBC's (the signal's ``unit``).
    db : cantools.database.can.Database, optional
        Default the bench's DBC.

    Returns
    -------
    int
        ``scale * units_per_dbc_unit``, a positive integer.

    Raises
    ------
    ScaleError
        If that is not a positive integer or the offset is not 0.
    KeyError
        For an unknown frame or signal.
    """
    sig = _signal(frame, signal, db)
    return _integer(float(sig.scale) * units_per_dbc_unit, f"{frame}.{signal}", sig, "units per raw step")


def raw_per_unit(frame: str, signal: str, units_per_dbc_unit: float = 1.0, db: Database | None = None) -> int:
    """How many raw steps of a signal one of the firmware's units is (it multiplies a value it sends).

    E.g. FuelMass in 0.01 mg, held in mg: 100; SOI in 0.1 deg, held in 0.1 deg (10 per deg): 1.

    Parameters
    ----------
    frame, signal : str
        Frame and signal names in the DBC.
    units_per_dbc_unit : float
        The firmware's units in one of the DBC's (the signal's ``unit``).
    db : cantools.database.can.Database, optional
        Default the bench's DBC.

    Returns
    -------
    int
        ``1 / (scale * units_per_dbc_unit)``, a positive integer.

    Raises
    ------
    ScaleError
        If that is not a positive integer or the offset is not 0.
    KeyError
        For an unknown frame or signal.
    """
    sig = _signal(frame, signal, db)
    return _integer(1.0 / (float(sig.scale) * units_per_dbc_unit), f"{frame}.{signal}", sig, "raw steps per unit")


def _integer(ratio: float, where: str, sig: Signal, what: str) -> int:
    n = round(ratio)
    if not (n >= 1 and math.isclose(ratio, n, rel_tol=1e-9, abs_tol=0.0)):
        raise ScaleError(f"{where} has scale {sig.scale:g}: {ratio:.6g} {what} is not a positive integer, which "
                         "the firmware's integer conversion needs; choose a scale that divides the firmware's unit")
    return int(n)
