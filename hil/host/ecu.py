"""Python faces of the host-built firmware (``hil.host.build``).

* :class:`CGovernor` — the firmware's governor task as a :class:`controllers.base.Controller`,
  so the study's loop can close around it exactly as around the float controllers.
* :class:`Ecu` — the whole ECU application: crank/cam edges in, injection commands out; frames
  through the firmware's CAN layer (``dg_comm_rx``) with :meth:`Ecu.receive`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controllers.base import Controller, Measurement
from controllers.registry import firmware_code, spec

from hil.host.build import load
from hil.canbus import choice_value


def _q(value: float, frac: int) -> int:
    """A value in Qfrac, saturated to int32 as a receiving ECU would saturate it."""
    q = round(value * (1 << frac)) if math.isfinite(value) else (0 if math.isnan(value) else math.copysign(2**31, value))
    return int(max(-(2**31), min(2**31 - 1, q)))


class CGovernor(Controller):
    """The fixed-point governor (``dg_gov_step``) behind the float controllers' interface."""

    def __init__(self, select: str = "DOLMMPC", *, variant: str = "release"):
        self.mod = load(variant)
        self.ffi, self.lib = self.mod.ffi, self.mod.lib
        self.select = firmware_code(select, self.lib)
        self.name = f"{select}-C"
        self.g = self.ffi.new("dg_gov_t *")
        self.inp = self.ffi.new("dg_gov_in_t *")
        self.out = self.ffi.new("dg_gov_out_t *")
        self.fx, self.fu, self.fd = self.lib.DG_F_X, self.lib.DG_F_U, self.lib.DG_F_D

    def start(self, x_rpm: float, u_mg: float) -> None:
        # the governor's power-up: the released calibration (the working page is the module's, shared with
        # every ECU and governor of this process: a run that calibrated it live must leave nothing here)
        self.lib.dg_cal_reset()
        self.lib.dg_gov_init(self.g, self.select, _q(u_mg, self.fu), 1)

    def step_raw(self, *, h_us: int, ref_rpm: float, target_rpm: float, ramp_rpm_per_s: float, boost_pa: int):
        """One firmware step from ECU-side inputs; returns the output struct."""
        i = self.inp
        i.h_us = max(0, min(int(h_us), 2**32 - 1))
        i.ref_x = _q(ref_rpm, self.fx)
        i.target_x = _q(target_rpm, self.fx)
        i.ramp_x = _q(ramp_rpm_per_s, self.fx)
        i.boost_pa = max(0, min(int(boost_pa), 2**32 - 1))
        self.lib.dg_gov_step(self.g, i, self.out)
        return self.out

    def step(self, m: Measurement) -> float:
        if math.isnan(m.ref_rpm) or math.isnan(m.boost_pa):
            raise ValueError("the firmware needs the reference, target, ramp and boost in the measurement")
        out = self.step_raw(h_us=round(m.h_s * 1e6), ref_rpm=m.ref_rpm, target_rpm=m.target_rpm,
                            ramp_rpm_per_s=m.ramp_rpm_per_s, boost_pa=round(m.boost_pa))
        return out.u_cmd / (1 << self.fu)

    def telemetry(self) -> dict[str, float]:
        return {"z1_rpm": self.out.z1 / (1 << self.fx), "z2_rpm_s": self.out.z2 / (1 << self.fd),
                "model": float(self.out.table)}

    @property
    def status(self) -> int:
        return int(self.g.status)


# The status word's bits (dg_status.h), in bit order: Ecu.faults names the ones set.
FAULT_NAMES = ("SYNC_LOSS", "TOOTH_TIME", "CAM", "OVERSPEED", "STALL", "STALE_INPUT", "ARITH", "BAD_INPUT",
               "REF_TIMEOUT", "UNDERSPEED")


@dataclass(frozen=True)
class Injection:
    cylinder: int
    soi_deg: float
    pulse_us: int
    fuel_mg: float
    tdc_deg: float


class Ecu:
    """The ECU application (``dg_ecu_*``): feed edges, collect injection commands."""

    def __init__(self, select: str = "DOLMMPC", *, variant: str = "release"):
        self.mod = load(variant)
        self.ffi, self.lib = self.mod.ffi, self.mod.lib
        self.e = self.ffi.new("dg_ecu_t *")
        self._inj = self.ffi.new("dg_injection_t *")
        self.lib.dg_ecu_init(self.e, firmware_code(select, self.lib))
        self.fx, self.fu = self.lib.DG_F_X, self.lib.DG_F_U
        self.comm = self.ffi.new("dg_comm_t *")  # the CAN layer's state, for receive()
        self.lib.dg_comm_init(self.comm)
        if spec(select).on_ecu:  # the law in force, as SpeedReference's Governor names it
            self.comm.governor = choice_value("SpeedReference", "Governor", select)
        self._out = self.ffi.new("dg_frame_t[]", self.lib.DG_COMM_TX_FRAMES)

    def receive(self, frame_id: int, data: bytes) -> list[tuple[int, bytes]]:
        """A received CAN frame through the firmware's CAN layer (E2E check, unpacking, dispatch);
        returns the frames the ECU sends in answer, as (ID, 8 bytes)."""
        data = bytes(data)
        n = self.lib.dg_comm_rx(self.comm, self.e, int(frame_id), data, len(data), self._out)
        return [(int(self._out[i].id), bytes(self.ffi.buffer(self._out[i].data, self._out[i].len))) for i in range(n)]

    def warm_start(self, fuel_mg: float) -> None:
        """Take over an engine already running on ``fuel_mg``: closed loop from the first step."""
        self.lib.dg_ecu_warm_start(self.e, _q(fuel_mg, self.fu))

    def set_reference(self, target_rpm: float, ramp_rpm_per_s: float) -> None:
        self.lib.dg_ecu_set_reference(self.e, _q(target_rpm, self.fx), _q(ramp_rpm_per_s, self.fx))

    def set_boost(self, boost_pa: float) -> None:
        self.lib.dg_ecu_set_boost(self.e, max(0, min(int(round(boost_pa)), 2**32 - 1)))

    def tooth(self, t_us: int) -> Injection | None:
        """A crank edge at ``t_us`` (wrapped to 32 bits); an Injection when a control step ran."""
        if not self.lib.dg_ecu_tooth(self.e, int(t_us) & 0xFFFFFFFF, self._inj):
            return None
        j = self._inj
        return Injection(int(j.cylinder), j.soi_deg10 / 10.0, int(j.pulse_us), j.fuel_q / (1 << self.fu),
                         j.tdc_deg10 / 10.0)

    def teeth(self, times_us: list[int]) -> Injection | None:
        """Crank edges in order (times already in [0, 2**32)): the last Injection of the control
        steps they ran, or None (as :meth:`tooth` called for each)."""
        # one call into the firmware for all of them (dg_ecu_teeth: each edge as dg_ecu_tooth; *out
        # is the last step's); cffi passes the list as a temporary uint32_t array
        if not self.lib.dg_ecu_teeth(self.e, times_us, len(times_us), self._inj):
            return None
        return self._injection()

    def _injection(self) -> Injection:
        j = self._inj
        return Injection(int(j.cylinder), j.soi_deg10 / 10.0, int(j.pulse_us), j.fuel_q / (1 << self.fu),
                         j.tdc_deg10 / 10.0)

    def cam(self, t_us: int) -> None:
        self.lib.dg_ecu_cam(self.e, int(t_us) & 0xFFFFFFFF)

    def check(self, now_us: int) -> int:
        return int(self.lib.dg_ecu_check(self.e, int(now_us) & 0xFFFFFFFF))

    @property
    def status(self) -> int:
        return int(self.e.status)

    @property
    def speed_rpm(self) -> float:
        return self.e.last.x / (1 << self.fx)

    @property
    def mode(self) -> int:
        return int(self.e.last.mode)

    @property
    def faults(self) -> tuple[str, ...]:
        """The names of the status bits set (FAULT_NAMES)."""
        return tuple(name for bit, name in enumerate(FAULT_NAMES) if self.status >> bit & 1)

    @property
    def reference_rpm(self) -> float:
        """The reference in force (ramped toward the target), r/min."""
        return getattr(self.e, "in").ref_x / (1 << self.fx)

    @property
    def target_rpm(self) -> float:
        """The target in force (the last valid SpeedReference's, or the default), r/min."""
        return getattr(self.e, "in").target_x / (1 << self.fx)
