"""One row per calibration value of ``dg_cal`` (the firmware's calibration structure): each value
declared once, read by everyone who needs it.

A :class:`CalRow` holds what is known of one value: its C member and type, its fixed-point format
(a format key of the render context, a number of fraction bits, or None for a raw integer), its unit,
its write rule (the range an engineer may write, :func:`codegen.calpage.ranges`; ``"ro"`` read-only,
``"derived"`` read-only and derived by the firmware after every change) with the reason for it, its
A2L description, its sources (keys of ``design.toml``, facts of the engine the design file carries,
other parts of the design file or the DBC) and its physical formula, a function of those sources.

Who reads the rows:

- codegen (:func:`codegen.generate.build_context`): the context's ``cal`` (the raw values the C
  initialiser of the calibration page lays out) is :func:`cal_values` of the rows;
- the calibration page (:mod:`codegen.calpage`): the layout, units, rules and comments of
  ``dg_cal``;
- validation (:func:`codegen.validate.check_context`): the rows marked ``nonzero`` must not
  quantise to zero;
- the A2L (:mod:`codegen.a2l`), through the calibration page's descriptors;
- the campaign (:mod:`hil.campaign.runner`): a design key or engine key drawn per run recomputes
  the writable rows that read it, by the row's own formula (:func:`varied_values`);
- the float loop (:mod:`hil.loop.governor`): the smoke limit, :func:`smoke_limit_mg`.

Sources are written ``"limits.u_max_mg"`` (a key of ``design.toml``, section.key) and, for engine
facts, by their name in the design file's ``engine`` object (``"rated_speed_rpm"``; its key in the
engine file is :data:`codegen.validate.ENGINE_FACTS`'s).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

from controllers.design import step_time_s

from .derive import inv_k_h, requant_int, trip_margin_x, trip_period_us, trip_rpm_per_mg, trip_us_per_mg  # noqa: F401
from .fixedpoint import FormatError, QFormat

DROOP_SHIFT = 24  # the droop gain's scale: offset (Q DG_F_X) = u (Q DG_F_U) x droop_k >> DG_DROOP_SHIFT
# IACS UR M3 (the class of the generator-set type tests, hil/typetest/classes.toml): the overspeed
# trip keeps the speed at or below 1.15 x rated; the governor keeps a full load rejection within +10 %
CLASS_OVERSPEED_FACTOR = 1.15
GOVERNOR_REJECTION_FACTOR = 1.10
# SpeedReference older than 3 of its cycle times (GenMsgCycleTime in the DBC) is timed out: one or
# two lost frames in a row pass unreported, a third means the telegraph link is gone
REF_TIMEOUT_CYCLES = 3
# no cam edge at the right tooth for 2 engine cycles' worth of control points after crank sync:
# DG_FAULT_CAM and a stop (a healthy cam shows within one cycle; the second is the margin)
CAM_WAIT_CYCLES = 2


@dataclass(frozen=True)
class Sources:
    """What the rows' formulas read.

    Parameters
    ----------
    p : controllers.config.DesignParams
        The design parameters (``design.toml``, the design file's ``params``).
    eng : Mapping
        The engine facts (the design file's ``engine`` object, :data:`controllers.design.ENGINE_KEYS`).
    pid : controllers.pid.PidGains or None
        The design file's PI gains (``pid.kp``, ``pid.ti_s``).
    c_per_mg : list of float or None
        C of every identified model (r/min/s per mg), the design file's ``gain_tables``.
    formats : dict of QFormat
        The formats by key (``"X"``, ``"U"``...); the derived rows also read ``raw`` below.
    ref_cycle_ms : int or None
        The DBC's cycle time of SpeedReference (ms).
    """

    p: Any
    eng: Mapping[str, Any]
    pid: Any = None
    c_per_mg: list | None = None
    formats: Mapping[str, QFormat] = field(default_factory=dict)
    ref_cycle_ms: int | None = None

    @property
    def rated(self) -> float:
        """The engine's rated speed, r/min (the engine fact ``rated_speed_rpm``)."""
        return float(self.eng["rated_speed_rpm"])

    def frac(self, key) -> int:
        """The fraction bits of format ``key``.

        Parameters
        ----------
        key : str, int or None
            A format key of the context, fraction bits, or None (0).

        Returns
        -------
        int
        """
        if key is None:
            return 0
        if isinstance(key, int):
            return key
        if key == "DROOP":
            return DROOP_SHIFT + self.formats["X"].frac - self.formats["U"].frac
        return self.formats[key].frac


@dataclass(frozen=True)
class CalRow:
    """One calibration value of ``dg_cal``.

    Parameters
    ----------
    name : str
        The C member (``dg_cal.<name>``; ``crank.<member>`` in the nested crank structure); the A2L
        name is ``cal.<name>``.
    ctype : str
        The C type (``int32_t``, ``uint32_t``, ``uint8_t``).
    fmt : str, int or None
        The format key of the render context, fraction bits, or None (the raw value is the physical one).
    unit : str
        The physical unit.
    rule : str
        The write rule (:func:`codegen.calpage.ranges`), ``"ro"`` or ``"derived"``.
    comment : str
        The A2L description.
    design : tuple of str
        The ``design.toml`` keys the formula reads (``"limits.u_max_mg"``).
    engine : tuple of str
        The engine facts the formula reads (``"rated_speed_rpm"``).
    other : tuple of str
        Other sources (the design file's ``pid``, its models, the DBC, other rows).
    physical : callable or None
        ``physical(sources)``: the physical value (None: the raw value is computed by ``raw``).
    raw : callable or None
        ``raw(sources, done)``: the raw value where it is not the rounded physical one, ``done`` the
        rows computed so far (a derived row reads them).
    count : int
        Elements (1: a scalar).
    nonzero : str or None
        What the value is in the design file, when it must not quantise to zero (checked by
        :func:`codegen.validate.check_context`).
    why : str
        The reason for the write range.
    join_next : bool
        The C initialiser (:func:`codegen.generate.c_initialiser`) continues this row's line with the next row.
    """

    name: str
    ctype: str
    fmt: str | int | None
    unit: str
    rule: str
    comment: str
    design: tuple[str, ...] = ()
    engine: tuple[str, ...] = ()
    other: tuple[str, ...] = ()
    physical: Callable[[Sources], Any] | None = None
    raw: Callable[[Sources, dict], Any] | None = None
    count: int = 1
    nonzero: str | None = None
    why: str = ""
    join_next: bool = False

    @property
    def writable(self) -> bool:
        """Whether an engineer may write it (its rule is a range, not read-only)."""
        return self.rule not in ("ro", "derived")

    def value(self, s: Sources, done: dict) -> Any:
        """The raw value from the sources.

        Parameters
        ----------
        s : Sources
            What the formula reads.
        done : dict
            The rows computed so far (by name), which a derived row reads.

        Returns
        -------
        int or list of int

        Raises
        ------
        FormatError
            When it does not fit its format.
        """
        if self.raw is not None:
            return self.raw(s, done)
        v = self.physical(s)
        if isinstance(self.fmt, str) and self.fmt in s.formats:
            return s.formats[self.fmt].quantise(v)
        return int(round(v * 2.0 ** s.frac(self.fmt)))


def smoke_limit_mg(p, boost_pa: float) -> float:
    """The smoke limit: the largest fuel that burns at ``limits.lambda_min`` with the boost's air.

    air_mg_per_bar x boost / 1e5 / (lambda_min x afr_stoich): the float loop's limit
    (:func:`hil.loop.governor.fuel_limit`) and, per pascal, the firmware's ``smoke_pa``.

    Parameters
    ----------
    p : controllers.config.DesignParams
        The design parameters.
    boost_pa : float
        The boost pressure (Pa, absolute).

    Returns
    -------
    float
        mg of fuel per injection.
    """
    return p.air_mg_per_bar * boost_pa / 1e5 / (p.lambda_min * p.afr_stoich)


def smoke_mg_per_kpa(p) -> float:
    """The smoke limit per kPa of boost (mg per kPa): :func:`smoke_limit_mg` at 1 kPa."""
    return smoke_limit_mg(p, 1000.0)


def h_max_s(p) -> float:
    """The longest step the closed loop takes (s): one control interval at half ``start.closed_loop_rpm``."""
    return step_time_s(0.5 * p.closed_loop_rpm, p.control_interval_deg)


def droop_rpm_per_mg(p, eng) -> float:
    """The speed droop as a gain on the fuel command: ``reference.droop_pct`` % of rated speed per
    rated fuel, r/min per mg (0: isochronous)."""
    return p.droop_pct / 100.0 * float(eng["rated_speed_rpm"]) / float(eng["rated_fuel_mg"])


def ctrl_interval10(p) -> int:
    """The control interval (``timing.control_interval_deg``) in tenths of a degree."""
    return int(round(p.control_interval_deg * 10))


def ctrl_phase10(p) -> int:
    """The decoder's control-point phase in tenths of a degree: ``timing.control_phase_deg``
    before the TDCs at k x interval (60 deg before TDC: 600 with the 120 deg interval)."""
    return (ctrl_interval10(p) - int(round(p.control_phase_deg * 10))) % ctrl_interval10(p)


def cam_tooth(eng) -> int:
    """The last tooth before the cam edge, counted in revolution 1 (first_tooth + 360 .. + 720 deg,
    mod 720): a cam edge below first_tooth_deg lies in that revolution's wrapped end."""
    pitch10 = 3600 // int(eng["teeth"])
    first10 = int(round(float(eng["first_tooth_deg"]) * 10))
    cam10 = int(round(float(eng["cam_edge_deg"]) * 10))
    return int(((cam10 - first10 - 3600) % 7200) // pitch10)


def _droop_raw(s: Sources, done: dict) -> int:
    k = droop_rpm_per_mg(s.p, s.eng)
    scale = s.frac("DROOP")
    q = int(round(k * 2.0 ** scale))
    if not 0 <= q < 2**31:
        raise FormatError(f"reference.droop_pct = {s.p.droop_pct:g}: {k:g} r/min per mg of fuel does not fit the "
                          f"firmware's droop gain (int32 at scale 2^{scale})")
    return q


def _gu2_raw(s: Sources, done: dict) -> int:
    ratio = s.p.gamma_u / s.p.gamma_y
    q = int(round(ratio ** 2 * 2**20))
    if not 0 < q < 2**31:
        raise FormatError(f"mpc.gamma_u / mpc.gamma_y = {ratio:g}: its square does not fit Q20")
    return q


def _trip_rpm_raw(s: Sources, done: dict) -> int:
    return trip_rpm_per_mg(s.c_per_mg, step_time_s(GOVERNOR_REJECTION_FACTOR * s.rated, s.p.control_interval_deg))


def _trip_period_raw(s: Sources, done: dict) -> int:
    return trip_period_us(done["overspeed_x"], int(s.eng["teeth"]), s.frac("X"))


_FIRING = "the tooth period, the fuel command and the firings"
_OBS = "observer_linear"
# The rows in the order of dg_cal's members (dg_tables.h.j2 declares them; the generated dg_tables.c
# checks every offset computed from this order against offsetof).
ROWS: tuple[CalRow, ...] = (
    CalRow("lambda", "int32_t", "LAM", "1/s", "pos", "observer lambda", design=(f"{_OBS}.lambda_",),
           physical=lambda s: s.p.observer_linear.lambda_, nonzero="params.observer_linear.lambda_",
           why="an observer gain is positive, with its format's guard bit", join_next=True),
    CalRow("r0", "int32_t", "R0", "r/min/s^2", "pos", "observer fhan gain r0", design=(f"{_OBS}.r0",),
           physical=lambda s: s.p.observer_linear.r0, nonzero="params.observer_linear.r0",
           why="an observer gain is positive, with its format's guard bit", join_next=True),
    CalRow("r0_v", "int32_t", "V", "r/min/s^2", "derived", "r0 in the format of fhan's result", other=("r0",),
           raw=lambda s, d: requant_int(d["r0"], s.frac("R0"), s.formats["V"]), join_next=True),
    CalRow("c", "int32_t", "CD", "1", "pos", "observer fhan damping c", design=(f"{_OBS}.c",),
           physical=lambda s: s.p.observer_linear.c, nonzero="params.observer_linear.c",
           why="an observer gain is positive, with its format's guard bit", join_next=True),
    CalRow("k_h", "int32_t", "CD", "1", "k_h", "observer filter factor k_h (h0 = k_h h)", design=(f"{_OBS}.k_h",),
           physical=lambda s: s.p.observer_linear.k_h, nonzero="params.observer_linear.k_h",
           why="no smaller than keeps 1/k_h and 1/h0 inside their formats at every speed", join_next=True),
    CalRow("inv_k_h", "int32_t", "IKH", "1", "derived", "1 / k_h", other=("k_h",),
           raw=lambda s, d: inv_k_h(d["k_h"], s.frac("CD"), s.frac("IKH"))),
    CalRow("pid_kp", "int32_t", "KP", "mg per r/min", "kp", "PID proportional gain Kp (at least half the release's)",
           other=("pid.kp",), physical=lambda s: s.pid.kp, nonzero="pid.kp",
           why="the loop keeps a gain: at least half the released one (GAIN_FLOOR)", join_next=True),
    CalRow("pid_ki", "int32_t", "KI", "mg per r/min s", "ki",
           "PID integral gain Kp / Ti (at least half the release's)", other=("pid.kp", "pid.ti_s"),
           physical=lambda s: s.pid.kp / s.pid.ti_s, nonzero="the integral gain pid.kp / pid.ti_s",
           why="the loop keeps a gain: at least half the released one (GAIN_FLOOR)"),
    CalRow("u_max", "int32_t", "U", "mg", "u_max", "largest fuel command (at least 1.05 x the rated fuel)",
           design=("limits.u_max_mg",), physical=lambda s: s.p.u_max_mg, nonzero="params.limits.u_max_mg",
           why="from 1.05 x the rated fuel (the engine reaches its rating with room to recover) to the injector's "
               "largest", join_next=True),
    CalRow("smoke_pa", "int32_t", "SMP", "mg per Pa", "smoke",
           "smoke limit: fuel per Pa of boost (at most the release's, at least 0.9 x it)",
           design=("limits.air_mg_per_bar", "limits.lambda_min", "limits.afr_stoich"),
           physical=lambda s: smoke_mg_per_kpa(s.p) / 1000.0,
           why="from 0.9 x the release (the loads carried with every gain at its floor) up to it (richer smokes)"),
    CalRow("closed_loop_x", "int32_t", "X", "r/min", "speed", "closed loop from this speed",
           design=("start.closed_loop_rpm",), physical=lambda s: s.p.closed_loop_rpm,
           nonzero="params.start.closed_loop_rpm", why="a speed within twice the rated speed", join_next=True),
    CalRow("cranking_u", "int32_t", "U", "mg", "fuel", "open-loop cranking fuel", design=("start.cranking_fuel_mg",),
           physical=lambda s: s.p.cranking_fuel_mg, why="fuel within the injector's largest mass"),
    CalRow("overspeed_x", "int32_t", "X", "r/min", "overspeed",
           "overspeed limit: the fuel cut holds the speed at or below it (the class limit at most)",
           design=("limits.overspeed_factor",), engine=("rated_speed_rpm",),
           physical=lambda s: s.p.overspeed_factor * s.rated,
           why="(1.10, 1.15] x rated: the class limit at most (IACS UR M3), above the governor's own +10 % on a "
               "full load rejection", join_next=True),
    CalRow("resume_x", "int32_t", "X", "r/min", "resume",
           "fuel back below this speed (below overspeed_x: a write or commit that breaks it is refused)",
           design=("limits.overspeed_resume_factor",), engine=("rated_speed_rpm",),
           physical=lambda s: s.p.overspeed_resume_factor * s.rated,
           why="from the highest reference speed up to the class limit, below overspeed_x (a cross-field rule)"),
    CalRow("trip_rpm_per_mg", "int32_t", 20, "r/min per mg", "ro",
           "the overspeed trip's margin: one firing's speed rise per mg of the fuel already commanded",
           design=("timing.control_interval_deg",), engine=("rated_speed_rpm",), other=("gain_tables[].C",),
           raw=_trip_rpm_raw, join_next=True),
    CalRow("trip_period_us", "uint32_t", None, "us", "derived",
           "the tooth period of overspeed_x: with no fuel pending, an accepted tooth shorter than this trips the cut",
           engine=("teeth",), other=("overspeed_x",), raw=_trip_period_raw, join_next=True),
    CalRow("trip_us_per_mg", "int32_t", 20, "us per mg", "derived",
           "the trip's tooth period grows by this per mg of the fuel already commanded (trip_rpm_per_mg below "
           "overspeed_x)", other=("trip_period_us", "trip_rpm_per_mg", "overspeed_x"),
           raw=lambda s, d: trip_us_per_mg(d["trip_period_us"], d["trip_rpm_per_mg"], d["overspeed_x"], s.frac("X"))),
    CalRow("trip_margin_x", "int32_t", "X", "r/min", "derived",
           "one firing's speed rise at u_max: after a cut the fuel comes back only this far below overspeed_x (and "
           "below resume_x)", other=("trip_rpm_per_mg", "u_max"),
           raw=lambda s, d: trip_margin_x(d["trip_rpm_per_mg"], d["u_max"], s.frac("U"), s.frac("X"))),
    CalRow("stall_us", "uint32_t", None, "us", "ro", "no tooth this long: stalled", design=("limits.stall_time_s",),
           physical=lambda s: s.p.stall_time_s * 1e6, join_next=True),
    CalRow("h_max_us", "uint32_t", None, "us", "ro", "longest step the closed loop accepts",
           design=("start.closed_loop_rpm", "timing.control_interval_deg"), physical=lambda s: 1e6 * h_max_s(s.p)),
    CalRow("dead_us", "uint32_t", None, "us", "ro", "injector opening delay", engine=("injector_dead_time_us",),
           physical=lambda s: float(s.eng["injector_dead_time_us"]), join_next=True),
    CalRow("us_per_mg", "int32_t", "INJ", "us per mg", "ro", "injector flow", engine=("injector_flow_mg_per_ms",),
           physical=lambda s: 1000.0 / s.eng["injector_flow_mg_per_ms"], join_next=True),
    CalRow("pulse_max_us", "uint32_t", None, "us", "ro", "longest injector pulse", engine=("pulse_max_us",),
           physical=lambda s: float(s.eng["pulse_max_us"])),
    CalRow("soi_deg10", "int32_t", None, "0.1 deg", "ro", "start of injection after TDC", engine=("soi_nominal_deg",),
           physical=lambda s: float(s.eng["soi_nominal_deg"]) * 10),
    CalRow("firing_order", "uint8_t", None, "", "ro", "firing order", engine=("firing_order",), count=6,
           raw=lambda s, d: [int(c) for c in s.eng["firing_order"]]),
    CalRow("delay", "uint8_t", None, "steps", "ro", "input delay of the models", design=("mpc.input_delay_steps",),
           raw=lambda s, d: s.p.input_delay_steps),
    CalRow("eta", "int32_t", "ETA", "1", "unit", "observer feedback gain eta", design=("mpc.feedback_gain",),
           physical=lambda s: s.p.feedback_gain, why="a feedback gain within [0, 1]"),
    CalRow("gu2_q20", "int32_t", 20, "1", "pos", "DOLMPC weight (gamma_u / gamma_y)^2",
           design=("mpc.gamma_u", "mpc.gamma_y"), physical=lambda s: (s.p.gamma_u / s.p.gamma_y) ** 2, raw=_gu2_raw,
           why="a weight is positive"),
    CalRow("ref_timeout_us", "uint32_t", None, "us", "ro", "SpeedReference timeout",
           other=("DBC: SpeedReference GenMsgCycleTime",),
           raw=lambda s, d: REF_TIMEOUT_CYCLES * s.ref_cycle_ms * 1000, join_next=True),
    CalRow("default_ref_x", "int32_t", "X", "r/min", "speed_pos", "reference before any SpeedReference",
           design=("reference.default_rpm",), physical=lambda s: s.p.default_rpm,
           why="a speed within twice the rated speed, above 0"),
    CalRow("droop_k", "int32_t", "DROOP", "r/min per mg", "nonneg", "speed droop (0: isochronous)",
           design=("reference.droop_pct",), engine=("rated_speed_rpm", "rated_fuel_mg"),
           physical=lambda s: droop_rpm_per_mg(s.p, s.eng), raw=_droop_raw,
           why="not negative (a droop that rises with the load is no governor)"),
    CalRow("cam_wait_steps", "uint32_t", None, "steps", "ro", "control points without the phase before the fault",
           engine=("cylinders",), raw=lambda s, d: CAM_WAIT_CYCLES * int(s.eng["cylinders"])),
)
# dg_cal.crank (dg_crank_cal_t, dg_crank.h): the crank decoder's, all read-only
CRANK_ROWS: tuple[CalRow, ...] = (
    CalRow("teeth", "uint32_t", None, "", "ro", "teeth of the full wheel", engine=("teeth",),
           raw=lambda s, d: int(s.eng["teeth"]), join_next=True),
    CalRow("missing", "uint32_t", None, "", "ro", "missing teeth at the gap", engine=("missing_teeth",),
           raw=lambda s, d: int(s.eng["missing_teeth"])),
    CalRow("first_tooth_deg10", "uint32_t", None, "0.1 deg", "ro", "angle of tooth 0", engine=("first_tooth_deg",),
           physical=lambda s: float(s.eng["first_tooth_deg"]) * 10, join_next=True),
    CalRow("cam_tooth", "uint32_t", None, "", "ro", "last tooth before the cam edge",
           engine=("teeth", "first_tooth_deg", "cam_edge_deg"), raw=lambda s, d: cam_tooth(s.eng)),
    # control points at ctrl_phase + k x ctrl_interval of the cycle, TDCs at k x ctrl_interval: the step
    # control_phase_deg before its TDC (timing of design.toml)
    CalRow("ctrl_phase_deg10", "uint32_t", None, "0.1 deg", "ro", "phase of the control points",
           design=("timing.control_phase_deg", "timing.control_interval_deg"), raw=lambda s, d: ctrl_phase10(s.p), join_next=True),
    CalRow("ctrl_interval_deg10", "uint32_t", None, "0.1 deg", "ro", "control interval",
           design=("timing.control_interval_deg",), raw=lambda s, d: ctrl_interval10(s.p)),
    # a tooth at twice rated speed is the shortest plausible period; the gap (three pitches) at 20 r/min
    # the longest: slower than that the engine has stopped
    CalRow("min_period_us", "uint32_t", None, "us", "ro", "shortest plausible tooth period",
           engine=("teeth", "rated_speed_rpm"), raw=lambda s, d: int(60e6 / int(s.eng["teeth"]) / (2.0 * s.rated)), join_next=True),
    CalRow("max_period_us", "uint32_t", None, "us", "ro", "longest plausible tooth period", engine=("teeth",),
           raw=lambda s, d: int(3 * 60e6 / int(s.eng["teeth"]) / 20.0)),
)


def all_rows() -> tuple[tuple[str, CalRow], ...]:
    """Every row with its A2L name (``cal.u_max``, ``cal.crank.teeth``), in the page's order."""
    return tuple((f"cal.{r.name}", r) for r in ROWS) + tuple((f"cal.crank.{r.name}", r) for r in CRANK_ROWS)


def cal_values(s: Sources) -> dict[str, Any]:
    """The raw value of every row, ``{member: raw}`` with the crank's under ``"crank"``.

    Parameters
    ----------
    s : Sources
        The design, engine facts, PI gains, models' C, formats and the DBC's cycle time.

    Returns
    -------
    dict
        The context's ``cal`` (less ``m``, the control horizon, which is a macro, not a page value).

    Raises
    ------
    FormatError
        A value that does not fit its format (the message names it).
    """
    done: dict[str, Any] = {}
    for r in ROWS:
        done[r.name] = r.value(s, done)
    crank: dict[str, Any] = {}
    for r in CRANK_ROWS:
        crank[r.name] = r.value(s, crank)
    return {**done, "crank": crank}


def rows_reading(design_keys=(), engine_facts=()) -> tuple[tuple[str, CalRow], ...]:
    """The writable rows (with their A2L names) whose formula reads any of ``design_keys``
    (``"limits.u_max_mg"``) or ``engine_facts`` (``"rated_speed_rpm"``)."""
    dk, ek = set(design_keys), set(engine_facts)
    return tuple((n, r) for n, r in all_rows()
                 if r.writable and r.physical is not None and (dk & set(r.design) or ek & set(r.engine)))


def varied_values(p, eng: Mapping[str, Any], design_keys=(), engine_facts=()) -> dict[str, float]:
    """The physical values of the writable rows that read a varied key, by each row's own formula.

    Parameters
    ----------
    p : controllers.config.DesignParams
        The design parameters with the varied design keys in force.
    eng : Mapping
        The engine facts with the varied engine facts in force.
    design_keys, engine_facts : iterable of str
        The varied keys (``"limits.u_max_mg"``; ``"rated_speed_rpm"``).

    Returns
    -------
    dict
        ``{"cal.<name>": physical value}``, in the page's order.
    """
    s = Sources(p=p, eng=eng)
    return {n: float(r.physical(s)) for n, r in rows_reading(design_keys, engine_facts)}


def firmware_design_keys() -> tuple[str, ...]:
    """The ``design.toml`` keys that a writable row reads (what a firmware governor takes as a
    calibration value of its working page), in the order of the rows."""
    out: list[str] = []
    for _, r in all_rows():
        if r.writable and r.physical is not None:
            out.extend(k for k in r.design if k not in out)
    return tuple(out)
