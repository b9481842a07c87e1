"""The record of a closed-loop run: one row per firing, in typed columns with names and units.

The one firing loop (:mod:`hil.loop.firing`) writes a row at every control point it resolves;
the columns are typed arrays (8 bytes a float, 1 byte a flag: a 3 600 s run at rated speed is
about 270 000 firings, under 30 MB), and a :class:`Recorder` can stream its rows to a CSV file
as they come (``stream=path``; with ``keep=False`` nothing is kept in memory). A finished run's
rows go to CSV (:func:`write_csv`) or to an MDF4 trace with units and conversions (:func:`write_mdf`).

A :class:`Run` is the finished record with what is not per firing (its timeline, counters and
verdict); its columns read as attributes (``run.speed_rpm``).
"""

from __future__ import annotations

import csv
from array import array
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterator

import numpy as np
from hil.files import write_text

if TYPE_CHECKING:
    from plant.scenarios import Scenario

    from hil.loop.verdict import Timeline, Verdict


@dataclass(frozen=True)
class Field:
    """One column: its name (with its unit in it), the unit, its type and what it is; a flag's
    ``states`` name its values 0 and 1 (the MDF4 trace's value-to-text conversion)."""

    name: str
    unit: str
    kind: str  # "f": float, "b": flag
    doc: str
    fmt: str = ".6g"  # how the CSV writes it
    states: tuple[str, ...] = ()


FIELDS: tuple[Field, ...] = (
    Field("t_s", "s", "f", "the control point (60 deg before the next TDC)", ".6f"),
    Field("speed_rpm", "r/min", "f", "measured speed x(k): the mean over the last 120 deg, as the ECU measures it", ".3f"),
    Field("true_speed_rpm", "r/min", "f", "the plant's mean speed over the same 120 deg", ".3f"),
    Field("ref_rpm", "r/min", "f", "the telegraph's reference at t_s", ".3f"),
    Field("u_cmd_mg", "mg", "f", "fuel the governor commanded for the next firing (before the limiter; NaN: not known)", ".3f"),
    Field("u_mg", "mg", "f", "fuel applied to that firing (0: no command in time)", ".3f"),
    Field("u_lmt_mg", "mg", "f", "the limiter's bound u_lmt (NaN: inside the firmware)", ".3f"),
    Field("closed_loop", "", "b", "the governor is in closed loop", states=("open loop", "closed loop")),
    Field("z2", "r/min/s", "f", "the observed disturbance z2 (NaN: none, e.g. PID)", ".1f"),
    Field("z1", "r/min", "f", "the observer's speed estimate z1 (NaN: not known)", ".3f"),
    Field("compute_s", "s", "f", "wall time of the governor's step on this machine (0: not measured)", ".3g"),
    Field("load_nm", "N m", "f", "the load torque at t_s", ".1f"),
    Field("h_s", "s", "f", "the step time h(k) the governor was given", ".7f"),
    Field("boost_pa", "Pa", "f", "the boost the limiter was given", ".0f"),
    Field("due", "", "b", "an injection was due this firing (hil.loop.verdict)", states=("not due", "due")),
    Field("applied", "", "b", "a command for this firing was applied in time", states=("not applied", "applied")),
)
FIELD_NAMES = tuple(f.name for f in FIELDS)
_BY_NAME = {f.name: f for f in FIELDS}


class Recorder:
    """Rows of :data:`FIELDS`, appended one firing at a time (:meth:`add`, every field by name).

    Parameters
    ----------
    stream : a CSV file to write every row to as it comes (header: ``name [unit]``); None: none
    keep : keep the rows in memory (:meth:`columns`); False with a stream bounds the memory
    """

    def __init__(self, *, stream: str | Path | None = None, keep: bool = True):
        self.keep = keep
        self._cols = {f.name: array("d" if f.kind == "f" else "b") for f in FIELDS}
        self._col_list = [self._cols[name] for name in FIELD_NAMES]
        self.rows = 0
        self._file = None
        self._writer = None
        if stream is not None:
            self._file = open(stream, "w", newline="", encoding="utf-8")  # noqa: SIM115 -- closed in close()
            self._writer = csv.writer(self._file, lineterminator="\n")
            self._writer.writerow([f"{f.name} [{f.unit}]" if f.unit else f.name for f in FIELDS])

    def add(self, **row: float | bool) -> None:
        """One firing: a value for every field of :data:`FIELDS`.

        Parameters
        ----------
        **row : float or bool
            The fields by name.

        Raises
        ------
        ValueError
            If a field is missing or unknown.
        """
        if row.keys() != _BY_NAME.keys():
            missing = sorted(set(FIELD_NAMES) - row.keys())
            extra = sorted(row.keys() - set(FIELD_NAMES))
            raise KeyError(f"a record row needs exactly the fields {FIELD_NAMES}; missing {missing}, unknown {extra}")
        self.add_values(tuple(row[name] for name in FIELD_NAMES))

    def add_values(self, values: tuple) -> None:
        """One firing: the values of :data:`FIELDS` in their order (the loop's fast path).

        Parameters
        ----------
        values : tuple
            One value per field of :data:`FIELDS`, in order (:meth:`add` once it has checked the names).
        """
        if len(values) != len(FIELDS):
            raise ValueError(f"a record row has {len(FIELDS)} values ({', '.join(FIELD_NAMES)}), got {len(values)}")
        if self.keep:
            for col, v in zip(self._col_list, values):
                col.append(v)
        if self._writer is not None:
            self._writer.writerow([int(v) if f.kind == "b" else format(float(v), f.fmt) for f, v in zip(FIELDS, values)])
        self.rows += 1

    def columns(self) -> dict[str, np.ndarray]:
        """The kept columns as arrays over the recorder's memory.

        Returns
        -------
        dict of str -> numpy.ndarray
            Floats as float64, flags as bool, by field name.
        """
        out = {}
        for f in FIELDS:
            col = self._cols[f.name]
            a = np.frombuffer(col, dtype=np.float64 if f.kind == "f" else np.int8) if len(col) else \
                np.zeros(0, np.float64 if f.kind == "f" else np.int8)
            out[f.name] = a.astype(bool) if f.kind == "b" else a
        return out

    def close(self) -> None:
        """Close the stream file, if any (idempotent)."""
        if self._file is not None:
            self._file.close()
            self._file = None
            self._writer = None

    def __enter__(self) -> "Recorder":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


@dataclass
class Run:
    """A finished closed-loop run: its columns, what is not per firing, and its verdict.

    The record :func:`hil.loop.verdict.judge` reads is the columns (among them ``due`` and
    ``applied``) and ``timeline``.

    Attributes
    ----------
    controller : str
        The run's name (:func:`hil.loop.firing.run_loop`: ``"<controller>-<label>"``, or the
        controller's name when its governor has no label).
    scenario : plant.scenarios.Scenario
        The operating condition it ran.
    seed : int
        The plant's noise seed.
    columns : dict of str -> numpy.ndarray
        One array per field of :data:`FIELDS`, one entry per firing (floats as float64 in the
        fields' units, flags as bool); each reads as an attribute too (``run.speed_rpm``).
    counters : dict
        The plant's injection counts (:func:`~hil.loop.firing.run_loop`: ``fired``, ``missed``,
        ``rejected``, ``late`` and ``rejected_by``, the rejections by reason).
    timeline : Timeline or None
        The facts of the run that are not per firing (:class:`hil.loop.verdict.Timeline`); None:
        not given (a test's record).
    verdict : Verdict or None
        Set by the loop that made it (None: not judged).
    """

    controller: str
    scenario: "Scenario"
    seed: int
    columns: dict[str, np.ndarray]
    counters: dict = field(default_factory=dict)
    timeline: "Timeline | None" = None
    verdict: "Verdict | None" = None

    def __getattr__(self, name: str) -> np.ndarray:
        cols = self.__dict__.get("columns")
        if cols is not None and name in cols:
            return cols[name]
        raise AttributeError(f"{type(self).__name__} has no attribute or column {name!r}")

    def rows(self) -> Iterator[dict[str, float]]:
        """The record row by row.

        Yields
        ------
        dict of str -> float
            One firing's fields (:data:`FIELD_NAMES`).
        """
        for k in range(len(self.columns["t_s"])):
            yield {name: self.columns[name][k] for name in FIELD_NAMES}

    @classmethod
    def from_arrays(cls, controller: str, scenario: "Scenario", seed: int, **columns: Any) -> "Run":
        """A run from named arrays (a test's record).

        Parameters
        ----------
        controller : str
            The run's name.
        scenario : plant.scenarios.Scenario
            Its scenario.
        seed : int
            Its seed.
        **columns : array_like
            The columns given (``t_s`` at least); the others NaN / False, ``due`` and ``applied`` True.

        Returns
        -------
        Run
            The run, not judged.
        """
        n = len(columns["t_s"])
        cols = {}
        for f in FIELDS:
            if f.name in columns:
                cols[f.name] = np.asarray(columns.pop(f.name), dtype=float if f.kind == "f" else bool)
            elif f.kind == "b":
                cols[f.name] = np.ones(n, bool) if f.name in ("due", "applied") else np.zeros(n, bool)
            else:
                cols[f.name] = np.full(n, np.nan)
        extra = {k: columns.pop(k) for k in ("counters", "timeline", "verdict") if k in columns}
        if columns:
            raise KeyError(f"unknown columns {sorted(columns)}; the record's fields are {FIELD_NAMES}")
        return cls(controller, scenario, seed, cols, **extra)


def write_csv(path: str | Path, run: Run) -> None:
    """The run's rows as CSV (header ``name [unit]``), written atomically."""
    import io

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([f"{f.name} [{f.unit}]" if f.unit else f.name for f in FIELDS])
    cols = run.columns
    for k in range(len(cols["t_s"])):
        w.writerow([int(cols[f.name][k]) if f.kind == "b" else format(float(cols[f.name][k]), f.fmt) for f in FIELDS])
    write_text(path, buf.getvalue())


def write_mdf(path: str | Path, run: Run) -> Path:
    """The run's rows as an MDF4 trace (:func:`hil.mdf.write_trace_mdf`), written atomically: ``t_s``
    the time channel, every other field a channel with its unit and what it is (:data:`FIELDS`), the
    flags raw (0/1) with their ``states`` as a value-to-text conversion; the file's comment names
    the controller, the scenario, the seed and the verdict."""
    from hil.mdf import value_to_text, write_trace_mdf

    chans = [f for f in FIELDS if f.name != "t_s"]
    verdict = f"; verdict {run.verdict}" if run.verdict is not None else ""
    return write_trace_mdf(
        path, {f.name: run.columns[f.name] for f in chans}, time_s=run.columns["t_s"],
        units={f.name: f.unit for f in chans}, comments={f.name: f.doc for f in chans},
        conversions={f.name: value_to_text(dict(enumerate(f.states))) for f in chans if f.states},
        comment=f"dieselgov record: {run.controller} on {run.scenario.name}, seed {run.seed}{verdict}",
        time_comment=_BY_NAME["t_s"].doc)
