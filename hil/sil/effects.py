"""What a bench run is configured with: the semi-physical effects of the bench (latency, jitter,
timer resolution, edge noise) and the faults it injects, each validated (a value out of its range
is a :class:`BenchConfigError` naming it), and the outcome a run documents for them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from hil.loop.verdict import Expect, ExpectError, default_expect, parse_expect


class SilError(RuntimeError):
    """The bench cannot run as configured (e.g. the CAN interface is not available)."""


class BenchConfigError(SilError, ValueError):
    """An effect, fault or expectation out of its range (the message names it)."""


def _check(cond: bool, msg: str) -> None:
    if not cond:
        raise BenchConfigError(msg)


def _nonneg(name: str, v: float, *, inf_ok: bool = False) -> None:
    _check(not math.isnan(v) and v >= 0.0 and (inf_ok or math.isfinite(v)),
           f"{name} = {v} must be a {'' if inf_ok else 'finite '}number >= 0")


@dataclass(frozen=True)
class Effects:
    """Semi-physical effects of the bench (all default off).

    Attributes
    ----------
    latency_s : float
        Transport delay of an ECU frame, simulated s, >= 0; an infinite latency: the ECU's frames
        never arrive.
    jitter_s : float
        1-sigma jitter of that delay, simulated s, finite and >= 0.
    timer_quantum_us : int
        Resolution of the edge timestamps (the ECU's capture timer), us, a whole number >= 1.
    tooth_noise_us : float
        Extra 1-sigma noise on the edge times, us, finite and >= 0.

    Raises
    ------
    BenchConfigError
        If a value is out of its range (the message names it).
    """

    latency_s: float = 0.0
    jitter_s: float = 0.0
    timer_quantum_us: int = 1
    tooth_noise_us: float = 0.0

    def __post_init__(self) -> None:
        _nonneg("latency_s", self.latency_s, inf_ok=True)
        _nonneg("jitter_s", self.jitter_s)
        _nonneg("tooth_noise_us", self.tooth_noise_us)
        _check(int(self.timer_quantum_us) == self.timer_quantum_us and self.timer_quantum_us >= 1,
               f"timer_quantum_us = {self.timer_quantum_us} must be a whole number >= 1")

    @property
    def active(self) -> bool:
        """Any effect differs from its default (off); such a run is by default allowed to degrade."""
        return self != Effects()


@dataclass(frozen=True)
class Faults:
    """Fault injection (all default off), and the outcome the run documents for them.

    Attributes
    ----------
    frame_loss : float
        Probability that any frame is lost on the bus, in [0, 1).
    corrupt : float
        Probability that a frame is delivered with one bit flipped, in [0, 1).
    command_delay_s : float
        Extra delay of every injector command, simulated s, >= 0 (infinite: none arrives).
    missing_tooth_every : int
        Drop a tooth edge every N teeth (0: never).
    extra_tooth_every : int
        Add a tooth edge every N teeth (0: never).
    cam_loss : bool
        The cam edge frames are never sent (a cam sensor dead from power-up).
    silence : tuple of (float, float) or None
        (start_s, end_s), simulated s, during which the plant's frames do not reach the bus
        (None: never).
    expect : str or None
        The documented outcome, e.g. ``"lost:never fuelled"`` (:func:`hil.loop.verdict.parse_expect`);
        None: governed without faults, at worst degraded with them.
    cam_fails_at_s : float or None
        The cam edge frames are not sent from this instant on, simulated s (a cam sensor that dies
        mid-run; None: never).
    reference_loss : tuple of (float, float) or None
        (start_s, end_s), simulated s, during which every SpeedReference frame is lost (the
        telegraph's link is down; None: never).

    Raises
    ------
    BenchConfigError
        If a value is out of its range or ``expect`` cannot be parsed (the message names it).
    """

    frame_loss: float = 0.0
    corrupt: float = 0.0
    command_delay_s: float = 0.0
    missing_tooth_every: int = 0
    extra_tooth_every: int = 0
    cam_loss: bool = False
    silence: tuple[float, float] | None = None
    expect: str | None = None
    cam_fails_at_s: float | None = None
    reference_loss: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        for name in ("frame_loss", "corrupt"):
            v = getattr(self, name)
            _check(0.0 <= v < 1.0, f"{name} = {v} must be a probability in [0, 1)")
        _nonneg("command_delay_s", self.command_delay_s, inf_ok=True)
        for name in ("missing_tooth_every", "extra_tooth_every"):
            v = getattr(self, name)
            _check(int(v) == v and v >= 0, f"{name} = {v} must be a whole number >= 0")
        for name in ("silence", "reference_loss"):
            span = getattr(self, name)
            if span is not None:
                a, b = span
                _check(0.0 <= a < b, f"{name} = {span} must be (start_s, end_s) with 0 <= start < end")
        if self.cam_fails_at_s is not None:
            _nonneg("cam_fails_at_s", self.cam_fails_at_s)
        try:
            parse_expect(self.expect)
        except ExpectError as exc:
            raise BenchConfigError(f"expect = {self.expect!r}: {exc}") from None

    @property
    def active(self) -> bool:
        """Any fault injected (the expectation aside)."""
        return any(getattr(self, f.name) != f.default for f in fields(self) if f.name != "expect")


def expectation(expect, faults: Faults, effects: Effects) -> Expect:
    try:
        e = parse_expect(expect if expect is not None else faults.expect)
    except ExpectError as exc:
        raise BenchConfigError(f"expect = {expect!r}: {exc}") from None
    return e if e is not None else default_expect(faults=faults.active or effects.active)
