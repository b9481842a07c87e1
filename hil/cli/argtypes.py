"""Argument types of the command line: each parses one value or refuses it with a message that
argparse prints as ``dieselgov sil: error: argument --loss: ...`` (exit code 2).

Numbers are refused when not finite (``nan``, ``inf``, ``1e400``) or outside their range; paths
when they name the wrong kind of thing (an output folder that is an existing file, a design file
that is a folder). Nothing here touches the disk beyond looking.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Callable

SEED_LIMIT = 2**32  # numpy's seeds are unsigned 32-bit words


def _float(text: str) -> float | None:
    """The finite float ``text`` spells, else None."""
    try:
        v = float(text)
    except ValueError:
        return None
    return v if math.isfinite(v) else None


def _int(text: str) -> int | None:
    try:
        return int(text)
    except ValueError:
        return None


def float_in(lo: float, hi: float = math.inf, *, lo_open: bool = False, hi_open: bool = False,
             what: str = "a number") -> Callable[[str], float]:
    """A finite float in the interval, e.g. ``float_in(0, 1, hi_open=True)`` for [0, 1)."""
    rng = f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open or hi == math.inf else ']'}"

    def parse(text: str) -> float:
        v = _float(text)
        if v is None or not ((v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)):
            raise argparse.ArgumentTypeError(f"{text!r} is not {what} in {rng}")
        return v

    return parse


def int_in(lo: int, hi: int | None = None, *, what: str = "a whole number") -> Callable[[str], int]:
    """An integer in [lo, hi] (``hi`` None: no upper bound)."""
    rng = f"[{lo}, {hi}]" if hi is not None else f"[{lo}, inf)"

    def parse(text: str) -> int:
        v = _int(text)
        if v is None or v < lo or (hi is not None and v > hi):
            raise argparse.ArgumentTypeError(f"{text!r} is not {what} in {rng}")
        return v

    return parse


probability = float_in(0.0, 1.0, hi_open=True, what="a probability")
non_negative_float = float_in(0.0, what="a finite number")
positive_float = float_in(0.0, lo_open=True, what="a finite number")
non_negative_int = int_in(0)
positive_int = int_in(1)
seed = int_in(0, SEED_LIMIT - 1, what="a seed")
share = float_in(0.0, 1.0, lo_open=True, what="a share")


def _file_above(path: Path) -> Path | None:
    """The first existing ancestor of ``path`` that is not a folder (no folder can be made there)."""
    for parent in path.parents:
        if parent.exists():
            return None if parent.is_dir() else parent
    return None


def _no_file_above(text: str, path: Path) -> Path:
    """``path``, after checking no file stands where one of its folders would have to be made."""
    above = _file_above(path)
    if above is not None:
        raise argparse.ArgumentTypeError(f"{text}: {above} is a file, so no folder can be made there")
    return path


def output_folder(text: str) -> Path:
    """A folder to write into: may not exist yet; not an existing file, nor below one."""
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is an existing file, not a folder to write into")
    return _no_file_above(text, path)


def output_file(text: str) -> Path:
    """A file to write: may not exist yet; not an existing folder, nor below a file."""
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a folder; name the file to write (e.g. {path / 'design.json'})")
    return _no_file_above(text, path)


def input_file(what: str, *, fix: str = "") -> Callable[[str], Path]:
    """An existing file to read (not a folder), e.g. ``input_file("campaign file")``; ``fix``: how to
    make one, said when it does not exist."""
    def parse(text: str) -> Path:
        path = Path(text)
        if path.is_dir():
            raise argparse.ArgumentTypeError(f"{text} is a folder, not a {what}")
        if not path.exists():
            raise argparse.ArgumentTypeError(f"{what} {text} does not exist" + (f"; {fix}" if fix else ""))
        return path
    return parse


# an existing design file (not a folder)
design_file = input_file("design file", fix="make it with `dieselgov identify`")
_gains_file = input_file("tuned-gains file", fix="write one with `dieselgov tune --gains-out FILE`, or pass `none`")


def gains_file(text: str) -> Path | None:
    """An existing tuned-gains file (TOML), or ``none`` for no tuned PIDs."""
    return None if text.strip().lower() == "none" else _gains_file(text)


def input_folder(what: str) -> Callable[[str], Path]:
    """An existing folder to read, e.g. ``input_folder("campaign folder")``."""
    def parse(text: str) -> Path:
        path = Path(text)
        if not path.is_dir():
            raise argparse.ArgumentTypeError(f"{what} {text} {'is a file' if path.exists() else 'does not exist'}")
        return path
    return parse


def a2l_file(text: str) -> Path:
    """An existing A2L file (``NAME.a2l``), read and never written."""
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a folder, not an A2L file")
    if path.suffix.lower() != ".a2l":
        raise argparse.ArgumentTypeError(f"{text}: an A2L file's name ends in .a2l (`dieselgov a2l --out FILE.a2l` "
                                         "writes one)")
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"A2L file {text} does not exist; write it with `dieselgov a2l --out {text}`, "
                                         "or leave out --a2l for the host module's (made when missing or stale)")
    return path


def design_path(text: str) -> Path:
    """A design file that may not exist yet (the command identifies one, or says how): not a folder."""
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a folder, not a design file")
    return path


class TimeSpan(argparse.Action):
    """``--silence START END``: two finite times in seconds with 0 <= START < END."""

    def __init__(self, option_strings, dest, **kwargs):
        kwargs.setdefault("metavar", ("START_S", "END_S"))
        super().__init__(option_strings, dest, nargs=2, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        start, end = (_float(v) for v in values)
        if start is None or end is None or not 0.0 <= start < end:
            raise argparse.ArgumentError(self, f"'{values[0]} {values[1]}' is not a span START END of finite seconds "
                                               "with 0 <= START < END")
        setattr(namespace, self.dest, (start, end))


def expectation(text: str) -> str:
    """A run's documented outcome, ``OUTCOME[:CAUSE,...]`` (see :mod:`hil.loop.verdict`)."""
    from hil.loop.verdict import ExpectError, parse_expect

    try:
        parse_expect(text)
    except ExpectError as exc:
        raise argparse.ArgumentTypeError(f"{text!r}: {exc}") from None
    return text
