"""``dieselgov a2l``: the ECU's A2L for one build (the host's cffi module or the PowerPC ELF), from the
generated folder's render context; written only once pya2ldb has re-imported it without a warning
(:mod:`codegen.a2l` renders and checks, the command line picks the files and prints)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

A2L_FOLDER = Path("build/a2l")


def elf_of(choice: str) -> tuple[Path, str]:
    """The ELF ``--elf`` names and the A2L's default file stem: ``host`` (the release cffi module of
    ``make build``), ``ppc`` (``make build/ppc/dg_ecu.elf``) or a path."""
    from codegen.a2l import REMAKE, A2lError

    if choice == "host":
        from hil.host.build import BUILD, module_name

        found = sorted((BUILD / "release").glob(module_name("release") + "*.so"))
        if not found:
            raise A2lError(f"no host module in {BUILD / 'release'}: run {REMAKE['host']}")
        return found[0], "dg_ecu_host"
    if choice == "ppc":
        from hil.budget.elf import ELF

        return ELF, "dg_ecu_ppc"
    return Path(choice), Path(choice).stem


def cmd_a2l(args) -> int:
    import json
    from importlib.metadata import version

    from codegen.a2l import A2lError, a2l_context, render_a2l_context, write_a2l
    from hil.host.build import generated_folder

    elf, stem = elf_of(args.elf)
    folder = generated_folder(args.generated)  # checked as a build checks it: complete, current
    ctx = json.loads((folder / "dg_context.json").read_text(encoding="utf-8"))
    a2l = a2l_context(ctx, elf)
    out = args.out if args.out is not None else A2L_FOLDER / f"{stem}.a2l"
    try:
        report = write_a2l(out, render_a2l_context(a2l), expect=a2l["expect"])
    except A2lError as exc:  # generated, but refused by the re-import: a failed check, not bad input
        print(f"dieselgov a2l: {exc}", file=sys.stderr)
        return 1
    can = a2l["expect"]["can"]
    shown = os.path.relpath(elf) if Path(elf).resolve().is_relative_to(Path.cwd()) else elf
    print(f"wrote {out} for {shown} ({report.byte_order}): {report.characteristics} characteristics, "
          f"{report.axis_pts} AXIS_PTS, {report.measurements} measurements, {report.compu_methods} conversions, "
          f"{report.segments} memory segments; XCP on CAN 0x{can['master_id']:X}/0x{can['slave_id']:X} at "
          f"{can['baudrate']} bit/s")
    print(f"  pya2ldb {version('pya2ldb')} re-imported it without a warning and read back {report.compared} objects "
          "(addresses, datatypes, limits, conversions)")
    return 0


def host_a2l(path: Path | None = None) -> Path:
    """The host module's A2L (``build/a2l/dg_ecu_host.a2l`` by default), written again (and checked by
    the re-import) when it is missing or older than the module or the generated context."""
    import json

    from codegen.a2l import a2l_context, render_a2l_context, write_a2l
    from hil.host.build import generated_folder

    elf, stem = elf_of("host")
    out = path if path is not None else A2L_FOLDER / f"{stem}.a2l"
    folder = generated_folder(None)
    ctx_path = folder / "dg_context.json"
    if out.exists() and out.stat().st_mtime >= max(Path(elf).stat().st_mtime, ctx_path.stat().st_mtime):
        return out
    a2l = a2l_context(json.loads(ctx_path.read_text(encoding="utf-8")), elf)
    write_a2l(out, render_a2l_context(a2l), expect=a2l["expect"])
    print(f"wrote {out} (the host module's A2L, re-imported by pya2ldb)")
    return out
