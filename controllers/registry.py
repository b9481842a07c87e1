"""The controllers, in one place: each one's float factory, whether the fixed-point firmware has it
and whether the ECU runs it (a law the telegraph's SpeedReference can select).

The firmware side of a law follows from its entry: codegen (``codegen/laws.py``) renders its
``DG_GOV_<NAME>`` code from ``code``, and the dispatch table entry (its step function
``dg_law_<name>_step``, whether the disturbance observer runs for it and on which model) from
``observer``, into the generated ``dg_laws.h`` and ``dg_laws.c``; the host build reads the codes back
(:func:`firmware_code`). The telegraph's code of an ``on_ecu`` law is its choice of
``SpeedReference.Governor`` in ``candb/engine.dbc``, written from the registry's ``on_ecu`` laws (``python -m candb --write``,
run by ``make generate``); the firmware maps it to the law through the generated ``dg_can_map.h``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable


@dataclass(frozen=True)
class ControllerSpec:
    """One law of the registry: its float factory, whether the firmware and the ECU have it, its code.

    Fields:

    name : as the CLI, the reports and the DBC spell it
    factory : Design -> the float controller (controllers/)
    in_firmware : the fixed-point firmware has the law (a dg_law_<name>.c unit, dispatched by dg_gov.c)
    on_ecu : the ECU runs it as its governor (selectable over CAN); DOLMPC is in the firmware only
        for the paper's computation comparison
    study : in the study's default set (the paper's four); the tuned PIDs join it when the design has
        their gains (``dieselgov identify`` attaches ``controllers/pid_gains.toml`` by default;
        ``dieselgov tune`` makes new ones): :func:`hil.study.runs.study_controllers`
    code : the law's number in the firmware (``DG_GOV_<NAME>``, rendered by codegen; the firmware
        laws' codes are 0 .. n - 1, the index of the dispatch table) and, for an ``on_ecu`` law, its
        ``SpeedReference.Governor`` choice on the bus; None for a float-only law
    observer : for a firmware law, the model the firmware's disturbance observer runs on before the
        law's step: ``"table"`` (B, C of the active DOLMMPC table), ``"scheduled"`` (B, C interpolated
        in speed, kept by the law in ``b_cur``, ``c_cur``), or None (no observer: the PIDs)

    Parameters
    ----------
    name, factory, in_firmware, on_ecu, study, code, observer
        As above; ``in_firmware=True`` needs a ``code`` and a C step function
        ``dg_law_<name>_step`` (``name`` lower case, ``-`` as ``_``) declared in
        ``firmware/src/dg_law_<name>.h`` (codegen refuses the entry otherwise)."""

    name: str
    factory: Callable
    in_firmware: bool
    on_ecu: bool
    study: bool = True
    code: int | None = None
    observer: str | None = None


def _pid(design):
    from .pid import PidController

    return PidController(design.pid)


def _require(design, field: str):
    """The design's optional ``field``, or an error that says how to make it."""
    from .config import DesignError

    value = getattr(design, field)
    if value is None:
        raise DesignError(f"the design has no {field}: identify with the tuned gains (`dieselgov identify`, its "
                          "default --gains controllers/pid_gains.toml) or make a tuned design file with "
                          "`dieselgov tune --out build/design/tuned.json` and pass it with --design")
    return value


def _pid_tuned(design):
    from .pid import PidController

    return PidController(_require(design, "pid_tuned"), name="PID-T")


def _pid_scheduled(design):
    from .pid import ScheduledPidController

    return ScheduledPidController(design.params.speeds_rpm, _require(design, "pid_schedule"), name="PID-GS")


def law(module: str, name: str) -> Callable:
    """The factory of a law written as a class in its own module of ``controllers``.

    Parameters
    ----------
    module : str
        The module's name in ``controllers`` (``"pid_twin"`` for ``controllers/pid_twin.py``).
    name : str
        The class (or function) there that takes the design and returns the float controller.

    Returns
    -------
    callable
        Design -> the float controller; the module is imported at the first call.
    """
    def make(design):
        import importlib

        return getattr(importlib.import_module(f"controllers.{module}"), name)(design)
    return make


# the order is the study's (reports, figures). "PID" is the SIMC PID, the labelled textbook reference;
# PID-GS is in the firmware too (DG_GOV_PID_GS: the schedule of a firmware generated from a tuned
# design, else the PID's gains), and so is PID-W, the PID with a gain window (controllers/pid_window.py,
# firmware/src/dg_law_pid_w.c); both run on the ECU, selectable over CAN (SpeedReference.Governor is
# 4 bits: codes 0 .. 15); PID-T runs in float only for now.
CONTROLLERS: tuple[ControllerSpec, ...] = (
    ControllerSpec("PID", _pid, in_firmware=True, on_ecu=True, code=1),
    ControllerSpec("DONMPC", law("mpc", "DONMPC"), in_firmware=False, on_ecu=False),
    ControllerSpec("DOLMPC", law("mpc", "DOLMPC"), in_firmware=True, on_ecu=False, code=2, observer="scheduled"),
    ControllerSpec("DOLMMPC", law("mpc", "DOLMMPC"), in_firmware=True, on_ecu=True, code=0, observer="table"),
    ControllerSpec("PID-T", _pid_tuned, in_firmware=False, on_ecu=False, study=False),
    ControllerSpec("PID-GS", _pid_scheduled, in_firmware=True, on_ecu=True, study=False, code=3),
    ControllerSpec("PID-W", law("pid_window", "pid_window"), in_firmware=True, on_ecu=True, study=False, code=4),
)
# the study's default set (reports, figures); every registered law by name in ALL_NAMES
CONTROLLER_NAMES = tuple(c.name for c in CONTROLLERS if c.study)
ALL_NAMES = tuple(c.name for c in CONTROLLERS)
FIRMWARE_NAMES = tuple(c.name for c in CONTROLLERS if c.in_firmware)
# the ECU's governors, the default first (the bench's runs and the CLI's defaults)
ECU_GOVERNORS = tuple(sorted((c.name for c in CONTROLLERS if c.on_ecu), key=lambda n: n != "DOLMMPC"))


def spec(name: str) -> ControllerSpec:
    """The registry's entry of law ``name``.

    Parameters
    ----------
    name : str
        As the CLI spells it (``"DOLMMPC"``, ``"PID-GS"`` ...).

    Returns
    -------
    ControllerSpec

    Raises
    ------
    ValueError
        No law of that name (the message lists them).
    """
    for c in CONTROLLERS:
        if c.name == name:
            return c
    raise ValueError(f"unknown controller {name!r}; choose from {', '.join(ALL_NAMES)}")


def make_controller(name: str, design):
    """The float controller ``name`` for ``design``.

    Parameters
    ----------
    name : str
        A registered law.
    design : Design
        The identified design.

    Returns
    -------
    Controller
        The float controller.

    Raises
    ------
    ValueError
        An unknown name, or a design without what the law needs (``DesignError``).
    """
    return spec(name).factory(design)


def firmware_code(name: str, lib) -> int:
    """The firmware's code of law ``name`` (``DG_GOV_<NAME>`` of the loaded host build ``lib``).

    Parameters
    ----------
    name : str
        A registered law.
    lib
        The host build's cffi library (``hil.host.build.load(...).lib``).

    Returns
    -------
    int
        Its code, as codegen rendered it from the registry (``dg_laws.h``).

    Raises
    ------
    ValueError
        The law is not in the firmware.
    """
    if not spec(name).in_firmware:
        raise ValueError(f"the firmware has no {name}; it has {', '.join(FIRMWARE_NAMES)}")
    # PID-GS (DG_GOV_PID_GS) of a build generated from a design without pid_schedule runs the PID's
    # gains at every speed (the float PID-GS refuses such a design, so no comparison mislabels it);
    # firmware_has_schedule tells the two builds apart
    return int(getattr(lib, f"DG_GOV_{name.replace('-', '_')}"))


def firmware_has_schedule(lib) -> bool:
    """Whether the host build ``lib`` was generated from a design with ``pid_schedule``.

    Its PID-GS then interpolates the schedule; without one PID-GS is the PID, bit for bit.

    Parameters
    ----------
    lib
        The host build's cffi library.

    Returns
    -------
    bool
    """
    return hasattr(lib, "DG_PID_SCHED_N")
