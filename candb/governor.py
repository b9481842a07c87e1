"""The bus side of the governor laws: ``SpeedReference.Governor``'s choices, range and comment in
``candb/engine.dbc`` follow the controller registry (``controllers/registry.py``): every ``on_ecu``
law is a choice, its value the law's ``code`` (the firmware's ``DG_GOV_<NAME>``).

The shipped DBC is written from the registry (``python -m candb --write``, run by ``make
generate``), so that an outside tool (cantools, canmatrix, CANape) reading the file sees the
choices the ECU takes; :func:`governor_dbc_text` is that rewrite, :func:`check_governor_signal`
the check codegen makes before it renders the firmware's choice-to-law table.
"""

from __future__ import annotations

import re
from typing import Iterable

from cantools.database.can import Database

import controllers.registry as registry
from controllers.registry import ControllerSpec

from .database import _message

__all__ = ["GOVERNOR_FRAME", "GOVERNOR_SIGNAL", "GovernorChoiceError", "check_governor_signal", "governor_choices",
           "governor_comment", "governor_dbc_text", "law_macro"]

GOVERNOR_FRAME = "SpeedReference"
GOVERNOR_SIGNAL = "Governor"
SYNC_COMMAND = "python -m candb --write"  # what `make generate` runs


class GovernorChoiceError(ValueError):
    """The DBC's Governor signal cannot carry, or does not carry, the registry's ECU laws."""


def governor_choices(controllers: Iterable[ControllerSpec] | None = None) -> dict[int, str]:
    """The Governor choices the registry gives: the ``on_ecu`` laws by their codes.

    Parameters
    ----------
    controllers : iterable of ControllerSpec, optional
        Default the registry's ``CONTROLLERS`` as they are at the call (a law a test adds to the
        registry is seen).

    Returns
    -------
    dict of int to str
        ``{code: name}``, ordered by code.

    Raises
    ------
    GovernorChoiceError
        If an ``on_ecu`` law has no code (or a negative one) or two share a code.
    """
    choices: dict[int, str] = {}
    for c in registry.CONTROLLERS if controllers is None else controllers:
        if not c.on_ecu:
            continue
        if c.code is None or isinstance(c.code, bool) or not isinstance(c.code, int) or c.code < 0:
            raise GovernorChoiceError(f"controllers/registry.py: {c.name} runs on the ECU (on_ecu) but its code is "
                                      f"{c.code!r}; give it its DG_GOV_ number (a non-negative int)")
        if c.code in choices:
            raise GovernorChoiceError(f"controllers/registry.py: {c.name} and {choices[c.code]} share code {c.code}; "
                                      "every firmware law needs its own")
        choices[c.code] = c.name
    if not choices:
        raise GovernorChoiceError("controllers/registry.py has no on_ecu law: the ECU needs at least one governor")
    return dict(sorted(choices.items()))


def law_macro(name: str) -> str:
    """The firmware's constant of a law: ``DG_GOV_<NAME>`` (``-`` as ``_``, upper case).

    Parameters
    ----------
    name : str
        The law's registry name (e.g. ``"PID-GS"``).

    Returns
    -------
    str
        E.g. ``"DG_GOV_PID_GS"``.
    """
    return "DG_GOV_" + re.sub(r"[^0-9A-Za-z]", "_", name).upper()


def governor_comment(choices: dict[int, str]) -> str:
    """The DBC comment of the Governor signal for ``choices``.

    Parameters
    ----------
    choices : dict of int to str
        ``{code: name}`` (:func:`governor_choices`).

    Returns
    -------
    str
    """
    listed = ", ".join(f"{code} {name}" for code, name in choices.items())
    return (f"Governor law the ECU shall run: {listed} (the on_ecu laws of controllers/registry.py, each by its "
            f"code; any other value is refused as BAD_INPUT). Written from the registry by `{SYNC_COMMAND}`.")


def _fits(length: int, choices: dict[int, str], where: str) -> None:
    top = max(choices)
    if top >= 2**length:
        raise GovernorChoiceError(f"{where}: {GOVERNOR_FRAME}.{GOVERNOR_SIGNAL} has {length} bit(s), too few for code "
                                  f"{top} of {choices[top]}; widen the signal in candb/engine.dbc (its bit length) "
                                  "or give the law a smaller code")


def check_governor_signal(db: Database | None = None, choices: dict[int, str] | None = None) -> None:
    """Check that the database's Governor signal carries exactly the registry's ECU laws.

    Its bit length must fit every code, its choices be ``{code: name}`` and its range the
    codes' [min, max].

    Parameters
    ----------
    db : cantools.database.can.Database, optional
        Default the bench's DBC.
    choices : dict of int to str, optional
        Default :func:`governor_choices` of the registry.

    Raises
    ------
    GovernorChoiceError
        Naming what differs and the command that rewrites the DBC.
    """
    choices = governor_choices() if choices is None else choices
    sig = _message(GOVERNOR_FRAME, db).get_signal_by_name(GOVERNOR_SIGNAL)
    _fits(sig.length, choices, "the CAN database")
    have = {int(v): str(n) for v, n in (sig.choices or {}).items()}
    limits = (sig.minimum, sig.maximum)
    if have != choices or limits != (min(choices), max(choices)):
        raise GovernorChoiceError(
            f"the CAN database's {GOVERNOR_FRAME}.{GOVERNOR_SIGNAL} choices {have} [{limits[0]}|{limits[1]}] are not the "
            f"registry's on_ecu laws {choices} [{min(choices)}|{max(choices)}]: run `make generate` ({SYNC_COMMAND})")


_SIGNAL_RE = r"(\n SG_ {sig} : \d+\|(\d+)@1[+-] \([^)]*\) \[)[^|\]]*\|[^\]]*(\])"


def governor_dbc_text(text: str, choices: dict[int, str] | None = None) -> str:
    """The DBC text with the Governor signal's range, choices (``VAL_``) and comment written from ``choices``.

    Only those three are rewritten, in place; the rest of the file is kept byte for byte.

    Parameters
    ----------
    text : str
        A bench DBC's text.
    choices : dict of int to str, optional
        Default :func:`governor_choices` of the registry.

    Returns
    -------
    str

    Raises
    ------
    GovernorChoiceError
        If the text has no Governor signal in its frame, or its bit length is too small for a code.
    """
    choices = governor_choices() if choices is None else choices
    frame = re.search(rf"\nBO_ (\d+) {GOVERNOR_FRAME}: [^\n]*((?:\n SG_ [^\n]*)*)", text)
    sig = re.search(_SIGNAL_RE.format(sig=GOVERNOR_SIGNAL), frame.group(2)) if frame else None
    if frame is None or sig is None:
        raise GovernorChoiceError(f"the DBC has no signal {GOVERNOR_SIGNAL} in a frame {GOVERNOR_FRAME} (SG_ ... @1+/-)")
    _fits(int(sig.group(2)), choices, "the DBC")
    frame_id = frame.group(1)
    body = _SIGNAL_RE.format(sig=GOVERNOR_SIGNAL)
    start, end = frame.span(2)
    block = re.sub(body, lambda m: f"{m.group(1)}{min(choices)}|{max(choices)}{m.group(3)}", text[start:end], count=1)
    text = text[:start] + block + text[end:]
    vals = " ".join(f'{code} "{name}"' for code, name in choices.items())
    text = _replace_line(text, rf"VAL_ {frame_id} {GOVERNOR_SIGNAL} [^\n]*;", f"VAL_ {frame_id} {GOVERNOR_SIGNAL} {vals} ;",
                         "VAL_")
    comment = governor_comment(choices).replace('"', "'")
    return _replace_line(text, rf'CM_ SG_ {frame_id} {GOVERNOR_SIGNAL} "[^"]*";',
                         f'CM_ SG_ {frame_id} {GOVERNOR_SIGNAL} "{comment}";', "CM_ SG_")


def _replace_line(text: str, pattern: str, line: str, kind: str) -> str:
    new, n = re.subn(rf"(?m)^{pattern}$", lambda _m: line, text, count=1)
    if n == 0:
        raise GovernorChoiceError(f"the DBC has no {kind} line of {GOVERNOR_FRAME}.{GOVERNOR_SIGNAL} to rewrite: "
                                  "add one (any content) and run the rewrite again")
    return new
