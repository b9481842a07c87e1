"""The identification stage: open-loop experiments on the engine model at every reference speed,
the least-squares fits (:mod:`controllers.identify`), and the design they make
(:class:`controllers.design.Design`, written as ``build/design/design.json`` by ``dieselgov
identify``; the PID by the SIMC rules on the middle speed's model).
"""

from __future__ import annotations

import numpy as np

from controllers.config import DesignParams, load_design_params
from controllers.design import Design, LinearModel, NonlinearModel
from controllers.identify import Fit, fit_linear, fit_nonlinear
from controllers.pid import simc_gains
from plant.engine import CylinderEngine
from plant.loads import LoadState
from plant.mvem import equilibrium_fuel_mg
from plant.params import EngineParams, load_engine_params


def identification_data(params: EngineParams, dp: DesignParams, speed_rpm: float, *, seed: int) -> tuple:
    """Per-firing (x, h, u) of the engine on its propeller curve near ``speed_rpm``, open loop.

    Random fuel steps of ±excitation_fraction are held for hold_firings each.

    Parameters
    ----------
    params : EngineParams
        The engine.
    dp : DesignParams
        The design parameters (duration, excitation, hold).
    speed_rpm : float
        The reference speed the data is taken around, r/min.
    seed : int
        The run's seed.

    Returns
    -------
    tuple of ndarray
        (x r/min, h s, u mg), one entry per firing.
    """
    f0, _ = equilibrium_fuel_mg(params, speed_rpm, LoadState())
    rng = np.random.default_rng([seed, int(speed_rpm)])
    eng = CylinderEngine(params, seed=seed, speed_rpm=speed_rpm, fuel_mg=f0, record=False)
    soi = params.injector.soi_nominal_deg
    xs, hs, us = [], [], []
    u = f0
    rec = eng.step_firing()
    k = 0
    while eng.time_s < dp.identification_duration_s:
        if k % dp.hold_firings == 0:
            u = min(f0 * (1.0 + dp.excitation_fraction * rng.choice((-1.0, 1.0))), params.injector.fuel_max_mg)
        eng.inject(rec.next_cylinder, soi, fuel_mg=u)
        xs.append(rec.measured_speed_rpm)
        hs.append(rec.measured_h_s)
        us.append(u)
        rec = eng.step_firing()
        k += 1
    return np.array(xs), np.array(hs), np.array(us)


def identify(params: EngineParams | None = None, dp: DesignParams | None = None, *, seed: int = 0,
             progress: bool = False) -> Design:
    """Identify the models at every reference speed and assemble the design (PID by SIMC).

    Parameters
    ----------
    params : EngineParams, optional
        The engine (default the packaged ``plant/engine.toml``).
    dp : DesignParams, optional
        The design parameters (default ``controllers/design.toml``).
    seed : int
        The identification runs' seed.
    progress : bool
        Show a progress bar.

    Returns
    -------
    Design
        The models, their fits and the SIMC PID.
    """
    from tqdm import tqdm

    params = params if params is not None else load_engine_params()
    dp = dp if dp is not None else load_design_params()
    fits: dict[str, Fit] = {}
    runs, linear = [], []
    for speed in tqdm(dp.speeds_rpm, desc="identify", unit="speed", disable=not progress):
        x, h, u = identification_data(params, dp, speed, seed=seed)
        fit = fit_linear(x, h, u, label=f"{speed:g} r/min", delay=dp.input_delay_steps)
        fits[f"linear_{speed:g}"] = fit
        linear.append(LinearModel(speed, fit["B"], fit["C"]))
        runs.append((x, h, u))
    nl = fits["nonlinear"] = fit_nonlinear(runs, delay=dp.input_delay_steps)
    nonlinear = NonlinearModel(nl["A0"], nl["B0"], nl["g0"])
    middle = linear[(len(linear) - 1) // 2]
    pid = simc_gains(middle, tau_c_factor=dp.pid_tau_c_factor, tf_s=dp.pid_tf_s)
    inj, sen = params.injector, params.sensors
    engine = {
        "rated_speed_rpm": params.rated.speed_rpm, "cylinders": params.geometry.cylinders,
        "firing_order": list(params.geometry.firing_order), "fuel_max_mg": inj.fuel_max_mg,
        "injector_flow_mg_per_ms": inj.flow_mg_per_ms, "injector_dead_time_us": inj.dead_time_us,
        "pulse_max_us": inj.pulse_max_us, "soi_nominal_deg": inj.soi_nominal_deg, "teeth": sen.teeth,
        "missing_teeth": sen.missing_teeth, "first_tooth_deg": sen.first_tooth_deg, "cam_edge_deg": sen.cam_edge_deg,
        "rated_fuel_mg": params.rated.fuel_mg,
    }
    return Design(dp, nonlinear, tuple(linear), pid, fits, engine)
