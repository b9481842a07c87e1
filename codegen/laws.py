"""The firmware's governor laws from the controller registry: their ``DG_GOV_<NAME>`` codes and the
dispatch table, rendered into ``dg_laws.h`` and ``dg_laws.c`` of the generated folder.

A firmware law is one registry entry (``controllers/registry.py``: ``in_firmware=True``, its
``code``, the model its ``observer`` runs on) and one C step function,
``int32_t dg_law_<name>_step(dg_gov_t *g, const dg_law_in_t *s)`` (``firmware/src/dg_law.h``),
declared in ``firmware/src/dg_law_<name>.h`` (``<name>`` the registry's, lower case, ``-`` as
``_``). Everything here is computed in plain Python first (:func:`firmware_laws`), then rendered
(:func:`render_laws`); the renderer only formats. An entry the firmware cannot dispatch is a
:class:`LawError` naming the entry and what is missing, before anything is written; a header that
declares the step with no unit that defines it is a link error naming ``dg_law_<name>_step``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from jinja2 import Environment, FileSystemLoader, StrictUndefined

from .generate import TEMPLATES, GenerationError

FIRMWARE_SRC = Path(__file__).resolve().parents[1] / "firmware" / "src"
LAW_FILES = ("dg_laws.h", "dg_laws.c")  # what render_laws returns, into the generated folder
# the registry's observer field -> the dispatch entry's DG_LAW_OBSERVER_* (firmware/src/dg_law.h)
OBSERVER_MODELS = {None: "DG_LAW_OBSERVER_NONE", "table": "DG_LAW_OBSERVER_TABLE",
                   "scheduled": "DG_LAW_OBSERVER_SCHEDULED"}


class LawError(GenerationError):
    """A registry entry the firmware cannot dispatch (the entry and the fix named in the message)."""


@dataclass(frozen=True)
class FirmwareLaw:
    """One firmware law as the C needs it.

    Parameters
    ----------
    name : str
        The registry's name (``"PID-GS"``).
    code : int
        Its ``DG_GOV_<NAME>`` code, the index of its dispatch entry.
    macro : str
        ``DG_GOV_<NAME>`` (``-`` as ``_``).
    step : str
        Its C step function, ``dg_law_<name>_step``.
    header : str
        The header that declares it, ``dg_law_<name>.h`` (in ``firmware/src``).
    observer : str
        The dispatch entry's ``DG_LAW_OBSERVER_*``.
    """

    name: str
    code: int
    macro: str
    step: str
    header: str
    observer: str


def c_name(name: str) -> str:
    """A registry name as the C spells it: ``"PID-GS"`` -> ``"pid_gs"``.

    Parameters
    ----------
    name : str
        The registry's name of a law.

    Returns
    -------
    str
        Lower case, ``-`` as ``_``.
    """
    return name.lower().replace("-", "_")


def _declares(header: Path, step: str) -> bool:
    text = header.read_text(encoding="utf-8") if header.is_file() else ""
    return re.search(rf"^int32_t {step}\(dg_gov_t \*g, const dg_law_in_t \*s\);$", text, flags=re.M) is not None


def firmware_laws(controllers=None, src: Path = FIRMWARE_SRC) -> list[FirmwareLaw]:
    """The firmware laws of the registry, checked, in the order of their codes.

    Parameters
    ----------
    controllers : sequence of ControllerSpec, optional
        The registry's entries (default ``controllers.registry.CONTROLLERS``).
    src : Path
        The folder of the laws' headers (default ``firmware/src``).

    Returns
    -------
    list of FirmwareLaw
        One per ``in_firmware`` entry; their codes are 0 .. n - 1.

    Raises
    ------
    LawError
        An entry with no code, a code used twice or out of 0 .. n - 1, an unknown observer model,
        or no C step function declared where the entry's name says.
    """
    if controllers is None:
        from controllers.registry import CONTROLLERS as controllers
    laws = []
    for c in controllers:
        if not c.in_firmware:
            continue
        where = f"controllers/registry.py: {c.name}"
        if not isinstance(c.code, int) or isinstance(c.code, bool):
            raise LawError(f"{where} is in_firmware but has no integer code: give it the next free code")
        if c.observer not in OBSERVER_MODELS:
            raise LawError(f"{where}: observer {c.observer!r} is not one of "
                           f"{', '.join(repr(k) for k in OBSERVER_MODELS)}")
        name = c_name(c.name)
        step, header = f"dg_law_{name}_step", f"dg_law_{name}.h"
        if not _declares(src / header, step):
            raise LawError(f"{where} is in_firmware but the firmware has no C step function {step}: declare "
                           f"`int32_t {step}(dg_gov_t *g, const dg_law_in_t *s);` in firmware/src/{header} and "
                           f"define it in a firmware/src/dg_law_*.c (firmware/src/dg_law.h), or set in_firmware=False")
        laws.append(FirmwareLaw(c.name, c.code, "DG_GOV_" + name.upper(), step, header, OBSERVER_MODELS[c.observer]))
    codes = sorted(law.code for law in laws)
    if codes != list(range(len(laws))):
        seen = {}
        for law in laws:
            if law.code in seen:
                raise LawError(f"controllers/registry.py: {law.name} and {seen[law.code]} share code {law.code}: "
                               "each firmware law needs its own")
            seen[law.code] = law.name
        raise LawError(f"controllers/registry.py: the firmware laws' codes are {codes}: they must be 0 .. "
                       f"{len(laws) - 1} (the index of the dispatch table), without a gap")
    return sorted(laws, key=lambda law: law.code)


def law_context(controllers=None, src: Path = FIRMWARE_SRC) -> dict:
    """What the templates need: the laws (:func:`firmware_laws`) and the ECU's default law's code.

    Parameters
    ----------
    controllers : sequence of ControllerSpec, optional
        As :func:`firmware_laws`.
    src : Path
        As :func:`firmware_laws`.

    Returns
    -------
    dict
        ``laws`` (list of dict, by code) and ``default_code`` (the first ``on_ecu`` law's, as
        ``controllers.registry.ECU_GOVERNORS`` orders them).

    Raises
    ------
    LawError
        As :func:`firmware_laws`, or no firmware law on the ECU.
    """
    from controllers.registry import ECU_GOVERNORS

    if controllers is None:
        from controllers.registry import CONTROLLERS as controllers
    laws = firmware_laws(controllers, src)
    # the registry's default first (ECU_GOVERNORS), else the first on_ecu law
    ecu = sorted((c for c in controllers if c.on_ecu and c.in_firmware), key=lambda c: c.name != ECU_GOVERNORS[0])
    if not ecu:
        raise LawError("controllers/registry.py: no firmware law is on_ecu: the ECU needs a default law")
    return {"laws": [law.__dict__ for law in laws], "default_code": ecu[0].code}


def render_laws(controllers=None, src: Path = FIRMWARE_SRC) -> dict[str, str]:
    """``dg_laws.h`` (the codes) and ``dg_laws.c`` (the dispatch table) as strings.

    Parameters
    ----------
    controllers : sequence of ControllerSpec, optional
        As :func:`firmware_laws`.
    src : Path
        As :func:`firmware_laws`.

    Returns
    -------
    dict of str to str
        {file name: text} for :data:`LAW_FILES`; the same registry gives the same bytes.

    Raises
    ------
    LawError
        As :func:`law_context`.
    """
    ctx = law_context(controllers, src)
    env = Environment(loader=FileSystemLoader(str(TEMPLATES)), undefined=StrictUndefined, keep_trailing_newline=True,
                      trim_blocks=True, lstrip_blocks=True, autoescape=False)
    return {name: env.get_template(name + ".j2").render(**ctx) for name in LAW_FILES}


def law_codes() -> list[tuple[int, str]]:
    """(code, NAME) of every firmware law by code, ``NAME`` as ``DG_GOV_<NAME>`` spells it (the A2L's
    value table of the governor measurement).

    Returns
    -------
    list of tuple of (int, str)
    """
    return [(law.code, law.macro.removeprefix("DG_GOV_")) for law in firmware_laws()]
