"""A float controller as a governor of the one loop: the start mode, the limiter and the step at
the control point (the paper's software study, §IV-A).

The start mode: open-loop cranking fuel until ``closed_loop_rpm``, then closed loop with the
observer started at the measured speed; the limiter ``0 <= u <= u_lmt`` with the smoke limit from
the boost sensor; the overspeed protection as the firmware has it (``dg_gov.c``: no fuel once the
measured speed is above ``overspeed_factor`` x rated, fuel again once it is below
``overspeed_resume_factor`` x rated, the state kept in between); a controller only computes its
step (:class:`controllers.base.Controller`).
"""

from __future__ import annotations

import math
import time

import numpy as np

from codegen.calrows import smoke_limit_mg
from controllers.base import Controller, Measurement
from controllers.config import DesignParams
from controllers.design import step_speed_rpm
from plant.params import EngineParams
from plant.scenarios import Scenario

from hil.loop.protocol import ControlPointGovernor, Decision


def fuel_limit(dp: DesignParams, p_im_pa: float) -> float:
    """u_lmt(t): smoke limit from the boost sensor, and u_max."""
    smoke = smoke_limit_mg(dp, p_im_pa)
    return min(dp.u_max_mg, smoke)


class FloatGovernor(ControlPointGovernor):
    """``ctrl`` (a float controller) deciding at every control point.

    Parameters
    ----------
    ctrl : controllers.base.Controller
        The float controller; it computes only its step (the start mode, the limiter and the
        overspeed cut are the governor's).
    dp : controllers.config.DesignParams
        The design's parameters: cranking fuel, fuel and smoke limits, prediction horizon, control
        interval, droop and the overspeed cut and resume factors.
    ecu_inputs : bool
        Quantise the measurements as the ECU sees them (h in whole microseconds, boost in whole
        pascals, the speed recomputed from that h), so that a float controller and the firmware get
        identical inputs.
    """

    def __init__(self, ctrl: Controller, dp: DesignParams, *, ecu_inputs: bool = False):
        self.ctrl, self.dp, self.ecu_inputs = ctrl, dp, ecu_inputs
        self.horizon = np.arange(1, dp.prediction_horizon + 1)
        self.closed = False
        self.started = False
        self.u_applied = 0.0
        self.droop_rpm_per_mg = 0.0
        self.cut = False  # the overspeed cut is on (the firmware's DG_MODE_OVERSPEED)
        self.cut_rpm = self.resume_rpm = math.inf

    def begin(self, eng, scenario: Scenario, params: EngineParams, t0_s: float) -> None:
        """Before the first step: the start mode, the droop and the overspeed cut set for this run.

        A warm start governs in closed loop from the first step; the droop (r/min per mg) and the
        cut and resume speeds (r/min) follow from the engine's rating; the cut starts off.

        Parameters
        ----------
        eng : plant.engine.CylinderEngine
            The engine the loop steps (not read here).
        scenario : plant.scenarios.Scenario
            The run's scenario (a start from rest begins in the open-loop start mode).
        params : plant.params.EngineParams
            The engine's parameters (its rated speed, r/min, and rated fuel, mg).
        t0_s : float
            The first instant the governor sees, s (0: a governor at the control point gets no
            pre-roll).
        """
        self.closed = not scenario.start_from_rest
        # speed droop (reference.droop_pct): the setting falls by droop % of rated speed per rated fuel
        self.droop_rpm_per_mg = self.dp.droop_pct / 100.0 * params.rated.speed_rpm / params.rated.fuel_mg
        self.cut = False
        self.cut_rpm = self.dp.overspeed_factor * params.rated.speed_rpm
        self.resume_rpm = self.dp.overspeed_resume_factor * params.rated.speed_rpm

    def _first_fuel_mg(self, scenario: Scenario, params: EngineParams) -> float:
        self.u_applied = self.dp.cranking_fuel_mg if scenario.start_from_rest else scenario.initial_fuel_mg(params)
        return self.u_applied

    def _control(self, rec, scenario: Scenario) -> Decision:
        dp = self.dp
        x, h, t, boost = rec.measured_speed_rpm, rec.measured_h_s, rec.time_s, rec.p_im_pa
        if self.ecu_inputs and not rec.stalled:
            h = round(h * 1e6) * 1e-6
            x = step_speed_rpm(h, self.dp.control_interval_deg)
            boost = float(round(boost))
        u_lmt = fuel_limit(dp, boost)
        if rec.stalled:
            x, h = 0.0, math.inf
        if not self.closed and x >= scenario.closed_loop_rpm:
            self.closed = True
        ct = 0.0
        if self.closed and not rec.stalled:
            if not self.started:
                self.ctrl.start(x, self.u_applied)
                self.started = True
            tg = scenario.telegraph
            ref = tg.projected_rpm(t, h * self.horizon)  # causal: what the ECU knows now
            off = self.droop_rpm_per_mg * max(self.u_applied, 0.0)  # 0: isochronous
            m = Measurement(t, x, h, self.u_applied, u_lmt, ref - off if off else ref, float(tg.reference_rpm(t)) - off,
                            tg.target_rpm(t) - off, tg.ramp_rpm_per_s, boost)
            t0 = time.perf_counter()
            u_cmd = self.ctrl.step(m)
            ct = time.perf_counter() - t0
        else:
            u_cmd = dp.cranking_fuel_mg if not self.closed else 0.0
        if x > self.cut_rpm:  # overspeed protection with hysteresis, as dg_gov.c
            self.cut = True
        elif x < self.resume_rpm:
            self.cut = False
        self.u_applied = 0.0 if self.cut else min(max(u_cmd, 0.0), u_lmt)
        tel = self.ctrl.telemetry() if self.started else {}
        return Decision(self.u_applied, u_cmd, u_lmt, self.closed, x, h, boost, tel.get("z2_rpm_s", math.nan),
                        tel.get("z1_rpm", math.nan), ct)
