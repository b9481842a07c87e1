"""The one ELF reader: symbols, sections, segments and addresses of a build (the host's cffi module
or the PowerPC ELF), read with pyelftools once into plain data.

Its readers: the A2L (:mod:`codegen.a2l`: object symbols, the reference page's bytes, XCP
addresses), the cycle budget (:mod:`hil.budget`: load segments, section sizes, every symbol's
address), XCP (:mod:`hil.xcp.names`: object symbols) and the tests that look at the code (function
symbols). Reading the DWARF line programs (the budget's breakdown by source part) is not part of it.

XCP addresses: for the PowerPC ELF (an executable) the absolute link address; for the host's shared
object the address relative to the object's ELF header, ``(uintptr_t)&sym - (uintptr_t)&__ehdr_start``,
which is the symbol's ``st_value`` minus the link address of the load segment that maps file offset 0.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

__all__ = ["ElfError", "ElfImage", "ElfSymbol", "read_elf"]

# the commands that make each kind of ELF, for error messages
REMAKE = {"host": "`make build`", "ppc": "`make build/ppc/dg_ecu.elf`"}
SHF_ALLOC = 0x2


class ElfError(ValueError):
    """An ELF file is missing or unreadable; the message names the file and the command that makes it."""


@dataclass(frozen=True)
class ElfSymbol:
    """A defined symbol: its link address (``st_value``), size (bytes) and section index (``st_shndx``)."""

    value: int
    size: int
    section: int


@dataclass(frozen=True)
class ElfImage:
    """One ELF file read into plain data.

    Parameters
    ----------
    path : Path
        The file.
    sha256 : str
        Its digest.
    little_endian : bool
        Its byte order.
    shared : bool
        ET_DYN (the host's cffi module): XCP addresses relative to the ELF header.
    base : int
        Link address of the ELF header (ET_DYN) or 0 (ET_EXEC: absolute addresses).
    machine : str
        ``e_machine``.
    symbols : dict of str to ElfSymbol
        The defined data objects (STT_OBJECT) of ``.symtab`` (the first of a name): what the A2L describes.
    sections : dict of int to (int, bytes or None)
        The loaded (SHF_ALLOC) sections by index: (address, data; None for NOBITS).
    has_symtab : bool
        Whether the file has a ``.symtab`` (a stripped build has not).
    addresses : dict of str to int
        ``st_value`` of every named symbol of ``.symtab`` (the last of a name).
    functions : tuple of (int, int, str)
        (start, end, name) of every function symbol of ``.symtab`` with a size, by address.
    section_sizes : dict of str to int
        ``sh_size`` of every section by name.
    segments : tuple of (int, int, bytes)
        (virtual address, memory size, file data) of every PT_LOAD segment.
    dynamic : dict of str to ElfSymbol
        The defined data objects of ``.dynsym`` (a shared object's exports; empty for an executable).
    """

    path: Path
    sha256: str
    little_endian: bool
    shared: bool
    base: int
    machine: str
    symbols: dict[str, ElfSymbol]
    sections: dict[int, tuple[int, bytes | None]]
    has_symtab: bool = True
    addresses: dict[str, int] | None = None
    functions: tuple[tuple[int, int, str], ...] = ()
    section_sizes: dict[str, int] | None = None
    segments: tuple[tuple[int, int, bytes], ...] = ()
    dynamic: dict[str, ElfSymbol] | None = None

    @property
    def kind(self) -> str:
        """``"host"`` (a shared object) or ``"ppc"`` (an executable)."""
        return "host" if self.shared else "ppc"

    def xcp_address(self, name: str) -> int:
        """The XCP address of an object symbol: its link address less :attr:`base`.

        Parameters
        ----------
        name : str
            The object symbol.

        Returns
        -------
        int
        """
        return self.symbols[name].value - self.base

    def read(self, name: str, offset: int, size: int) -> bytes | None:
        """Bytes of a symbol as the image holds them.

        Parameters
        ----------
        name : str
            The object symbol.
        offset, size : int
            Where in it, and how many bytes.

        Returns
        -------
        bytes or None
            None for a symbol in a section without file data (.bss).
        """
        sym = self.symbols[name]
        addr, data = self.sections.get(sym.section, (0, None))
        if data is None:
            return None
        start = sym.value - addr + offset
        return data[start:start + size]


def _symbols(elf) -> tuple[dict[str, ElfSymbol], dict[str, ElfSymbol], dict[str, int], list[tuple[int, int, str]],
                           bool]:
    objects: dict[str, ElfSymbol] = {}
    dynamic: dict[str, ElfSymbol] = {}
    addresses: dict[str, int] = {}
    functions: list[tuple[int, int, str]] = []
    symtab = elf.get_section_by_name(".symtab")
    dynsym = elf.get_section_by_name(".dynsym")
    for table in (symtab, dynsym):
        if table is None:
            continue
        for s in table.iter_symbols():
            kind = s["st_info"]["type"]
            if s.name and isinstance(s["st_shndx"], int) and kind == "STT_OBJECT":
                (objects if table is symtab else dynamic).setdefault(s.name, ElfSymbol(int(s["st_value"]), int(s["st_size"]), int(s["st_shndx"])))
            if table is symtab and s.name:
                addresses[s.name] = int(s["st_value"])
                if kind == "STT_FUNC" and s["st_size"] > 0:
                    functions.append((int(s["st_value"]), int(s["st_value"]) + int(s["st_size"]), s.name))
    return objects, dynamic, addresses, sorted(functions), symtab is not None


def read_elf(path: Path) -> ElfImage:
    """Read an ELF file's symbols, sections, segments and byte order.

    Parameters
    ----------
    path : Path
        The ELF file (a shared object or an executable).

    Returns
    -------
    ElfImage

    Raises
    ------
    ElfError
        The file does not exist or is not an ELF file pyelftools can read.
    """
    from elftools.common.exceptions import ELFError
    from elftools.elf.elffile import ELFFile

    path = Path(path)
    if not path.is_file():
        raise ElfError(f"{path} does not exist: build it ({REMAKE['host']} for the host module, "
                       f"{REMAKE['ppc']} for the PowerPC ELF)")
    raw = path.read_bytes()
    try:
        with path.open("rb") as f:
            elf = ELFFile(f)
            objects, dynamic, addresses, functions, has_symtab = _symbols(elf)
            sections, sizes = {}, {}
            for i, sec in enumerate(elf.iter_sections()):
                sizes[sec.name] = int(sec["sh_size"])
                if sec["sh_flags"] & SHF_ALLOC:  # loaded
                    sections[i] = (int(sec["sh_addr"]), None if sec["sh_type"] == "SHT_NOBITS" else sec.data())
            loads = [seg for seg in elf.iter_segments() if seg["p_type"] == "PT_LOAD"]
            segments = tuple((int(seg["p_vaddr"]), int(seg["p_memsz"]), seg.data()) for seg in loads)
            shared = elf["e_type"] == "ET_DYN"
            # the ELF header's link address: the load segment that maps file offset 0
            base = next((int(seg["p_vaddr"]) for seg in loads if seg["p_offset"] == 0), 0) if shared else 0
            return ElfImage(path, hashlib.sha256(raw).hexdigest(), elf.little_endian, shared, base,
                            str(elf["e_machine"]), objects, sections, has_symtab, addresses, tuple(functions), sizes,
                            segments, dynamic)
    except (ELFError, OSError, ValueError) as exc:
        raise ElfError(f"{path} is not an ELF file pyelftools can read: {exc}") from None
