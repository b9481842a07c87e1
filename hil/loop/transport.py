"""The transports of the one closed loop, and which laws each runs: the one table the study, the type
test, the campaign, the fingerprints and the CLI read (the call that closes a loop over any of them is
:func:`hil.sil.switch.close_loop`: the SIL transport is built in :mod:`hil.sil`, above the loop).

- ``float``: the float controller deciding at the control point
  (:class:`hil.loop.governor.FloatGovernor`); every law of ``controllers/registry.py``;
- ``direct``: the firmware's functions called directly (:class:`hil.loop.direct.DirectFirmware`);
  every law the firmware has (the registry's ``in_firmware``);
- ``sil``: the firmware behind its CAN mapping over a python-can bus (:mod:`hil.sil`); only the laws
  the telegraph's ``SpeedReference.Governor`` selects (the registry's ``on_ecu``).

Which laws a transport runs comes from the registry's fields alone, so that a new registry entry
reaches every runner and every list of choices with no edit here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

from controllers import registry
from controllers.registry import ControllerSpec

TRANSPORTS = ("float", "direct", "sil")


class TransportError(ValueError):
    """A transport that does not exist, or a law the transport cannot run."""


@dataclass(frozen=True)
class Transport:
    """One transport: its name, what it runs the law as, and which registry entries it accepts."""

    name: str
    runs_as: str  # how the law runs over it (the refusal's wording)
    accepts: Callable[[ControllerSpec], bool]
    refusal: str  # why a law it does not accept is refused


_TABLE = {
    "float": Transport("float", "the float controller", lambda s: True, ""),
    "direct": Transport("direct", "the firmware called directly", lambda s: s.in_firmware,
                        "the firmware has no {name}"),
    "sil": Transport("sil", "the firmware over the SIL bus", lambda s: s.on_ecu,
                     "{name} cannot run over the SIL bus: the ECU's CAN mapping selects only the laws of "
                     "SpeedReference.Governor"),
}


def transport(name: str) -> Transport:
    """The transport ``name``.

    Parameters
    ----------
    name : str
        One of :data:`TRANSPORTS`.

    Returns
    -------
    Transport
        Its row of the table.

    Raises
    ------
    TransportError
        If ``name`` is not a transport.
    """
    try:
        return _TABLE[name]
    except (KeyError, TypeError):
        raise TransportError(f"transport {name!r}; allowed: {', '.join(TRANSPORTS)}") from None


def governors(name: str) -> tuple[str, ...]:
    """The laws transport ``name`` runs, in the registry's order (over ``sil`` the ECU's default first).

    Parameters
    ----------
    name : str
        One of :data:`TRANSPORTS`.

    Returns
    -------
    tuple of str
        The registry names it accepts.

    Raises
    ------
    TransportError
        If ``name`` is not a transport.
    """
    t = transport(name)
    names = tuple(c.name for c in registry.CONTROLLERS if t.accepts(c))
    return tuple(n for n in registry.ECU_GOVERNORS if n in names) if name == "sil" else names


def check_governor(name: str, governor: str) -> None:
    """Refuse ``governor`` over transport ``name`` unless the transport runs it.

    Parameters
    ----------
    name : str
        One of :data:`TRANSPORTS`.
    governor : str
        A name of ``controllers/registry.py``.

    Raises
    ------
    TransportError
        If the transport or the law is unknown, or the transport cannot run the law; the message says
        which transports can.
    """
    t = transport(name)
    try:
        spec = registry.spec(governor)
    except ValueError as exc:
        raise TransportError(str(exc)) from None
    if t.accepts(spec):
        return
    others = [o for o in TRANSPORTS if _TABLE[o].accepts(spec)]
    raise TransportError(f"{t.refusal.format(name=governor)}; over {name}: {', '.join(governors(name))} "
                         f"({governor} runs over {' or '.join(others)})")


@dataclass(frozen=True)
class LoopRequest:
    """One closed loop to close: ``governor`` over ``transport`` on ``scenario``, noise seeded by ``seed``.

    Checked when made (:func:`check_governor` and what each transport takes).

    Attributes
    ----------
    transport, governor : str
        One of :data:`TRANSPORTS`, a law that transport runs.
    scenario : plant.scenarios.Scenario
        The operating condition.
    seed : int
        The plant's noise seed.
    params : plant.params.EngineParams, optional
        The engine (default ``plant/engine.toml``).
    design : controllers.design.Design, optional
        The float law's design (float only, required there).
    expect, limits : optional
        The verdict's documented outcome and limits.
    calibrate : callable, optional
        Called with the firmware's host build once its ECU is made (its calibration page reset),
        before the run (direct, sil).
    faults, effects, log : optional
        The SIL bus's :class:`hil.sil.effects.Faults`, ``Effects`` and frame log (sil only).
    on_row : callable, optional
        Called once with the governor before the run; returns the callback each record row goes to, or
        None (float, direct).

    Raises
    ------
    TransportError
        If the transport cannot run the law, or takes none of what is given.
    """

    transport: str
    governor: str
    scenario: Any
    seed: int
    params: Any = None
    design: Any = None
    expect: Any = None
    limits: Any = None
    calibrate: Callable[[Any], None] | None = None
    faults: Any = None
    effects: Any = None
    log: Any = None
    on_row: Callable[[Any], Callable[[dict], None] | None] | None = None

    def __post_init__(self) -> None:
        check_governor(self.transport, self.governor)
        if self.transport == "float" and self.design is None:
            raise TransportError("the float transport needs a design file (dieselgov identify)")
        if self.transport == "float" and self.calibrate is not None:
            raise TransportError("calibrate is the firmware's; the float transport runs the design's values")
        if self.transport != "sil" and (self.faults is not None or self.effects is not None or self.log is not None):
            raise TransportError(f"faults, effects and a frame log are the SIL bus's; the {self.transport} transport "
                                 "has no bus (transport sil)")
        if self.transport == "sil" and self.on_row is not None:
            raise TransportError("on_row is for the float and direct transports; a SIL run is read from its frame log")
