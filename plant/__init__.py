"""Engine models: the cylinder-by-cylinder mean-value engine (paper eqs 1–14), the classic mean-value
model, the gas path, the shaft's loads, and the operating-condition scenarios.

- :mod:`~plant.engine`: :class:`CylinderEngine`, crank-angle resolved, put together from
  :mod:`~plant.cylinders` (pressure traces, events, injection commands), :mod:`~plant.crank` (a
  step's integration), :mod:`~plant.gaspath` (manifolds, turbocharger), :mod:`~plant.crankview`
  (a step's geometry and the sensor view) and :mod:`~plant.record` (records, the trace);
- :mod:`~plant.mvem`: the classic mean-value engine and the steady state against a load;
- :mod:`~plant.params`: the engine file (``engine.toml``), validated;
- :mod:`~plant.scenarios`: the scenario catalog, made of :mod:`~plant.schedules` (telegraph, load).
"""

from .cycle import crank_slider
from .engine import CommandStatus, CylinderEngine, FiringRecord
from .loads import LoadState
from .mvem import MeanValueEngine, equilibrium_fuel_mg
from .params import EngineParams, ParameterError, describe, load_engine_params, params_from_dict, to_dict
from .scenarios import LoadSchedule, Scenario, ScenarioError, Telegraph, catalog, scenario

__all__ = ["CommandStatus", "CylinderEngine", "EngineParams", "FiringRecord", "LoadSchedule", "LoadState",
           "MeanValueEngine", "ParameterError", "Scenario", "ScenarioError", "Telegraph", "catalog", "crank_slider",
           "describe", "equilibrium_fuel_mg", "load_engine_params", "params_from_dict", "scenario", "to_dict"]
