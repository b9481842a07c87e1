"""Controller design parameters: schema of ``design.toml``, loader and validation.

Same rules as the engine's parameter file: an unknown, missing, mistyped or out-of-range key is
a :class:`DesignError` that names the key and its allowed range; so are inconsistent values
(p <= m, unsorted or duplicate reference speeds, a default reference outside them, non-positive
weights or observer gains, an overspeed resume not below the cut, a control interval that does
not divide the 720 deg cycle or a control phase beyond it).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

DEFAULT_PATH = Path(__file__).with_name("design.toml")
# the paper's MPC weights and horizon (the MPC tuner's start); design.toml has the tuned ones
PAPER_PATH = Path(__file__).with_name("design-paper.toml")


class DesignError(ValueError):
    """A design parameter is missing, malformed or out of range."""


# section -> key -> (kind, low, high); kind "float", "int" or "floats" (a list of floats)
_SCHEMA: dict[str, dict[str, tuple[str, float, float]]] = {
    "reference": {"speeds_rpm": ("floats", 100.0, 3000.0), "default_rpm": ("float", 100.0, 3000.0),
                  "droop_pct": ("float", 0.0, 10.0)},
    "mpc": {
        "prediction_horizon": ("int", 1, 100),
        "control_horizon": ("int", 1, 50),
        "gamma_y": ("float", 1e-9, 1e6),
        "gamma_u": ("float", 1e-9, 1e6),
        "feedback_gain": ("float", 0.0, 1.0),
        "input_delay_steps": ("int", 0, 1),
    },
    "observer_linear": {"lambda_": ("float", 1e-9, 1e4), "r0": ("float", 1e-9, 1e7),
                        "c": ("float", 1e-9, 100.0), "k_h": ("float", 1e-9, 1000.0)},
    "observer_nonlinear": {"lambda_": ("float", 1e-9, 1e4), "r0": ("float", 1e-9, 1e7),
                           "c": ("float", 1e-9, 100.0), "k_h": ("float", 1e-9, 1000.0)},
    "pid": {"tau_c_factor": ("float", 0.1, 100.0), "tf_s": ("float", 1e-4, 10.0)},
    "limits": {"u_max_mg": ("float", 1e-3, 1e4), "lambda_min": ("float", 0.5, 5.0),
               "air_mg_per_bar": ("float", 1.0, 1e6), "afr_stoich": ("float", 10.0, 20.0),
               "overspeed_factor": ("float", 1.01, 1.5), "overspeed_resume_factor": ("float", 1.0, 1.5),
               "stall_time_s": ("float", 0.01, 10.0), "boost_min_kpa": ("float", 1.0, 500.0),
               "boost_max_kpa": ("float", 100.0, 4000.0)},
    "verdict": {"band_pct": ("float", 0.1, 100.0), "allowance_s": ("float", 0.0, 60.0),
                "lost_share": ("float", 0.0, 1.0), "lost_excursion_s": ("float", 0.0, 3600.0)},
    "timing": {"control_phase_deg": ("float", 0.1, 360.0), "control_interval_deg": ("float", 10.0, 720.0)},
    "start": {"closed_loop_rpm": ("float", 10.0, 2000.0), "cranking_fuel_mg": ("float", 0.0, 1e4)},
    "identification": {"excitation_fraction": ("float", 1e-3, 0.5), "hold_firings": ("int", 1, 1000),
                       "duration_s": ("float", 1.0, 3600.0)},
}


@dataclass(frozen=True)
class ObserverGains:
    """Gains of the discrete disturbance observer (eqs 24, 25, 42)."""

    lambda_: float
    r0: float
    c: float
    k_h: float


@dataclass(frozen=True)
class DesignParams:
    """Every controller design parameter (the sections of ``design.toml``)."""

    speeds_rpm: tuple[float, ...]
    default_rpm: float
    droop_pct: float
    prediction_horizon: int
    control_horizon: int
    gamma_y: float
    gamma_u: float
    feedback_gain: float
    input_delay_steps: int
    observer_linear: ObserverGains
    observer_nonlinear: ObserverGains
    pid_tau_c_factor: float
    pid_tf_s: float
    u_max_mg: float
    lambda_min: float
    air_mg_per_bar: float
    afr_stoich: float
    overspeed_factor: float
    overspeed_resume_factor: float
    stall_time_s: float
    boost_min_kpa: float
    boost_max_kpa: float
    band_pct: float
    allowance_s: float
    lost_share: float
    lost_excursion_s: float
    control_phase_deg: float
    control_interval_deg: float
    closed_loop_rpm: float
    cranking_fuel_mg: float
    excitation_fraction: float
    hold_firings: int
    identification_duration_s: float
    source: str = "<dict>"

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """The parameters in the shape of the TOML file."""
        return {
            "reference": {"speeds_rpm": list(self.speeds_rpm), "default_rpm": self.default_rpm,
                          "droop_pct": self.droop_pct},
            "mpc": {"prediction_horizon": self.prediction_horizon, "control_horizon": self.control_horizon,
                    "gamma_y": self.gamma_y, "gamma_u": self.gamma_u, "feedback_gain": self.feedback_gain,
                    "input_delay_steps": self.input_delay_steps},
            "observer_linear": vars(self.observer_linear).copy(),
            "observer_nonlinear": vars(self.observer_nonlinear).copy(),
            "pid": {"tau_c_factor": self.pid_tau_c_factor, "tf_s": self.pid_tf_s},
            "limits": {"u_max_mg": self.u_max_mg, "lambda_min": self.lambda_min,
                       "air_mg_per_bar": self.air_mg_per_bar, "afr_stoich": self.afr_stoich,
                       "overspeed_factor": self.overspeed_factor,
                       "overspeed_resume_factor": self.overspeed_resume_factor, "stall_time_s": self.stall_time_s,
                       "boost_min_kpa": self.boost_min_kpa, "boost_max_kpa": self.boost_max_kpa},
            "verdict": {"band_pct": self.band_pct, "allowance_s": self.allowance_s, "lost_share": self.lost_share,
                        "lost_excursion_s": self.lost_excursion_s},
            "timing": {"control_phase_deg": self.control_phase_deg, "control_interval_deg": self.control_interval_deg},
            "start": {"closed_loop_rpm": self.closed_loop_rpm, "cranking_fuel_mg": self.cranking_fuel_mg},
            "identification": {"excitation_fraction": self.excitation_fraction,
                               "hold_firings": self.hold_firings, "duration_s": self.identification_duration_s},
        }

    def replace(self, **sections: dict[str, Any]) -> "DesignParams":
        """Copy with values changed and validated: ``replace(mpc={"gamma_u": 0.5})``."""
        raw = self.to_dict()
        for name, changes in sections.items():
            if name not in raw or not isinstance(changes, dict):
                raise DesignError(f"replace({name}=...): unknown section or not a dict; sections: {', '.join(raw)}")
            raw[name] = {**raw[name], **changes}
        return design_from_dict(raw, source=f"{self.source} (modified)")


def _value(where: str, kind: str, lo: float, hi: float, v: Any) -> Any:
    rng = f"[{lo:g}, {hi:g}]"

    def number(x: Any, what: str) -> float:
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            raise DesignError(f"{where}: expected {what} in {rng}, got {type(x).__name__} {x!r}")
        if isinstance(x, int) and abs(x) > 1e300 or not (math.isfinite(x) and lo <= x <= hi):
            raise DesignError(f"{where} = {x!r} is out of range; allowed {rng}")
        return x

    if kind == "int":
        if not isinstance(v, int) or isinstance(v, bool):
            raise DesignError(f"{where}: expected an integer in {rng}, got {type(v).__name__} {v!r}")
        return int(number(v, "an integer"))
    if kind == "floats":
        if not isinstance(v, list) or not v:
            raise DesignError(f"{where}: expected a non-empty list of numbers in {rng}, got {v!r}")
        return tuple(float(number(x, "numbers")) for x in v)
    return float(number(v, "a number"))


def design_from_dict(raw: Any, *, source: str = "<dict>") -> DesignParams:
    """Validated :class:`DesignParams` from a parsed TOML document."""
    if not isinstance(raw, dict):
        raise DesignError(f"{source}: expected a TOML document of tables")
    unknown = sorted(set(raw) - set(_SCHEMA))
    if unknown:
        raise DesignError(f"{source}: unknown section(s) [{'], ['.join(unknown)}]; known: {', '.join(_SCHEMA)}")
    vals: dict[str, dict[str, Any]] = {}
    for sec, keys in _SCHEMA.items():
        table = raw.get(sec)
        if not isinstance(table, dict):
            raise DesignError(f"{source}: missing section [{sec}]" if table is None else f"{source}: [{sec}] must be a table")
        extra = sorted(set(table) - set(keys))
        if extra:
            raise DesignError(f"{source}: [{sec}] has unknown key(s) {', '.join(extra)}; known keys: {', '.join(keys)}")
        missing = [k for k in keys if k not in table]
        if missing:
            hint = ", ".join(f"{sec}.{k} [{keys[k][1]:g}, {keys[k][2]:g}]" for k in missing)
            raise DesignError(f"{source}: missing key(s) {hint}")
        try:
            vals[sec] = {k: _value(f"{sec}.{k}", *keys[k], table[k]) for k in keys}
        except DesignError as exc:
            raise DesignError(f"{source}: {exc}") from None
    speeds = vals["reference"]["speeds_rpm"]
    if any(b <= a for a, b in zip(speeds, speeds[1:])):
        raise DesignError(f"{source}: reference.speeds_rpm = {list(speeds)} must be strictly ascending (sorted, no duplicates)")
    default = vals["reference"]["default_rpm"]
    if not speeds[0] <= default <= speeds[-1]:
        raise DesignError(f"{source}: reference.default_rpm = {default:g} must lie within reference.speeds_rpm "
                          f"[{speeds[0]:g}, {speeds[-1]:g}] (the speeds the governor has models for)")
    mpc = vals["mpc"]
    if mpc["control_horizon"] >= mpc["prediction_horizon"]:
        raise DesignError(
            f"{source}: mpc.control_horizon ({mpc['control_horizon']}) must be below "
            f"mpc.prediction_horizon ({mpc['prediction_horizon']})"
        )
    lim = vals["limits"]
    if not lim["boost_min_kpa"] < lim["boost_max_kpa"]:
        raise DesignError(f"{source}: limits.boost_min_kpa ({lim['boost_min_kpa']:g}) must be below "
                          f"limits.boost_max_kpa ({lim['boost_max_kpa']:g}): the plausible boost readings")
    if not lim["overspeed_resume_factor"] < lim["overspeed_factor"]:
        raise DesignError(f"{source}: limits.overspeed_resume_factor ({lim['overspeed_resume_factor']:g}) must be below "
                          f"limits.overspeed_factor ({lim['overspeed_factor']:g}): the fuel comes back below the cut")
    tm = vals["timing"]
    per_cycle = 720.0 / tm["control_interval_deg"]
    if abs(per_cycle - round(per_cycle)) > 1e-9:
        raise DesignError(f"{source}: timing.control_interval_deg = {tm['control_interval_deg']:g} must divide the "
                          "720 deg cycle (720 / cylinders: one control step per firing)")
    if tm["control_phase_deg"] > tm["control_interval_deg"]:
        raise DesignError(f"{source}: timing.control_phase_deg = {tm['control_phase_deg']:g} must be at most "
                          f"timing.control_interval_deg ({tm['control_interval_deg']:g}): the step runs within the "
                          "firing interval before its TDC")
    return DesignParams(
        speeds_rpm=speeds, default_rpm=default, droop_pct=vals["reference"]["droop_pct"], prediction_horizon=mpc["prediction_horizon"], control_horizon=mpc["control_horizon"],
        gamma_y=mpc["gamma_y"], gamma_u=mpc["gamma_u"], feedback_gain=mpc["feedback_gain"],
        input_delay_steps=mpc["input_delay_steps"],
        observer_linear=ObserverGains(**vals["observer_linear"]),
        observer_nonlinear=ObserverGains(**vals["observer_nonlinear"]),
        pid_tau_c_factor=vals["pid"]["tau_c_factor"], pid_tf_s=vals["pid"]["tf_s"],
        **vals["limits"], **vals["verdict"], **vals["timing"], **vals["start"],
        excitation_fraction=vals["identification"]["excitation_fraction"],
        hold_firings=vals["identification"]["hold_firings"],
        identification_duration_s=vals["identification"]["duration_s"],
        source=source,
    )


def load_design_params(path: str | Path | None = None) -> DesignParams:
    """Read and validate a design parameter file (default: the packaged ``design.toml``)."""
    path = Path(path) if path is not None else DEFAULT_PATH
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise DesignError(f"cannot read design parameter file {path}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise DesignError(f"{path}: not a UTF-8 text file") from None
    except tomllib.TOMLDecodeError as exc:
        raise DesignError(f"{path}: not valid TOML: {exc}") from None
    return design_from_dict(raw, source=str(path))
