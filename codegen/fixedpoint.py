"""Fixed-point formats from proven ranges, quantisation, and the error bound of the quantised law.

A value ``v`` in format Qf is the int32 ``round(v * 2^f)``. A format is chosen from the largest
magnitude the value can take over the operating envelope: the fewest integer bits that hold it
(plus one guard bit), the rest fractional. Generation refuses a value that would need more than
31 bits, or that would keep fewer than ``MIN_FRACTION_BITS`` fractional bits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

MIN_FRACTION_BITS = 8
INT32_MAX = 2**31 - 1


class FormatError(ValueError):
    """A value cannot be represented in int32 fixed point with the required resolution."""


@dataclass(frozen=True)
class QFormat:
    """A signed int32 format with ``frac`` fractional bits, proven to hold ``bound``.

    Parameters
    ----------
    name : str
        The value's name in the render context (``DG_F_<NAME>`` in the C).
    frac : int
        Fraction bits: a raw integer r stands for r x 2^-frac.
    bound : float
        The largest magnitude proven for the value, in ``unit``.
    unit : str
        The physical unit (empty for a ratio).
    """

    name: str
    frac: int
    bound: float  # largest magnitude proven for the value
    unit: str = ""

    @property
    def lsb(self) -> float:
        """One raw step, in the value's unit (2^-frac)."""
        return 2.0**-self.frac

    @property
    def max_value(self) -> float:
        """The largest value the int32 holds, in the value's unit (INT32_MAX x 2^-frac)."""
        return INT32_MAX / 2.0**self.frac

    def quantise(self, value: float) -> int:
        """``value`` in this format: ``round(value x 2^frac)``.

        Parameters
        ----------
        value : float
            The physical value.

        Returns
        -------
        int

        Raises
        ------
        FormatError
            When it overflows int32.
        """
        q = int(round(value * 2.0**self.frac))
        if abs(q) > INT32_MAX:
            raise FormatError(f"{self.name} = {value!r} overflows Q{self.frac} (largest {self.max_value:.6g} {self.unit})")
        return q

    def quantise_all(self, values) -> list[int]:
        """Every value of ``values`` (any shape, flattened) in this format.

        Parameters
        ----------
        values : array_like
            The physical values.

        Returns
        -------
        list of int

        Raises
        ------
        FormatError
            When one overflows int32.
        """
        return [self.quantise(float(v)) for v in np.ravel(values)]


def choose(name: str, bound: float, *, unit: str = "", guard_bits: int = 1) -> QFormat:
    """The format with the most fractional bits that holds ``bound`` with ``guard_bits`` spare.

    Parameters
    ----------
    name : str
        What the value is, for messages.
    bound : float
        The largest magnitude proven for it.
    unit : str, keyword-only
        Its unit.
    guard_bits : int, keyword-only
        Integer bits kept spare above the bound.

    Returns
    -------
    QFormat

    Raises
    ------
    FormatError
        A bound that is not finite, or that leaves fewer than ``MIN_FRACTION_BITS`` fractional bits.
    """
    if not math.isfinite(bound) or bound < 0:
        raise FormatError(f"{name}: the range bound {bound!r} is not a finite magnitude")
    int_bits = max(0, math.ceil(math.log2(bound))) if bound > 1.0 else 0
    frac = 31 - int_bits - guard_bits
    if frac < MIN_FRACTION_BITS:
        raise FormatError(
            f"{name}: range +/-{bound:.6g} {unit} leaves {frac} fractional bits in int32 (need >= {MIN_FRACTION_BITS}); "
            "narrow the envelope or the design"
        )
    return QFormat(name, min(frac, 30), bound, unit)


def quantisation_error(fmt: QFormat, values) -> float:
    """Largest |value - quantised value| over ``values``."""
    v = np.asarray(values, dtype=float).ravel()
    q = np.round(v * 2.0**fmt.frac) / 2.0**fmt.frac
    return float(np.max(np.abs(v - q))) if v.size else 0.0
