"""The sections of ``engine.toml``: one frozen dataclass each, every field with its allowed range in
its metadata (``_num``, ``_int``), which :mod:`plant.params` checks on load. Derived quantities
(areas, volumes, the rated torque) are properties of the section they belong to.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

__all__ = ["Alternator", "Combustion", "Friction", "Geometry", "Inertia", "Injector", "Manifolds", "ParameterError",
           "Propeller", "Rated", "Sensors", "Starter", "Turbo", "Valves"]


class ParameterError(ValueError):
    """A parameter file is malformed or a value is outside its allowed range."""


def _num(lo: float, hi: float, *, lo_open: bool = False, hi_open: bool = False) -> Any:
    return field(metadata={"range": (lo, hi, lo_open, hi_open)})


def _int(lo: int, hi: int) -> Any:
    return field(metadata={"range": (lo, hi, False, False), "int": True})


@dataclass(frozen=True)
class Rated:
    power_w: float = _num(1e3, 10e6)
    speed_rpm: float = _num(100.0, 5000.0)
    fuel_mg: float = _num(1.0, 5000.0)


@dataclass(frozen=True)
class Geometry:
    cylinders: int = _int(6, 6)
    firing_order: tuple[int, ...] = field(metadata={"int_list": True})
    bore_m: float = _num(0.05, 0.5)
    stroke_m: float = _num(0.05, 0.8)
    conrod_m: float = _num(0.1, 2.0)
    compression_ratio: float = _num(8.0, 25.0)

    @property
    def crank_radius_m(self) -> float:
        return 0.5 * self.stroke_m

    @property
    def piston_area_m2(self) -> float:
        return math.pi / 4.0 * self.bore_m**2

    @property
    def displacement_cyl_m3(self) -> float:
        return self.piston_area_m2 * self.stroke_m

    @property
    def displacement_m3(self) -> float:
        return self.displacement_cyl_m3 * self.cylinders

    @property
    def clearance_m3(self) -> float:
        return self.displacement_cyl_m3 / (self.compression_ratio - 1.0)


@dataclass(frozen=True)
class Valves:
    evo_deg: float = _num(90.0, 180.0)
    ivo_deg: float = _num(300.0, 360.0)
    evc_deg: float = _num(360.0, 420.0)
    ivc_deg: float = _num(540.0, 620.0)
    blowdown_deg: float = _num(5.0, 120.0)


@dataclass(frozen=True)
class Combustion:
    polytropic_compression: float = _num(1.2, 1.45)
    polytropic_expansion: float = _num(1.15, 1.45)
    q_lhv_j_per_kg: float = _num(30e6, 50e6)
    afr_stoich: float = _num(10.0, 20.0)
    wiebe_a: float = _num(1.0, 12.0)
    wiebe_m: float = _num(0.0, 5.0)
    duration_deg: float = _num(10.0, 150.0)
    ignition_delay_ms: float = _num(0.0, 5.0)
    kt1: float = _num(-1e-6, 1e-6)
    kt2: float = _num(-1e-3, 1e-3)
    kt3: float = _num(0.0, 2.0)
    kt4: float = _num(0.0, 2.0)
    kt5: float = _num(0.0, 10.0)
    kt6: float = _num(-10.0, 0.0, hi_open=True)
    cycle_variation: float = _num(0.0, 0.2)


@dataclass(frozen=True)
class Manifolds:
    p_ambient_pa: float = _num(50e3, 120e3)
    t_ambient_k: float = _num(230.0, 330.0)
    t_intake_k: float = _num(250.0, 400.0)
    v_intake_m3: float = _num(1e-3, 1.0)
    v_exhaust_m3: float = _num(1e-3, 1.0)
    volumetric_efficiency: float = _num(0.5, 1.1)
    r_air_j_per_kg_k: float = _num(250.0, 320.0)
    r_exhaust_j_per_kg_k: float = _num(250.0, 320.0)
    exhaust_heat_fraction: float = _num(0.05, 0.6)
    intake_loss_coeff: float = _num(0.0, 10.0)


@dataclass(frozen=True)
class Turbo:
    speed_ref_rpm: float = _num(5e3, 300e3)
    pressure_coeff: float = _num(0.1, 6.0)
    flow_ref_kg_s: float = _num(0.01, 20.0)
    compressor_efficiency: float = _num(0.3, 0.9)
    turbine_area_m2: float = _num(1e-5, 0.1)
    turbine_efficiency: float = _num(0.3, 0.9)
    inertia_kg_m2: float = _num(1e-6, 0.1)
    bearing_loss_coeff: float = _num(0.0, 1e-2)
    cp_air_j_per_kg_k: float = _num(900.0, 1200.0)
    cp_exhaust_j_per_kg_k: float = _num(900.0, 1400.0)
    gamma_air: float = _num(1.2, 1.45)
    gamma_exhaust: float = _num(1.2, 1.45)


@dataclass(frozen=True)
class Friction:
    kf1: float = _num(0.0, 100.0)
    kf2: float = _num(0.0, 1e4)
    kf3: float = _num(0.0, 1e6)


@dataclass(frozen=True)
class Inertia:
    engine_kg_m2: float = _num(0.01, 1e4)
    load_kg_m2: float = _num(0.0, 1e4)


@dataclass(frozen=True)
class Alternator:
    """The generator set's alternator: on the shaft in place of gearbox and propeller."""

    inertia_kg_m2: float = _num(0.0, 1e4)
    efficiency: float = _num(0.5, 1.0, lo_open=True)


@dataclass(frozen=True)
class Propeller:
    torque_coeff: float = _num(0.001, 0.2)
    diameter_m: float = _num(0.1, 10.0)
    water_density_kg_m3: float = _num(950.0, 1100.0)


@dataclass(frozen=True)
class Injector:
    flow_mg_per_ms: float = _num(1.0, 5000.0)
    dead_time_us: float = _num(0.0, 2000.0)
    fuel_max_mg: float = _num(1.0, 5000.0)
    pulse_max_us: float = _num(100.0, 20000.0)
    soi_min_deg: float = _num(-60.0, 30.0)
    soi_max_deg: float = _num(-60.0, 30.0)
    soi_nominal_deg: float = _num(-60.0, 30.0)

    def fuel_mg_from_pulse(self, pulse_us: float) -> float:
        """Fuel mass of a pulse of ``pulse_us`` µs (linear injector characteristic)."""
        return max(0.0, pulse_us - self.dead_time_us) * self.flow_mg_per_ms * 1e-3

    def pulse_us_from_fuel(self, fuel_mg: float) -> float:
        """Pulse width that delivers ``fuel_mg``; 0 µs for no fuel."""
        if fuel_mg <= 0.0:
            return 0.0
        return self.dead_time_us + fuel_mg / self.flow_mg_per_ms * 1e3


@dataclass(frozen=True)
class Starter:
    torque_nm: float = _num(0.0, 1e5)
    free_speed_rpm: float = _num(10.0, 2000.0)
    cutout_rpm: float = _num(10.0, 2000.0)
    initial_speed_rpm: float = _num(10.0, 1000.0)


@dataclass(frozen=True)
class Sensors:
    teeth: int = _int(12, 360)
    missing_teeth: int = _int(1, 3)
    first_tooth_deg: float = _num(0.0, 360.0, hi_open=True)
    cam_edge_deg: float = _num(0.0, 720.0, hi_open=True)
    tooth_jitter_us: float = _num(0.0, 100.0)
    speed_noise_rpm: float = _num(0.0, 100.0)
