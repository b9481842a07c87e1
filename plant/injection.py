"""The injection rules of the cylinder-by-cylinder engine: what a command may ask for and how
its outcome is counted.

A command (cylinder, start of injection, fuel) applies to that cylinder's next combustion if it
is present before the crank reaches its start-of-injection angle; a cylinder whose injection
window closes (``injector.soi_max_deg``) without a command gets no fuel that cycle and
``Counters.missed`` says so. Out-of-range commands are rejected and counted, never clamped.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np

from .params import Injector

__all__ = ["CommandStatus", "Counters", "check_command", "is_real"]


class CommandStatus(enum.Enum):
    """Outcome of an injection command."""

    ACCEPTED = "accepted"
    REPLACED = "replaced"  # accepted, superseding a pending command for the same cylinder
    LATE = "late"  # the crank has passed the commanded start of injection
    BAD_CYLINDER = "bad cylinder"
    BAD_SOI = "start of injection out of range"
    BAD_FUEL = "fuel mass out of range"
    BAD_PULSE = "pulse width out of range"
    BAD_FORM = "give exactly one of fuel_mg and pulse_us, as finite numbers"
    WRONG_CYCLE = "the command names a cycle whose injection is not the next one"

    @property
    def accepted(self) -> bool:
        """The command was taken (accepted, or replacing a pending one)."""
        return self in (CommandStatus.ACCEPTED, CommandStatus.REPLACED)


@dataclass
class Counters:
    """Injection bookkeeping since the engine was created."""

    accepted: int = 0
    replaced: int = 0
    late: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    fired: int = 0
    missed: int = 0

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())

    def reject(self, status: CommandStatus) -> CommandStatus:
        """Count a rejected command by its status; returns the status."""
        self.rejected[status.name] = self.rejected.get(status.name, 0) + 1
        return status


def check_command(inj: Injector, n_cyl: int, cylinder, soi_deg, fuel_mg, pulse_us) -> tuple[
        CommandStatus | None, float]:
    """The checks of a command that need no engine state.

    Parameters
    ----------
    inj : Injector
        The injector's limits.
    n_cyl : int
        Number of cylinders.
    cylinder, soi_deg, fuel_mg, pulse_us
        The command as given to :meth:`plant.engine.CylinderEngine.inject`.

    Returns
    -------
    (CommandStatus or None, float)
        The reason for a rejection (None if the command is well formed and in range) and the
        fuel mass it delivers, mg (0.0 when rejected).
    """
    value = fuel_mg if pulse_us is None else pulse_us
    if type(cylinder) is not int and not isinstance(cylinder, np.integer) or not 1 <= cylinder <= n_cyl:
        return CommandStatus.BAD_CYLINDER, 0.0
    if (fuel_mg is None) == (pulse_us is None) or not (is_real(soi_deg) and is_real(value)):
        return CommandStatus.BAD_FORM, 0.0
    if not (inj.soi_min_deg <= soi_deg <= inj.soi_max_deg):
        return CommandStatus.BAD_SOI, 0.0
    if fuel_mg is not None and not (0.0 <= fuel_mg <= inj.fuel_max_mg):
        return CommandStatus.BAD_FUEL, 0.0
    if pulse_us is not None and not (0.0 <= pulse_us <= inj.pulse_max_us):
        return CommandStatus.BAD_PULSE, 0.0
    mass = float(fuel_mg) if fuel_mg is not None else inj.fuel_mg_from_pulse(float(pulse_us))
    if mass > inj.fuel_max_mg:  # a pulse inside pulse_max_us that delivers more than u_max
        return CommandStatus.BAD_PULSE, 0.0
    return None, mass


def is_real(v) -> bool:
    """A finite real number (bool and strings are not)."""
    t = type(v)
    if t is float or t is int:
        return math.isfinite(v) if t is float else True
    return isinstance(v, (np.floating, np.integer)) and bool(np.isfinite(v))
