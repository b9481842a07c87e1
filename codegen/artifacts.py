"""The generated folder as one artifact: every file `dieselgov generate` writes, rendered as
strings (the caller writes them), and the check a build makes before it compiles them.

One writer: only ``dieselgov generate`` (``make generate``) writes a generated folder. The host
build and the PowerPC build read one (``build/generated`` by default, any ``--out`` folder
otherwise) and refuse, in one line that names the file and the command that makes it, a folder
with a file missing, a file from another generation than its neighbours, tables generated from
another design than the one in force (the banners carry the design file's sha256), CAN code
that is not what cantools makes of the DBC now, or governor laws (codes, dispatch table) that are
not what codegen renders from the controller registry now (``codegen/laws.py``).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from .can_c import CAN_FILES, CAN_PREFIX, can_files  # dg_can.h, dg_can.c, dg_can_map.h
from .generate import DBC_PATH, OUTPUTS, GenerationError, generate
from .laws import LAW_FILES, render_laws

CONTEXT = "dg_context.json"
FILES = (*OUTPUTS, CONTEXT, *CAN_FILES, *LAW_FILES)  # everything `dieselgov generate` writes
C_SOURCES = tuple(name for name in FILES if name.endswith(".c"))  # what a build compiles


class GeneratedError(GenerationError):
    """A generated folder is missing a file or is stale; the message names the file and the command."""


def can_sources(prefix: str = CAN_PREFIX) -> tuple[str, ...]:
    """The CAN files' texts in :data:`CAN_FILES` order, from the DBC (candb/engine.dbc): the
    cantools pack/unpack C and ``dg_can_map.h`` (codegen/can_c.py)."""
    files = can_files(prefix)
    return tuple(files[name] for name in CAN_FILES)


def generated_files(design, *, design_text: str | None = None, engine=None, source: str = "<design>") -> dict[str, str]:
    """Every file of the generated folder, rendered as strings (the caller writes them).

    Parameters
    ----------
    design : Design
        The design (:func:`codegen.generate.generate`, same arguments).
    design_text : str or None, keyword-only
        The design file as read.
    engine : plant.params.EngineParams or None, keyword-only
        The engine file the command was given (its facts must be the design's).
    source : str, keyword-only
        The design file's name, for messages.

    Returns
    -------
    dict
        ``{file name: text}``: the tables, formats and render context, and the CAN code from the DBC.

    Raises
    ------
    DesignError, GenerationError
        Before anything is returned.
    """
    files = generate(design, design_text=design_text, engine=engine, source=source)
    files.update(zip(CAN_FILES, can_sources()))
    files.update(render_laws())  # the laws' codes and dispatch table, from the controller registry
    assert tuple(sorted(files)) == tuple(sorted(FILES))
    return files


def make_command(folder: Path, design: Path | None) -> str:
    """The command that (re)makes ``folder``, for error messages."""
    d = design if design is not None else Path("DESIGN.json")
    return f"run `make generate` or `dieselgov generate --design {d} --out {folder}`"


def check_generated(folder: Path, *, design: Path | None = None) -> None:
    """Refuse a generated folder a build must not compile.

    ``folder`` must hold every file of :data:`FILES`; the banners of the tables and formats the
    design hash of its ``dg_context.json``; when ``design`` is given and exists, that hash must be
    the sha256 of the design file as it is now; the CAN code must be what cantools makes of the DBC now.
    Reads only: nothing is regenerated.

    Parameters
    ----------
    folder : Path
        The generated folder.
    design : Path or None, keyword-only
        The design file the folder must have been generated from (None: not compared).

    Raises
    ------
    GeneratedError
        One line naming the file and the command that remakes it.
    """
    folder = Path(folder)
    how = make_command(folder, design)
    for name in FILES:
        if not (folder / name).is_file():
            raise GeneratedError(f"{folder / name} is missing: {how}")
    try:
        digest = json.loads((folder / CONTEXT).read_text(encoding="utf-8"))["design_sha256"]
    except (ValueError, KeyError, TypeError):
        raise GeneratedError(f"{folder / CONTEXT} is not a render context with a design_sha256: {how}") from None
    for name in OUTPUTS:
        if digest not in (folder / name).read_text(encoding="utf-8"):
            raise GeneratedError(f"{folder / name} was not generated with {folder / CONTEXT} (another design's "
                                 f"banner): {how}")
    if design is not None and Path(design).is_file():
        now = hashlib.sha256(Path(design).read_text(encoding="utf-8").encode()).hexdigest()  # as generate() hashes it
        if now != digest:
            raise GeneratedError(f"{folder / CONTEXT} is stale: generated from design sha256 {digest[:12]}, "
                                 f"{design} is now {now[:12]}: {how}")
    for name, text in zip(CAN_FILES, can_sources()):  # cantools' banner has no hash: compare the text
        if (folder / name).read_text(encoding="utf-8") != text:
            raise GeneratedError(f"{folder / name} is stale: not what codegen generates from {DBC_PATH}: {how}")
    for name, text in render_laws().items():  # from the registry, no banner hash: compare the text
        if (folder / name).read_text(encoding="utf-8") != text:
            raise GeneratedError(f"{folder / name} is stale: not what codegen renders from controllers/registry.py: "
                                 f"{how}")
