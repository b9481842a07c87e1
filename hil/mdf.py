"""MDF4 measurement files (ASAM MDF 4.10 through asammdf): traces with units, comments and
conversions.

* :func:`write_trace_mdf` writes named columns on one time base, each channel with its unit and
  comment; a raw quantity (a fixed-point value, a flag, an enumeration) is stored raw with its
  conversion (:func:`linear`, :func:`value_to_text`), so a reader gets both the raw and the
  physical value. Written whole or not at all (a temporary file in the same folder, renamed).
* :func:`read_trace_mdf` reads every channel back: physical values, raw values, unit, comment.

The bus log in MDF4 (ASAM bus logging, python-can's writer) and its decoding with the DBC are
in :mod:`hil.canbus.mf4`.

Times are seconds. A simulated run's file starts at the Unix epoch (:data:`SIMULATED_START`):
the times are simulation time from 0 s, and tools that add the header's start to them (python-can's
``MF4Reader``) give the same seconds as asammdf.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
from asammdf import MDF, Signal

from hil.files import write_atomic

__all__ = ["SIMULATED_START", "Measured", "check_target", "linear", "measured", "read_trace_mdf", "value_to_text",
           "write_trace_mdf"]

SIMULATED_START = datetime(1970, 1, 1, tzinfo=timezone.utc)  # t = 0 s of a simulated run
MDF_VERSION = "4.10"
_SUFFIX = ".mf4"


def linear(a: float, b: float = 0.0) -> dict:
    """A linear conversion, physical = ``a`` * raw + ``b`` (e.g. a Q15 value: ``linear(2**-15)``).

    Parameters
    ----------
    a : float
        The factor; finite and non-zero.
    b : float
        The offset; finite.

    Returns
    -------
    dict
        asammdf's conversion dictionary, for ``conversions`` of :func:`write_trace_mdf`.

    Raises
    ------
    ValueError
        ``a`` is zero or not finite, or ``b`` is not finite.
    """
    if not (np.isfinite(a) and np.isfinite(b)) or a == 0.0:
        raise ValueError(f"linear conversion a = {a}, b = {b}: a must be finite and non-zero, b finite")
    return {"a": float(a), "b": float(b)}


def value_to_text(names: Mapping[int, str], default: str = "") -> dict:
    """A value-to-text conversion: integer raw value -> name (``default`` for any other value).

    Parameters
    ----------
    names : mapping of int to str
        The named raw values (at least one).
    default : str
        The text of any other value.

    Returns
    -------
    dict
        asammdf's conversion dictionary, for ``conversions`` of :func:`write_trace_mdf`.

    Raises
    ------
    ValueError
        ``names`` is empty.
    """
    if not names:
        raise ValueError("a value-to-text conversion needs at least one value")
    conv: dict = {}
    for k, (value, text) in enumerate(sorted(names.items())):
        conv[f"val_{k}"] = int(value)
        conv[f"text_{k}"] = str(text).encode("utf-8")
    conv["default_addr"] = default.encode("utf-8")  # asammdf's key for the default text
    return conv


@dataclass(frozen=True)
class Measured:
    """One channel read back from an MDF4 file.

    Attributes
    ----------
    values : numpy.ndarray
        Physical values (the conversion applied; a value-to-text channel gives ``str``).
    raw : numpy.ndarray
        The stored values (equal to ``values`` for a channel without a conversion).
    timestamps : numpy.ndarray
        Seconds (from the file's start time).
    unit, comment : str
    """

    values: np.ndarray
    raw: np.ndarray
    timestamps: np.ndarray
    unit: str
    comment: str


def check_target(path: Path) -> None:
    """Refuse a path that is not ``*.mf4`` in an existing folder.

    Parameters
    ----------
    path : Path
        The MDF4 file to be written.

    Raises
    ------
    ValueError
        The suffix is not ``.mf4``.
    OSError
        Its folder is missing (FileNotFoundError) or not a folder (NotADirectoryError).
    """
    if path.suffix.lower() != _SUFFIX:
        raise ValueError(f"MDF4 file {path}: suffix {path.suffix!r} is not {_SUFFIX}")
    folder = path.parent
    if not folder.exists():
        raise FileNotFoundError(2, "cannot write the MDF4 file: its folder does not exist", str(folder))
    if not folder.is_dir():
        raise NotADirectoryError(20, "cannot write the MDF4 file: not a folder", str(folder))


def _names(what: str, given: Iterable[str], columns: Mapping) -> None:
    unknown = sorted(set(given) - set(columns))
    if unknown:
        raise ValueError(f"{what} for unknown columns {unknown}; the columns are {sorted(columns)}")


def write_trace_mdf(path: str | Path, columns: Mapping[str, np.ndarray], *, time_s: np.ndarray,
                    units: Mapping[str, str], comments: Mapping[str, str] | None = None,
                    conversions: Mapping[str, dict] | None = None, comment: str = "", time_comment: str = "",
                    start_time: datetime | None = None) -> Path:
    """Write columns on one time base as one MDF4 (4.10) file, atomically.

    Parameters
    ----------
    path : str or Path
        ``*.mf4``, in an existing folder.
    columns : mapping of str to numpy.ndarray
        Channel name -> samples (1-D, numeric or bool, one per time). Without a conversion the
        samples are physical; with one they are the raw values it converts.
    time_s : numpy.ndarray
        The time base, s: finite and non-decreasing, one per sample.
    units : mapping of str to str
        The physical unit of every column ("" for none); a column without one is refused.
    comments : mapping of str to str, optional
        What each channel is (missing: "").
    conversions : mapping of str to dict, optional
        Raw -> physical per column: :func:`linear` or :func:`value_to_text` (asammdf's
        conversion dictionaries); a value-to-text conversion needs integer or bool samples.
    comment : str
        The file's comment (what was measured).
    time_comment : str
        The time channel's comment.
    start_time : datetime, optional
        The time of t = 0 s; default :data:`SIMULATED_START` (simulated time).

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    ValueError
        A wrong suffix, column, unit, comment or conversion (before anything is written).
    OSError
        The folder is missing (FileNotFoundError), not a folder, or not writable; nothing is left
        behind (an existing file at ``path`` is unchanged).
    """
    path = Path(path)
    check_target(path)
    signals = _signals(path, columns, np.asarray(time_s, dtype=np.float64), units, dict(comments or {}),
                       dict(conversions or {}))
    mdf = MDF(version=MDF_VERSION)
    try:
        mdf.header.start_time = start_time if start_time is not None else SIMULATED_START
        mdf.header.comment = comment
        mdf.append(signals, comment=comment, common_timebase=True)
        mdf.groups[0].channels[0].comment = time_comment  # the master channel ("time", s)

        def save(tmp: str) -> None:
            with open(tmp, "wb") as f:  # a file object: asammdf would change a path's suffix to .mf4
                mdf.save(f, overwrite=True, compression=2)

        try:
            return write_atomic(path, save)
        except OSError as exc:
            raise type(exc)(exc.errno, f"cannot write the MDF4 file: {exc.strerror}", str(path)) from exc
    finally:
        mdf.close()


def _signals(path: Path, columns: Mapping[str, np.ndarray], t: np.ndarray, units: Mapping[str, str],
             comments: Mapping[str, str], conversions: Mapping[str, dict]) -> list[Signal]:
    """The columns as asammdf signals on the time base ``t``, every argument of
    :func:`write_trace_mdf` checked first (ValueError naming the file and what is wrong)."""
    if t.ndim != 1 or not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0):
        raise ValueError(f"MDF4 file {path}: time_s must be 1-D, finite and non-decreasing")
    if not columns:
        raise ValueError(f"MDF4 file {path}: no columns")
    missing = sorted(set(columns) - set(units))
    if missing:
        raise ValueError(f"MDF4 file {path}: no unit for columns {missing} (give '' for none)")
    for what, given in (("units", units), ("comments", comments), ("conversions", conversions)):
        _names(f"MDF4 file {path}: {what}", given, columns)
    signals = []
    for name, samples in columns.items():
        a = np.asarray(samples)
        if not isinstance(name, str) or not name or name == "time":
            raise ValueError(f"MDF4 file {path}: column name {name!r} must be a non-empty string other than 'time'")
        if a.shape != t.shape or a.dtype.kind not in "biuf":
            raise ValueError(f"MDF4 file {path}: column {name!r} must be {t.size} numbers (has shape {a.shape}, "
                             f"dtype {a.dtype})")
        conv = conversions.get(name)
        if conv is not None and "val_0" in conv and a.dtype.kind not in "biu":
            raise ValueError(f"MDF4 file {path}: column {name!r}: a value-to-text conversion needs integer samples")
        signals.append(Signal(a.astype(np.uint8) if a.dtype.kind == "b" else a, t, name=name,
                              unit=str(units[name]), comment=str(comments.get(name, "")),
                              conversion=dict(conv) if conv else None))  # a copy: asammdf adds keys
    return signals


def measured(sig: Signal) -> Measured:
    """An asammdf signal (read raw) as :class:`Measured`.

    Parameters
    ----------
    sig : asammdf.Signal
        A signal read with ``raw=True``.

    Returns
    -------
    Measured
        Its physical and raw values, time stamps, unit and comment.
    """
    phys = sig.physical()
    values = phys.samples
    if values.dtype.kind == "S":  # value-to-text
        values = np.char.decode(values, "utf-8")
    return Measured(values, sig.samples, sig.timestamps, sig.unit or "", sig.comment or "")


def read_trace_mdf(path: str | Path) -> dict[str, Measured]:
    """Every channel of an MDF4 file but the time channels, by name (see :class:`Measured`).

    Parameters
    ----------
    path : str or Path
        The MDF4 file.

    Returns
    -------
    dict of str to Measured
        Channel name -> its values, raw values, time stamps, unit and comment.

    Raises
    ------
    ValueError
        Two channels of the file have the same name.
    asammdf.blocks.utils.MdfException
        The file is missing or not an MDF file (asammdf's message names it).
    """
    out: dict[str, Measured] = {}
    with MDF(path) as mdf:
        for gi, group in enumerate(mdf.groups):
            master = mdf.masters_db.get(gi)
            for ci, ch in enumerate(group.channels):
                if ci == master:
                    continue
                if ch.name in out:
                    raise ValueError(f"MDF4 file {path}: channel {ch.name!r} occurs more than once")
                out[ch.name] = measured(mdf.get(ch.name, gi, ci, raw=True))
    return out
