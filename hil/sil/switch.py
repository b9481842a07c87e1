"""The one call that closes a loop over any transport (:data:`hil.loop.transport.TRANSPORTS`): the
float controller at the control point, the firmware called directly, or the firmware over the SIL
bus. The table of the transports and the laws each runs is :mod:`hil.loop.transport`; this call sits
in :mod:`hil.sil` because the SIL transport is built here (hil/README.md, Layers)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from controllers.registry import make_controller
from plant.params import load_engine_params

from hil.host.build import load
from hil.loop.direct import DirectFirmware
from hil.loop.firing import run_loop
from hil.loop.governor import FloatGovernor
from hil.loop.record import Run
from hil.loop.transport import LoopRequest
from hil.loop.verdict import Expect, parse_expect
from hil.sil.effects import Effects, Faults, expectation
from hil.sil.run import SilResult, run_sil


@dataclass
class LoopOutcome:
    """A closed loop's judged run, with what ran it.

    Attributes
    ----------
    run : Run
        The judged run.
    governor : Governor or None
        The governor that ran it (float, direct).
    sil : SilResult or None
        The bench's result (sil: counters, what the ECU reported, the frame logs).
    """

    run: Run
    governor: Any = None
    sil: SilResult | None = None


def close_loop(req: LoopRequest) -> LoopOutcome:
    """Close the loop ``req`` asks for over its transport and judge it.

    Parameters
    ----------
    req : LoopRequest
        The transport, the law, the scenario, the seed and what that transport takes
        (:class:`hil.loop.transport.LoopRequest`, checked when it is made).

    Returns
    -------
    LoopOutcome
        The judged run, and the governor (float, direct) or the bench's result (sil).
    """
    params = req.params if req.params is not None else load_engine_params()
    if req.transport == "float":
        ctrl = make_controller(req.governor, req.design)
        gov = FloatGovernor(ctrl, req.design.params)
        exp = parse_expect(req.expect) or Expect("governed")
        res = run_loop(gov, ctrl.name, req.scenario, req.seed, params=params, expect=exp, limits=req.limits,
                       on_row=req.on_row(gov) if req.on_row is not None else None)
        return LoopOutcome(res.run, gov)
    if req.transport == "direct":
        gov = DirectFirmware(req.governor)
        if req.calibrate is not None:
            req.calibrate(gov.ecu.lib)
        res = run_loop(gov, req.governor, req.scenario, req.seed, params=params,
                       expect=expectation(req.expect, Faults(), Effects()), limits=req.limits,
                       on_row=req.on_row(gov) if req.on_row is not None else None)
        return LoopOutcome(res.run, gov)
    attach = None
    if req.calibrate is not None:
        lib = load("release").lib

        def attach(interface, channel):  # the ECU node is made (its page reset): calibrate it
            req.calibrate(lib)
            return []
    bench = run_sil(req.governor, req.scenario, req.seed, params=params,
                    faults=req.faults if req.faults is not None else Faults(),
                    effects=req.effects if req.effects is not None else Effects(),
                    limits=req.limits, expect=req.expect, log=req.log, attach=attach)
    return LoopOutcome(bench.run, sil=bench)
