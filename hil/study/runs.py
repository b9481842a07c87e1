"""The software study (paper §IV-A): the float controllers over the scenario catalog, each run in
the one closed loop (:mod:`hil.loop.firing`) with the float governor (:mod:`hil.loop.governor`:
the start mode, the limiter, the step at the control point). Identification, which makes the
design file, is in :mod:`controllers.identify`.
"""

from __future__ import annotations

from controllers import registry
from controllers.base import Controller
from controllers.config import DesignError
from controllers.design import Design
from plant.params import EngineParams, load_engine_params
from plant.scenarios import Scenario

from hil.loop.firing import run_loop
from hil.loop.governor import FloatGovernor, fuel_limit  # noqa: F401  (fuel_limit: the study's limiter)
from hil.loop.record import Recorder, Run
from hil.loop.verdict import Expect, Limits, parse_expect

# the study's names from where they are defined (the registry, identification, the record)
from controllers.identification import identify  # noqa: E402,F401
from controllers.registry import CONTROLLER_NAMES  # noqa: E402,F401


# the tuned laws (``dieselgov tune``): the registry's entries outside the study's default set, run when
# the design has what each needs; against them the SIMC PID ("PID") stays as the labelled reference
TUNED_PIDS = tuple(c.name for c in registry.CONTROLLERS if not c.study)
SIMC_LABEL = "PID (SIMC, textbook reference)"


def tuned_pids(design: Design) -> tuple[str, ...]:
    """The tuned laws ``design`` has (none for a design file made by ``dieselgov identify``).

    Parameters
    ----------
    design : Design
        The design file's contents.

    Returns
    -------
    tuple of str
        The registry's non-study laws whose factory accepts ``design``, in the registry's order.
    """
    out = []
    for name in TUNED_PIDS:
        try:
            registry.make_controller(name, design)
        except DesignError:  # the design lacks its gains (controllers.registry._require)
            continue
        out.append(name)
    return tuple(out)


def study_controllers(design: Design) -> tuple[str, ...]:
    """The study's controllers for ``design``: the default set, then the tuned laws it has.

    Parameters
    ----------
    design : Design
        The design file's contents.

    Returns
    -------
    tuple of str
        Registry names, in the study's order.
    """
    return tuple(CONTROLLER_NAMES) + tuned_pids(design)


def make_controller(name: str, design: Design) -> Controller:
    """The float controller ``name`` (controllers/registry.py) for ``design``.

    Parameters
    ----------
    name : str
        A registry name.
    design : Design
        The design file's contents.

    Returns
    -------
    controllers.base.Controller
        The float controller.
    """
    return registry.make_controller(name, design)


# --------------------------------------------------------------------------- the runs --
def simulate(controller: Controller | str, scenario: Scenario, seed: int, *, design: Design,
             params: EngineParams | None = None, ecu_inputs: bool = False, expect: str | Expect | None = None,
             limits: Limits | None = None, recorder: Recorder | None = None) -> Run:
    """Run the float ``controller`` over ``scenario`` in the one loop and judge it.

    The governor is :class:`hil.loop.governor.FloatGovernor` (start mode, limiter, the step at the
    control point); the loop commands every firing, so every firing is due, from the first.

    Parameters
    ----------
    controller : Controller or str
        The float controller, or its registry name.
    scenario : plant.scenarios.Scenario
        The operating condition.
    seed : int
        The plant's noise seed.
    design : Design
        The design the controller is made from.
    params : plant.params.EngineParams, optional
        The engine (default ``plant/engine.toml``).
    ecu_inputs : bool
        Quantise the measurements as the ECU sees them (h in whole microseconds, boost in whole
        pascals), so that a float controller and the firmware get identical inputs.
    expect : str or Expect, optional
        The documented outcome (default governed).
    limits : Limits, optional
        The verdict's band and overspeed limit.
    recorder : Recorder, optional
        Where the rows go (default in memory).

    Returns
    -------
    Run
        The judged run.
    """
    params = params if params is not None else load_engine_params()
    exp = parse_expect(expect) or Expect("governed")
    ctrl = make_controller(controller, design) if isinstance(controller, str) else controller
    gov = FloatGovernor(ctrl, design.params, ecu_inputs=ecu_inputs)
    return run_loop(gov, ctrl.name, scenario, seed, params=params, expect=exp, limits=limits, recorder=recorder).run
