"""The E2E check of a receiving node: the alive-counter sequence per frame ID on top of the
single-frame checks of :class:`hil.canbus.codec.FrameCodec`, every refusal counted by its reason.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass

from hil.canbus.codec import Decoded, FrameCodec
from candb import COUNTER_MODULO, is_protected
from hil.canbus.e2e import Reason

__all__ = ["E2EReceiver", "FrameVerdict"]


@dataclass(frozen=True)
class FrameVerdict:
    """What :meth:`E2EReceiver.check` made of one frame.

    Attributes
    ----------
    reason : Reason
        OK, INITIAL or OK_SOME_LOST when accepted, else why it was refused.
    detail : str
        Explanation of a refusal ("" when accepted).
    decoded : Decoded or None
        The decoded frame when accepted.
    lost : int
        Frames lost just before this one (counter jump - 1); 0 unless OK_SOME_LOST.
    """

    reason: Reason
    detail: str = ""
    decoded: Decoded | None = None
    lost: int = 0

    @property
    def accepted(self) -> bool:
        """Whether the frame may be used.

        Returns
        -------
        bool
        """
        return self.reason.accepted


@dataclass
class _CounterState:
    last: int


class E2EReceiver:
    """The E2E check of one receiving node: CRC, alive counter per ID, lost frames.

    The alive-counter rules follow AUTOSAR E2E profile 1. With ``delta`` = (received -
    last accepted) mod 15 for the frame's ID:

    * the first frame of an ID (after construction or :meth:`reset`) is accepted with
      any counter (INITIAL);
    * ``delta == 1`` is accepted (OK);
    * ``2 <= delta <= max_delta_counter`` is accepted and ``delta - 1`` frames are
      counted as lost (OK_SOME_LOST);
    * ``delta == 0`` is refused (REPEATED) and the state is kept;
    * ``delta > max_delta_counter`` is refused (WRONG_SEQUENCE) and the receiver
      re-synchronises on that counter, so the next frame in sequence is accepted (later
      AUTOSAR releases re-synchronise over a configurable number of frames; here it is one).

    A frame with a bad CRC or an invalid counter does not touch the counter state. A
    frame that passes E2E but carries a value outside the DBC's [min, max] advances
    the counter and is refused (OUT_OF_RANGE). Frames without the E2E header
    (``PlantTruth``) are only checked for structure and range.

    :meth:`check` never raises, whatever the input.

    Parameters
    ----------
    codec : FrameCodec, optional
        Codec to decode with; default one on the bench's DBC.
    frames : iterable of str, optional
        Names of the frames this node reads; any other frame is refused as UNKNOWN_ID
        (e.g. the ECU never reads ``PlantTruth``). Default: every frame in the DBC.
    max_delta_counter : int, default 2
        Largest counter jump still accepted, 1..14.
    max_delta_by_frame : dict of frame name -> int, optional
        A larger (or smaller) limit for some frames, 1..14 each: a frame whose content says by
        itself whether it is current (the ECU's InjectorCommand names its cylinder and TDC, the
        CrankTooth its tooth count) may bridge longer losses.

    Attributes
    ----------
    accepted : collections.Counter
        Frames accepted, by frame name.
    refused : collections.Counter
        Frames refused, by :class:`Reason`.
    lost : collections.Counter
        Frames inferred lost from counter jumps, by frame name.
    """

    def __init__(self, codec: FrameCodec | None = None, *, frames: Iterable[str] | None = None,
                 max_delta_counter: int = 2, max_delta_by_frame: dict[str, int] | None = None) -> None:
        limits = {"max_delta_counter": max_delta_counter, **(max_delta_by_frame or {})}
        for name, v in limits.items():
            if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v < COUNTER_MODULO:
                raise ValueError(f"{name} = {v!r} must be an integer in 1..14")
        self.codec = FrameCodec() if codec is None else codec
        if frames is None:
            self.frames = frozenset(self.codec.names)
        else:
            self.frames = frozenset(frames)
            unknown = sorted(self.frames - set(self.codec.names))
            if unknown:
                raise ValueError(f"frames {', '.join(unknown)} are not in the CAN database")
        self.max_delta_counter = max_delta_counter
        unknown = sorted(set(max_delta_by_frame or {}) - set(self.codec.names))
        if unknown:
            raise ValueError(f"max_delta_by_frame: frames {', '.join(unknown)} are not in the CAN database")
        self._max_delta = {self.codec.message(n).frame_id: v for n, v in (max_delta_by_frame or {}).items()}
        self.accepted: Counter[str] = Counter()
        self.refused: Counter[Reason] = Counter()
        self.lost: Counter[str] = Counter()
        self._state: dict[int, _CounterState] = {}

    def reset(self) -> None:
        """Forget every alive counter (the next frame of each ID is INITIAL); keep the tallies."""
        self._state.clear()

    def check(self, msg: object) -> FrameVerdict:
        """Check one received frame.

        Parameters
        ----------
        msg : can.Message
            The frame; anything else is refused, never raised on.

        Returns
        -------
        FrameVerdict
        """
        try:
            verdict = self._check(msg)
        except Exception as exc:  # noqa: BLE001 -- the contract is "never raise": e.g. an object whose
            # attributes raise when read. Counted as MALFORMED, with the exception in the detail.
            verdict = FrameVerdict(Reason.MALFORMED, f"{type(exc).__name__}: {exc}")
        if verdict.accepted:
            assert verdict.decoded is not None
            self.accepted[verdict.decoded.name] += 1
            if verdict.lost:
                self.lost[verdict.decoded.name] += verdict.lost
        else:
            self.refused[verdict.reason] += 1
        return verdict

    def _check(self, msg: object) -> FrameVerdict:
        reason, detail, frame, message = self.codec._inspect(msg)
        if message is not None and message.name not in self.frames:
            return FrameVerdict(Reason.UNKNOWN_ID, f"{message.name} is not read by this node")
        if reason is not Reason.OK:
            return FrameVerdict(reason, detail)
        assert frame is not None and message is not None
        accept, lost = Reason.OK, 0
        if is_protected(message):
            received = frame.data[1] & 0x0F
            state = self._state.get(frame.frame_id)
            if state is None:
                self._state[frame.frame_id] = _CounterState(received)
                accept = Reason.INITIAL
            else:
                delta = (received - state.last) % COUNTER_MODULO
                if delta == 0:
                    return FrameVerdict(Reason.REPEATED, f"{message.name}: counter {received} repeated")
                state.last = received
                limit = self._max_delta.get(frame.frame_id, self.max_delta_counter)
                if delta > limit:
                    return FrameVerdict(Reason.WRONG_SEQUENCE, f"{message.name}: counter jumped by {delta} to "
                                                               f"{received} (at most {limit} allowed)")
                if delta > 1:
                    accept, lost = Reason.OK_SOME_LOST, delta - 1
        reason, detail, decoded = self.codec._decode_checked(frame, message)
        if decoded is None:
            return FrameVerdict(reason, detail)
        return FrameVerdict(accept, "", decoded, lost)
