"""What the one loop (:func:`hil.loop.firing.run_loop`) asks of a governor, split as python-can's
``BusABC.send`` / ``_send``: the loop calls the public methods, a governor writes only the hooks of
its kind (the leading-underscore methods), and the kind is the class it derives from.

- :class:`ControlPointGovernor` (the float study): ``_first_fuel_mg`` and ``_control``;
- :class:`SensorViewGovernor` (the firmware, directly or over a bus): ``_feed``, ``_command``,
  ``_status`` and ``_takeover``.

The loop owns the timing, the deadline, the record and the verdict; a governor only answers.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

@dataclass(frozen=True)
class Command:
    """An injection command for one firing.

    Attributes
    ----------
    cylinder : int
        The cylinder it is for.
    soi_deg : float
        Start of injection, deg after its TDC.
    pulse_us : float or None
        The pulse width (the firmware), us.
    fuel_mg : float or None
        The fuel mass (a float governor), mg.
    tdc_deg : float or None
        The TDC of the firing it is for, crank deg (None: the cylinder's next open window).
    """

    cylinder: int
    soi_deg: float
    pulse_us: float | None = None
    fuel_mg: float | None = None
    tdc_deg: float | None = None


@dataclass(frozen=True)
class Decision:
    """What a governor deciding at the control point did.

    Attributes
    ----------
    fuel_mg : float
        The fuel it gives the next firing, after the start mode and the limiter, mg.
    u_cmd_mg : float
        The command before the limiter, mg.
    u_lmt_mg : float
        The fuel limit (the smoke limit from the boost, and u_max), mg.
    closed_loop : bool
        It governs in closed loop (False: the open-loop start mode).
    speed_rpm : float
        The speed it was given, r/min.
    h_s : float
        The step time it was given, s.
    boost_pa : float
        The boost it was given, Pa.
    z2 : float
        The observer's disturbance state z2, r/min per s (nan: not reported).
    z1 : float
        The observer's speed state z1, r/min (nan: not reported).
    compute_s : float
        Its step's compute time, wall-clock s.
    """

    fuel_mg: float  # applied (after the start mode and the limiter)
    u_cmd_mg: float
    u_lmt_mg: float
    closed_loop: bool
    speed_rpm: float  # the speed it was given
    h_s: float  # the step time it was given
    boost_pa: float  # the boost it was given
    z2: float = math.nan
    z1: float = math.nan
    compute_s: float = 0.0


@dataclass(frozen=True)
class Status:
    """What the firmware reported of its last step (from its status frames or its state).

    Attributes
    ----------
    closed_loop : bool
        It governs in closed loop.
    z2 : float
        The observer's disturbance estimate (nan: not reported).
    """

    closed_loop: bool
    z2: float = math.nan


class Governor(ABC):
    """What every governor of the loop has.

    Attributes
    ----------
    timing : Timing or None
        Its own control phase and interval (the firmware's), or None: ``controllers/design.toml``'s.
    label : str
        The run's name is ``"<controller>-<label>"`` (``""``: the controller's name).
    error : str or None
        What killed it (the run ends; verdict lost, "node died").
    """

    timing = None
    label = ""
    error: str | None = None

    def begin(self, eng, scenario, params, t0_s: float) -> None:
        """Before the first step; ``t0_s`` the first instant it sees (the pre-roll's start, or 0).

        Parameters
        ----------
        eng : plant.engine.CylinderEngine
            The engine the loop steps.
        scenario : plant.scenarios.Scenario
            The run's scenario.
        params : plant.params.EngineParams
            The engine's parameters.
        t0_s : float
            The first instant the governor sees, s.
        """

    def ecu_report(self) -> str | None:
        """The ECU's own account of the run for the verdict (None: no ECU).

        Returns
        -------
        str or None
            Its mode and status in words, or None.
        """
        return None

    def close(self) -> None:
        """After the run (also on an error): release what the governor holds."""


class ControlPointGovernor(Governor):
    """A governor deciding at the control point.

    It writes :meth:`_first_fuel_mg` and :meth:`_control`; the loop calls :meth:`first_fuel_mg` and
    :meth:`control`.
    """

    def first_fuel_mg(self, scenario, params) -> float:
        """The fuel of the first firing, before any control point.

        Parameters
        ----------
        scenario : plant.scenarios.Scenario
            The run's scenario.
        params : plant.params.EngineParams
            The engine's parameters.

        Returns
        -------
        float
            Fuel mass, mg.
        """
        return self._first_fuel_mg(scenario, params)

    def control(self, rec, scenario) -> Decision:
        """The decision at a control point.

        Parameters
        ----------
        rec : plant firing record
            What the engine's last firing gives (measured speed and step time, boost, time).
        scenario : plant.scenarios.Scenario
            The run's scenario.

        Returns
        -------
        Decision
            The fuel of the next firing and what goes into the record.
        """
        return self._control(rec, scenario)

    @abstractmethod
    def _first_fuel_mg(self, scenario, params) -> float:
        """The governor's first fuel (the hook of :meth:`first_fuel_mg`)."""

    @abstractmethod
    def _control(self, rec, scenario) -> Decision:
        """The governor's step (the hook of :meth:`control`)."""


class SensorViewGovernor(Governor):
    """A governor fed the sensor view (the firmware).

    It writes :meth:`_feed`, :meth:`_command`, :meth:`_status` and :meth:`_takeover`; the loop calls
    :meth:`feed`, :meth:`command`, :meth:`status` and :meth:`takeover`.
    """

    def takeover(self, scenario, params) -> None:
        """The end of the pre-roll: the governor takes over the running engine (warm start).

        Parameters
        ----------
        scenario : plant.scenarios.Scenario
            The run's scenario (its initial fuel).
        params : plant.params.EngineParams
            The engine's parameters.
        """
        self._takeover(scenario, params)

    def feed(self, seg, *, sensors: bool, control: bool) -> None:
        """One stretch of the crank: its teeth, cam edges and (``sensors``) the boost.

        Parameters
        ----------
        seg : plant segment or PrerollSegment
            Edge times, tooth ids, cam edges and boost of the stretch.
        sensors : bool
            The stretch ends at a control point: the sensors are sent too.
        control : bool
            The stretch ends at a control point: an answer is awaited (a bus without an ECU node here).
        """
        self._feed(seg, sensors=sensors, control=control)

    def command(self, cylinder: int, tdc_deg: float, t_soi_s: float) -> Command | None:
        """The injection command for ``cylinder``'s next firing, if one has come.

        Parameters
        ----------
        cylinder : int
            The cylinder that fires next.
        tdc_deg : float
            Its TDC, crank deg.
        t_soi_s : float
            When its nominal start of injection is, s (the deadline).

        Returns
        -------
        Command or None
            The command, or None while none has come.
        """
        return self._command(cylinder, tdc_deg, t_soi_s)

    def status(self) -> Status:
        """What the firmware reported of its last step.

        Returns
        -------
        Status
            Closed loop or not, and the observer's disturbance.
        """
        return self._status()

    @abstractmethod
    def _takeover(self, scenario, params) -> None:
        """The hook of :meth:`takeover`."""

    @abstractmethod
    def _feed(self, seg, *, sensors: bool, control: bool) -> None:
        """The hook of :meth:`feed`."""

    @abstractmethod
    def _command(self, cylinder: int, tdc_deg: float, t_soi_s: float) -> Command | None:
        """The hook of :meth:`command`."""

    @abstractmethod
    def _status(self) -> Status:
        """The hook of :meth:`status`."""
