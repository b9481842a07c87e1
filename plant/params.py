"""Engine parameters: the schema of ``engine.toml``, its loader and its validation.

Every section of the file is a frozen dataclass (:mod:`plant.sections`); every field carries its allowed range
in its metadata. :func:`load_engine_params` reads the file with :mod:`tomllib` and refuses,
with a :class:`ParameterError` that names the key and its allowed range, any unknown key,
missing key, wrong type or out-of-range value, and any combination that is physically
inconsistent (valve events out of order, a firing order that is not a permutation, ...).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .sections import (Alternator, Combustion, Friction, Geometry, Inertia, Injector,  # noqa: F401 (re-exported)
                       Manifolds, ParameterError, Propeller, Rated, Sensors, Starter, Turbo, Valves)

DEFAULT_PATH = Path(__file__).with_name("engine.toml")


@dataclass(frozen=True)
class EngineParams:
    """All engine parameters, one attribute per section of ``engine.toml``.

    Attributes
    ----------
    rated, geometry, valves, combustion, manifolds, turbo, friction, inertia, propeller, alternator, injector, \
    starter, sensors
        the sections, each a frozen dataclass of its validated fields (:mod:`plant.sections`).
    source : str
        where they were read from (not compared).
    """

    rated: Rated
    geometry: Geometry
    valves: Valves
    combustion: Combustion
    manifolds: Manifolds
    turbo: Turbo
    friction: Friction
    inertia: Inertia
    propeller: Propeller
    alternator: Alternator
    injector: Injector
    starter: Starter
    sensors: Sensors
    source: str = field(default="<dict>", compare=False)

    @property
    def total_inertia_kg_m2(self) -> float:
        """Inertia on the crankshaft in propulsion: engine, gearbox, shaft line and propeller."""
        return self.inertia.engine_kg_m2 + self.inertia.load_kg_m2

    @property
    def genset_inertia_kg_m2(self) -> float:
        """Inertia on the crankshaft in generator-set operation: engine and alternator rotor
        (the alternator is flanged to the flywheel; no gearbox, shaft line or propeller)."""
        return self.inertia.engine_kg_m2 + self.alternator.inertia_kg_m2

    def shaft_inertia_kg_m2(self, *, alternator: bool = False) -> float:
        """The inertia on the crankshaft.

        Parameters
        ----------
        alternator : bool
            the alternator on the shaft (generator-set operation).

        Returns
        -------
        float
            :attr:`genset_inertia_kg_m2` with the alternator, else :attr:`total_inertia_kg_m2`, kg m².
        """
        return self.genset_inertia_kg_m2 if alternator else self.total_inertia_kg_m2

    @property
    def rated_electrical_w(self) -> float:
        """Electrical rating of the generator set: the engine's rated power times the
        alternator's efficiency (the set is rated by its engine)."""
        return self.rated.power_w * self.alternator.efficiency

    @property
    def rated_torque_nm(self) -> float:
        """The torque at rated power and speed, N m."""
        return self.rated.power_w / (self.rated.speed_rpm * math.pi / 30.0)

    def replace(self, **sections: dict[str, Any]) -> "EngineParams":
        """Copy with some values changed, validated like a file: ``replace(rated={"speed_rpm": 1400})``.

        Parameters
        ----------
        **sections : dict
            per section name, the keys to change and their new values.

        Returns
        -------
        EngineParams
            the changed copy.

        Raises
        ------
        ParameterError
            an unknown section or a value out of its range.
        """
        raw = to_dict(self)
        for name, changes in sections.items():
            if name not in raw:
                raise ParameterError(f"unknown section [{name}]; known: {', '.join(raw)}")
            if not isinstance(changes, dict):
                raise ParameterError(f"replace({name}=...): expected a dict of key -> value, got {changes!r}")
            raw[name] = {**raw[name], **changes}
        return params_from_dict(raw, source=f"{self.source} (modified)")


_SECTION_TYPES = {
    "rated": Rated, "geometry": Geometry, "valves": Valves, "combustion": Combustion,
    "manifolds": Manifolds, "turbo": Turbo, "friction": Friction, "inertia": Inertia,
    "propeller": Propeller, "alternator": Alternator, "injector": Injector, "starter": Starter, "sensors": Sensors,
}


def _describe_range(meta: dict[str, Any]) -> str:
    lo, hi, lo_open, hi_open = meta["range"]
    return f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"


def _check_value(where: str, key: str, value: Any, meta: dict[str, Any]) -> Any:
    if meta.get("int_list"):
        if not isinstance(value, list) or not all(
            isinstance(v, int) and not isinstance(v, bool) for v in value
        ):
            raise ParameterError(f"{where}.{key}: expected a list of integers, got {value!r}")
        return tuple(value)
    rng = _describe_range(meta)
    if meta.get("int"):
        if not isinstance(value, int) or isinstance(value, bool):
            raise ParameterError(
                f"{where}.{key}: expected an integer in {rng}, got {type(value).__name__} {value!r}"
            )
    elif not isinstance(value, (int, float)) or isinstance(value, bool):
        raise ParameterError(
            f"{where}.{key}: expected a number in {rng}, got {type(value).__name__} {value!r}"
        )
    lo, hi, lo_open, hi_open = meta["range"]
    if isinstance(value, int) and not (-1e300 < value < 1e300):
        raise ParameterError(f"{where}.{key} = {value} is out of range; allowed {rng}")
    ok = math.isfinite(value) and (value > lo if lo_open else value >= lo) and (
        value < hi if hi_open else value <= hi
    )
    if not ok:
        raise ParameterError(f"{where}.{key} = {value!r} is out of range; allowed {rng}")
    return value if meta.get("int") else float(value)


def _build_section(name: str, raw: Any) -> Any:
    cls = _SECTION_TYPES[name]
    if not isinstance(raw, dict):
        raise ParameterError(f"[{name}] must be a table, got {type(raw).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(raw) - set(fields))
    if unknown:
        raise ParameterError(
            f"[{name}] has unknown key(s) {', '.join(unknown)}; known keys: {', '.join(fields)}"
        )
    missing = [k for k in fields if k not in raw]
    if missing:
        hints = ", ".join(
            f"{name}.{k} {_describe_range(fields[k].metadata)}" if "range" in fields[k].metadata else f"{name}.{k}"
            for k in missing
        )
        raise ParameterError(f"[{name}] is missing key(s): {hints}")
    values = {k: _check_value(name, k, raw[k], fields[k].metadata) for k in fields}
    return cls(**values)


def _cross_checks(p: EngineParams) -> None:
    g, v, inj, s = p.geometry, p.valves, p.injector, p.sensors
    if sorted(g.firing_order) != list(range(1, g.cylinders + 1)):
        raise ParameterError(
            f"geometry.firing_order = {list(g.firing_order)} must be a permutation of 1..{g.cylinders}"
        )
    if g.conrod_m <= 1.5 * g.crank_radius_m:
        raise ParameterError(
            f"geometry.conrod_m = {g.conrod_m} must exceed 1.5 x crank radius ({1.5 * g.crank_radius_m:g} m)"
        )
    if not v.evo_deg + v.blowdown_deg <= v.ivo_deg:
        raise ParameterError(
            f"valves: evo_deg + blowdown_deg ({v.evo_deg + v.blowdown_deg:g}) must not pass ivo_deg ({v.ivo_deg:g})"
        )
    if not v.ivo_deg < v.evc_deg:
        raise ParameterError(f"valves.evc_deg ({v.evc_deg:g}) must be after ivo_deg ({v.ivo_deg:g})")
    if not inj.soi_min_deg <= inj.soi_nominal_deg <= inj.soi_max_deg:
        raise ParameterError(
            "injector: need soi_min_deg <= soi_nominal_deg <= soi_max_deg, got "
            f"{inj.soi_min_deg:g} / {inj.soi_nominal_deg:g} / {inj.soi_max_deg:g}"
        )
    if inj.soi_min_deg - 60.0 < v.ivc_deg - 720.0:
        raise ParameterError(
            f"injector.soi_min_deg = {inj.soi_min_deg:g} leaves no room after IVC; need >= {v.ivc_deg - 660.0:g}"
        )
    if inj.fuel_max_mg < p.rated.fuel_mg:
        raise ParameterError(
            f"injector.fuel_max_mg = {inj.fuel_max_mg:g} is below rated.fuel_mg = {p.rated.fuel_mg:g}"
        )
    if inj.fuel_mg_from_pulse(inj.pulse_max_us) < inj.fuel_max_mg:
        raise ParameterError(
            f"injector.pulse_max_us = {inj.pulse_max_us:g} cannot deliver fuel_max_mg = {inj.fuel_max_mg:g}; "
            f"need >= {inj.pulse_us_from_fuel(inj.fuel_max_mg):.0f}"
        )
    if s.missing_teeth >= s.teeth // 4 or 360 % s.teeth != 0:
        raise ParameterError(
            f"sensors: teeth = {s.teeth} must divide 360 and exceed 4 x missing_teeth ({s.missing_teeth})"
        )
    if p.starter.cutout_rpm <= p.starter.initial_speed_rpm:
        raise ParameterError(
            f"starter.cutout_rpm ({p.starter.cutout_rpm:g}) must exceed initial_speed_rpm ({p.starter.initial_speed_rpm:g})"
        )


def params_from_dict(raw: dict[str, Any], *, source: str = "<dict>") -> EngineParams:
    """Build validated :class:`EngineParams` from a parsed TOML document.

    Parameters
    ----------
    raw : dict
        the document: a table per section.
    source : str
        what to name in an error (a file's path).

    Returns
    -------
    EngineParams
        the validated parameters.

    Raises
    ------
    ParameterError
        naming the source, the key and the allowed range.
    """
    if not isinstance(raw, dict):
        raise ParameterError(f"{source}: expected a TOML document of tables")
    unknown = sorted(set(raw) - set(_SECTION_TYPES))
    if unknown:
        raise ParameterError(
            f"{source}: unknown section(s) [{'], ['.join(unknown)}]; known: {', '.join(_SECTION_TYPES)}"
        )
    missing = [k for k in _SECTION_TYPES if k not in raw]
    if missing:
        raise ParameterError(f"{source}: missing section(s) [{'], ['.join(missing)}]")
    try:
        sections = {name: _build_section(name, raw[name]) for name in _SECTION_TYPES}
        params = EngineParams(**sections, source=source)
        _cross_checks(params)
    except ParameterError as exc:
        raise ParameterError(f"{source}: {exc}") from None
    return params


def load_engine_params(path: str | Path | None = None) -> EngineParams:
    """Read and validate an engine parameter file (default: the packaged ``engine.toml``).

    Parameters
    ----------
    path : str or pathlib.Path, optional
        the file.

    Returns
    -------
    EngineParams
        the validated parameters (the same object while the file's text is the same).

    Raises
    ------
    ParameterError
        naming the file, the key and the allowed range.
    """
    path = Path(path) if path is not None else DEFAULT_PATH
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ParameterError(f"cannot read engine parameter file {path}: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise ParameterError(f"{path}: not a UTF-8 text file (byte {exc.start}); TOML files are UTF-8") from None
    key = (str(path), text)
    hit = _LOADED.get(key)
    if hit is not None:  # the same file with the same text: the same (frozen) parameters
        return hit
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{path}: not valid TOML: {exc}") from None
    params = params_from_dict(raw, source=str(path))
    if len(_LOADED) >= MAX_LOADED:
        _LOADED.clear()
    _LOADED[key] = params
    return params


# load_engine_params's answers by (path, text): a campaign's every run reads the engine file (about
# 1 ms of parsing and validation each); a file whose text changed is read again
MAX_LOADED = 16
_LOADED: dict[tuple[str, str], EngineParams] = {}


def to_dict(params: EngineParams) -> dict[str, dict[str, Any]]:
    """The parameters as a plain dict of sections (the shape of the TOML file).

    Parameters
    ----------
    params : EngineParams
        the parameters.

    Returns
    -------
    dict of str to dict
        a table per section, tuples as lists.
    """
    out = {}
    for name in _SECTION_TYPES:
        sec = dataclasses.asdict(getattr(params, name))
        out[name] = {k: list(v) if isinstance(v, tuple) else v for k, v in sec.items()}
    return out


def describe(p: EngineParams) -> str:
    """The engine a parameter file describes, in four lines (``dieselgov params``).

    Parameters
    ----------
    p : EngineParams
        the parameters.

    Returns
    -------
    str
        the description.
    """
    g = p.geometry
    return "\n".join((
        f"{p.source}: valid",
        f"  {g.cylinders} cylinders, bore x stroke {g.bore_m * 1e3:.0f} x {g.stroke_m * 1e3:.0f} mm, "
        f"{g.displacement_m3 * 1e3:.2f} L, compression ratio {g.compression_ratio:g}, "
        f"firing order {'-'.join(map(str, g.firing_order))}",
        f"  rated {p.rated.power_w / 1e3:.0f} kW at {p.rated.speed_rpm:.0f} r/min "
        f"({p.rated_torque_nm:.0f} N m), {p.rated.fuel_mg:g} mg per injection",
        f"  inertia {p.total_inertia_kg_m2:g} kg m^2 (generator set {p.genset_inertia_kg_m2:g}, "
        f"{p.rated_electrical_w / 1e3:.0f} kWe at efficiency {p.alternator.efficiency:g}), "
        f"fuel limit {p.injector.fuel_max_mg:g} mg, "
        f"SOI window {p.injector.soi_min_deg:g}..{p.injector.soi_max_deg:g} deg"))
