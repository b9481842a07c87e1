"""The firmware cross-compiled for 32-bit PowerPC: the compiler flags, the ELF, its section sizes
against the MPC5644A's flash and RAM."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

from hil.host.build import FIRMWARE, ROOT, STRICT, VARIANTS, BuildError, generated_folder, secret_header

CROSS = os.environ.get("DG_PPC_CC", "powerpc-linux-gnu-gcc")
ELF = ROOT / "build" / "ppc" / "dg_ecu.elf"
CLOCK_HZ = 150e6
FLASH_BYTES = 4 * 1024 * 1024
RAM_BYTES = 192 * 1024
# the host build's strict flags and release optimisation (one list, hil/host/build.py), then the target's
# -g: the DWARF line table attributes each executed address to its source (the budget's breakdown);
# it does not change the code; -fstack-usage: the compiler's stack use per function (.su files)
FLAGS = [*STRICT, *VARIANTS["release"], "-fno-builtin", "-msoft-float", "-mcpu=powerpc", "-mbig-endian", "-fno-pic",
         "-mno-sdata", "-G0", "-g", "-fstack-usage"]
SECTIONS = (".text", ".rodata", ".data", ".bss")


class BudgetError(RuntimeError):
    """The budget cannot be measured (no cross compiler, no emulator) or is exceeded."""


def build_elf(*, generated: Path | None = None, design: Path | None | str = "default") -> Path:
    """Cross-compile the firmware, the generated folder's sources and the budget harness for PowerPC.

    Every ``firmware/src/*.c`` and every generated source (``codegen.artifacts.C_SOURCES``) is
    compiled, with ``firmware/src`` on the include path (the generated dispatch table includes the
    laws' headers); rebuilt only when a source, a header, the command or the compiler changed.

    Parameters
    ----------
    generated : Path, optional
        The generated folder (default ``build/generated``), checked as the host build checks it and
        never regenerated.
    design : Path or None or "default"
        The design the folder must have been generated from (as :func:`hil.host.build.generated_folder`).

    Returns
    -------
    Path
        The ELF, ``build/ppc/dg_ecu.elf``.

    Raises
    ------
    BudgetError
        No cross compiler, no device secret, or the cross compilation failed (its output in the message).
    """
    import hashlib

    from codegen.artifacts import C_SOURCES

    if shutil.which(CROSS) is None:
        raise BudgetError(f"{CROSS} not found: apt-get install gcc-powerpc-linux-gnu (or set DG_PPC_CC)")
    folder = generated_folder(generated, design)
    try:
        secret = secret_header()  # the XCP device secret (build/xcp/): the same the host build and the master get
    except BuildError as exc:
        raise BudgetError(str(exc)) from None
    src = sorted((FIRMWARE / "src").glob("*.c")) + [folder / name for name in C_SOURCES] + \
        sorted((FIRMWARE / "port").glob("*.c")) + sorted((FIRMWARE / "port").glob("*.S"))
    ELF.parent.mkdir(parents=True, exist_ok=True)
    cmd = [CROSS, *FLAGS, f"-I{FIRMWARE / 'include'}", f"-I{FIRMWARE / 'src'}", f"-I{FIRMWARE / 'port'}", f"-I{folder}",
           f"-I{secret.parent}",
           "-nostdlib", "-static",
           f"-Wl,-T,{FIRMWARE / 'port' / 'dg_ppc.ld'}", "-Wl,--build-id=none", "-Wl,-e,dg_reset",
           "-o", str(ELF), *map(str, src), "-lgcc"]
    # rebuilt only when a source, a header, the command or the compiler changed (a hash in a stamp)
    h = hashlib.sha256(" ".join(cmd).encode())
    h.update(subprocess.run([CROSS, "--version"], capture_output=True, text=True).stdout.encode())
    for path in [*src, *sorted((FIRMWARE / "include").glob("*.h")), *sorted((FIRMWARE / "src").glob("*.h")),
                 *sorted(folder.glob("*.h")), secret,
                 *sorted((FIRMWARE / "port").glob("*.h")), FIRMWARE / "port" / "dg_ppc.ld"]:
        h.update(path.name.encode() + path.read_bytes())
    stamp = ELF.with_suffix(".stamp")
    if ELF.exists() and stamp.exists() and stamp.read_text() == h.hexdigest():
        return ELF
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ELF.parent)  # the .su files land beside the ELF
    if proc.returncode != 0:
        raise BudgetError(f"cross compilation failed:\n{proc.stderr}")
    stamp.write_text(h.hexdigest())
    return ELF


def section_sizes(elf: Path = ELF) -> dict[str, int]:
    """Bytes of .text, .rodata, .data and .bss (those the ELF has).

    Parameters
    ----------
    elf : Path
        A PowerPC ELF (default the budget's).

    Returns
    -------
    dict of str to int
        Bytes by section name.
    """
    from codegen.elf import read_elf

    return {name: size for name, size in read_elf(elf).section_sizes.items() if name in SECTIONS}


def memory_use(sections: dict[str, int]) -> tuple[int, int]:
    """The flash and RAM an ELF's sections take.

    Code, constants and initial data are in flash; data and bss in RAM (the stack not counted).

    Parameters
    ----------
    sections : dict of str to int
        Bytes by section (:func:`section_sizes`).

    Returns
    -------
    tuple of (int, int)
        (flash, RAM) bytes.
    """
    flash = sections.get(".text", 0) + sections.get(".rodata", 0) + sections.get(".data", 0)
    ram = sections.get(".data", 0) + sections.get(".bss", 0)
    return flash, ram
