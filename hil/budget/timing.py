"""The e200z4 cycle table (``hil/e200z4_timing.toml`` [cycles]): each instruction class's cycles, and
the class of an instruction by its mnemonic, as the emulator and the static bound price them."""

from __future__ import annotations

import tomllib
from pathlib import Path

from hil.budget.elf import BudgetError

DEFAULT_TIMING = Path(__file__).resolve().parents[1] / "e200z4_timing.toml"


def load_timing(path: Path | None = None) -> dict[str, int]:
    """The [cycles] table of a timing file.

    Parameters
    ----------
    path : Path, optional
        The timing file (default: the e200z4 one, ``hil/e200z4_timing.toml``); another file must give
        whole cycles >= 0 for exactly the default's instruction classes.

    Returns
    -------
    dict of str to int
        Cycles by instruction class.

    Raises
    ------
    BudgetError
        The file cannot be read, or its classes or cycles are not the default's kind.
    """
    path = path or DEFAULT_TIMING
    try:
        timing = dict(tomllib.loads(path.read_text())["cycles"])
    except (OSError, KeyError, ValueError) as exc:
        raise BudgetError(f"timing table {path}: {exc}") from None
    if path != DEFAULT_TIMING:
        want = set(load_timing())
        if set(timing) != want:
            raise BudgetError(f"timing table {path} must give cycles for exactly {', '.join(sorted(want))} "
                              f"(it has {', '.join(sorted(timing)) or 'none'})")
        bad = [k for k, v in timing.items() if not (isinstance(v, int) and not isinstance(v, bool) and v >= 0)]
        if bad:
            raise BudgetError(f"timing table {path}: {', '.join(bad)} must be whole cycles >= 0")
    return timing


def _category(mnemonic: str) -> str:
    m = mnemonic.rstrip(".")
    if m in ("rfi", "rfci", "rfdi", "rfmci"):
        return "rfi"
    if m in ("mbar", "msync", "eieio"):  # capstone shows mbar 0 as eieio (the same encoding)
        return "mbar"
    if m.startswith(("lmw", "stmw")):
        return "load_multiple"
    if m.startswith(("divw", "divd")):
        return "divide"
    if m.startswith(("mull", "mulh")):
        return "multiply"
    if m[0] == "b":
        return "branch"
    if m.startswith(("lbz", "lhz", "lha", "lwz", "lwa", "lhbr", "lwbr", "lbzu", "lwzu", "lhzu")) or \
            (m.startswith("l") and m[:2] in ("lb", "lh", "lw")):
        return "load"
    if m.startswith(("stb", "sth", "stw")):
        return "store"
    if m.startswith(("mfspr", "mtspr", "mfmsr", "mtmsr", "sync", "isync", "mfcr", "mtcr", "mtctr", "mfctr",
                     "mtlr", "mflr", "twi", "tw", "sc")):
        return "system" if m.startswith(("mfspr", "mtspr", "mfmsr", "mtmsr", "sync", "isync", "sc", "tw")) \
            else "integer"
    return "integer"
