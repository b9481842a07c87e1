"""The type test's data: the class limits (``classes.toml``) and the load-step sequences by brake
mean effective pressure (``steps.toml``), each validated on load; and the engine's bmep.

Every error names the file and the key (:class:`TypeTestError`, a ``ValueError``).
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from plant.params import EngineParams

HERE = Path(__file__).resolve().parent
CLASSES_FILE = HERE / "classes.toml"
STEPS_FILE = HERE / "steps.toml"

# every limit of a class: (key, allowed range, unit)
LIMIT_KEYS: dict[str, tuple[float, float, str]] = {
    "transient_application_pct": (0.1, 50.0, "% of rated speed"),
    "transient_rejection_pct": (0.1, 50.0, "% of rated speed"),
    "recovery_s": (0.1, 60.0, "s"),
    "recovery_band_pct": (0.05, 10.0, "% of rated speed"),
    "steady_band_pct": (0.05, 10.0, "% of rated speed, peak to peak"),
}
CLASS_KEYS = {"description", "sources", "not_found", *LIMIT_KEYS}
SEQUENCE_KEYS = {"bmep_min_bar", "bmep_max_bar", "steps_pct", "source"}


class TypeTestError(ValueError):
    """A type-test data file, argument or request that is malformed."""


@dataclass(frozen=True)
class ClassLimits:
    """The limits of one class; a limit is None where no source was found (``not_found`` says why)."""

    name: str
    description: str
    transient_application_pct: float | None
    transient_rejection_pct: float | None
    recovery_s: float | None
    recovery_band_pct: float | None
    steady_band_pct: float | None
    sources: dict[str, str] = field(default_factory=dict)
    not_found: dict[str, str] = field(default_factory=dict)

    def limit(self, key: str) -> float | None:
        return getattr(self, key)


def _read_toml(path: Path) -> dict:
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except OSError as exc:
        raise TypeTestError(f"cannot read {path}: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise TypeTestError(f"{path}: not valid TOML: {exc}") from None


def _number(path: Path, where: str, value, lo: float, hi: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or not lo <= value <= hi:
        raise TypeTestError(f"{path}: {where} = {value!r}; allowed a number in [{lo:g}, {hi:g}]")
    return float(value)


def _only_key(path: Path, key: str, kind: type, what: str):
    """The file's one top-level ``key``: a non-empty ``kind`` (its ``what`` named in the error)."""
    doc = _read_toml(path)
    unknown = set(doc) - {key}
    if unknown:
        raise TypeTestError(f"{path}: unknown key(s) {', '.join(sorted(unknown))}; allowed: {key}")
    value = doc.get(key)
    if not isinstance(value, kind) or not value:
        raise TypeTestError(f"{path}: no {what}")
    return value


def load_classes(path: str | Path | None = None) -> dict[str, ClassLimits]:
    """The classes of ``path`` (default the packaged ``classes.toml``), by name, in file order.

    Parameters
    ----------
    path : str or Path, optional
        A class-limits file.

    Returns
    -------
    dict of str -> ClassLimits
        The classes, validated.

    Raises
    ------
    TypeTestError
        Naming the file and the key that is wrong.
    """
    path = Path(path) if path is not None else CLASSES_FILE
    classes = _only_key(path, "classes", dict, "[classes.NAME] tables")
    out = {}
    for name, tab in classes.items():
        where = f"classes.{name}"
        if not isinstance(tab, dict):
            raise TypeTestError(f"{path}: {where} must be a table")
        bad = set(tab) - CLASS_KEYS
        if bad:
            raise TypeTestError(f"{path}: {where}: unknown key(s) {', '.join(sorted(bad))}; "
                                f"allowed: {', '.join(sorted(CLASS_KEYS))}")
        sources, missing = tab.get("sources", {}), tab.get("not_found", {})
        for sub, d in (("sources", sources), ("not_found", missing)):
            if not isinstance(d, dict):
                raise TypeTestError(f"{path}: {where}.{sub} must be a table")
            for k, v in d.items():
                if k not in LIMIT_KEYS:
                    raise TypeTestError(f"{path}: {where}.{sub}: unknown key {k}; allowed: {', '.join(LIMIT_KEYS)}")
                if not isinstance(v, str) or not v.strip():
                    raise TypeTestError(f"{path}: {where}.{sub}.{k} must be a non-empty text")
        values: dict[str, float | None] = {}
        for key, (lo, hi, unit) in LIMIT_KEYS.items():
            if key in tab and key in missing:
                raise TypeTestError(f"{path}: {where}.{key} has a value and is listed in not_found")
            if key in tab:
                if key not in sources:
                    raise TypeTestError(f"{path}: {where}.{key} has no source in {where}.sources")
                values[key] = _number(path, f"{where}.{key}", tab[key], lo, hi)
            elif key in missing:
                values[key] = None
            else:
                raise TypeTestError(f"{path}: {where}.{key} ({unit}) is missing; give it with a source, "
                                    f"or say in {where}.not_found why there is none")
        extra = set(sources) - {k for k, v in values.items() if v is not None}
        if extra:
            raise TypeTestError(f"{path}: {where}.sources names {', '.join(sorted(extra))} without a value")
        desc = tab.get("description", name)
        if not isinstance(desc, str):
            raise TypeTestError(f"{path}: {where}.description must be a text")
        out[name] = ClassLimits(name, desc, sources=dict(sources), not_found=dict(missing), **values)
    return out


@dataclass(frozen=True)
class StepSequence:
    """Load steps in % of rated power, in order (the first from no load), and where they come from."""

    steps_pct: tuple[float, ...]
    source: str
    bmep_range_bar: tuple[float, float] | None = None

    @property
    def levels_pct(self) -> tuple[float, ...]:
        """The load before the first step and after each: (0, s1, s1 + s2, ..., 100)."""
        acc, out = 0.0, [0.0]
        for s in self.steps_pct:
            acc += s
            out.append(round(acc, 9))
        return tuple(out)


def _check_steps(where: str, steps) -> tuple[float, ...]:
    """``where``: the file and table (or the argument) the steps come from, for the message."""
    if not isinstance(steps, (list, tuple)) or not steps:
        raise TypeTestError(f"{where}steps_pct must be a non-empty list of percentages")
    for i, v in enumerate(steps):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not 0.1 <= v <= 100:
            raise TypeTestError(f"{where}steps_pct[{i}] = {v!r}; allowed a number in [0.1, 100] (% of rated power)")
    vals = tuple(float(v) for v in steps)
    if abs(sum(vals) - 100.0) > 0.5:
        raise TypeTestError(f"{where}steps_pct {list(vals)} add up to {sum(vals):g} %; they must add up to 100 %")
    return vals


def load_sequences(path: str | Path | None = None) -> list[StepSequence]:
    """The sequences of ``path`` (default the packaged ``steps.toml``), validated.

    Parameters
    ----------
    path : str or Path, optional
        A load-step file.

    Returns
    -------
    list of StepSequence
        The sequences, by bmep range.

    Raises
    ------
    TypeTestError
        Naming the file and the key that is wrong.
    """
    path = Path(path) if path is not None else STEPS_FILE
    seqs = _only_key(path, "sequence", list, "[[sequence]] tables")
    out = []
    for i, tab in enumerate(seqs):
        where = f"sequence[{i}]"
        bad = set(tab) - SEQUENCE_KEYS
        if bad:
            raise TypeTestError(f"{path}: {where}: unknown key(s) {', '.join(sorted(bad))}; "
                                f"allowed: {', '.join(sorted(SEQUENCE_KEYS))}")
        src = tab.get("source")
        if not isinstance(src, str) or not src.strip():
            raise TypeTestError(f"{path}: {where}.source must be a non-empty text")
        lo = _number(path, f"{where}.bmep_min_bar", tab.get("bmep_min_bar", 0.0), 0.0, 60.0)
        hi = _number(path, f"{where}.bmep_max_bar", tab.get("bmep_max_bar", 60.0), 0.0, 60.0)
        if hi <= lo:
            raise TypeTestError(f"{path}: {where}: bmep_max_bar = {hi:g} must be above bmep_min_bar = {lo:g}")
        steps = _check_steps(f"{path}: {where}.", tab.get("steps_pct"))
        out.append(StepSequence(steps, " ".join(src.split()), (lo, hi)))
    ranges = sorted(s.bmep_range_bar for s in out)
    for (a0, a1), (b0, b1) in zip(ranges, ranges[1:]):
        if b0 < a1:
            raise TypeTestError(f"{path}: the bmep ranges [{a0:g}, {a1:g}] and [{b0:g}, {b1:g}] bar overlap")
    return out


def bmep_bar(params: EngineParams) -> float:
    """Brake mean effective pressure at rated power of a four-stroke engine, bar.

    bmep = 4 pi T / V_d, T the rated torque (N m), V_d the swept volume of all cylinders (m^3).

    Parameters
    ----------
    params : plant.params.EngineParams
        The engine.

    Returns
    -------
    float
        bmep, bar.
    """
    return 4.0 * math.pi * params.rated_torque_nm / params.geometry.displacement_m3 * 1e-5


def sequence_for(params: EngineParams, override: str | Path | None = None) -> StepSequence:
    """The load-step sequence for the engine's bmep.

    Parameters
    ----------
    params : plant.params.EngineParams
        The engine (its bmep chooses the sequence).
    override : str or Path, optional
        A TOML file like ``steps.toml``, or a comma-separated list of steps in %; default ``steps.toml``.

    Returns
    -------
    StepSequence
        The levels of the steps, % of rated power.

    Raises
    ------
    TypeTestError
        If the override is malformed or no sequence covers the engine's bmep.
    """
    if isinstance(override, str) and re.fullmatch(r"[0-9.,\s]+", override):
        where = f"--steps {override}"
        try:
            vals = [float(x) for x in override.split(",") if x.strip()]
        except ValueError:
            raise TypeTestError(f"{where}: not a comma-separated list of percentages") from None
        return StepSequence(_check_steps(f"{where}: ", vals), f"given on the command line ({override})")
    bmep = bmep_bar(params)
    seqs = load_sequences(override)
    for s in seqs:
        lo, hi = s.bmep_range_bar
        if lo <= bmep <= hi:
            return s
    known = ", ".join(f"[{s.bmep_range_bar[0]:g}, {s.bmep_range_bar[1]:g}]" for s in seqs)
    raise TypeTestError(f"no load-step sequence for a bmep of {bmep:.2f} bar in {override or STEPS_FILE} "
                        f"(known ranges: {known} bar); give one with --steps FILE or --steps 33,23,18,26")
