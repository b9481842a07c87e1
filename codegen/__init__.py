"""codegen: from a design file to fixed-point C, its calibration page and its A2L.

The stages (DESIGN.md): validate (:mod:`codegen.validate`) → formats and range proofs
(:mod:`codegen.fixedpoint`) → the render context (:mod:`codegen.generate`, the calibration values
one row each in :mod:`codegen.calrows`, the page in :mod:`codegen.calpage`) → render with Jinja2 →
the generated folder (:mod:`codegen.artifacts`); after a build, the A2L from the context and the
build's ELF (:mod:`codegen.a2l`, the ELF read by :mod:`codegen.elf`).

The names below are imported on first use (``codegen.generate`` pulls in Jinja2 and numpy; a
reader of the rows alone does not).
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "generate": "generate", "build_context": "generate", "render": "generate", "context_json": "generate",
    "GenerationError": "generate",
    "generated_files": "artifacts", "check_generated": "artifacts", "GeneratedError": "artifacts",
    "check_design": "validate", "check_context": "validate", "engine_facts": "validate",
    "calibration": "calpage", "ranges": "calpage",
    "CalRow": "calrows", "Sources": "calrows", "ROWS": "calrows", "CRANK_ROWS": "calrows", "cal_values": "calrows",
    "varied_values": "calrows", "smoke_limit_mg": "calrows",
    "QFormat": "fixedpoint", "choose": "fixedpoint", "FormatError": "fixedpoint",
    "read_elf": "elf", "ElfImage": "elf", "ElfError": "elf",
    "a2l_context": "a2l", "render_a2l": "a2l", "write_a2l": "a2l", "A2lError": "a2l",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    """The exported names, from their modules on first use."""
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{module}"), name)
