"""The one ELF reader (codegen/elf.py), against pyelftools read directly here, and its readers
(the A2L, the budget's section sizes, XCP's symbols) taking what it read."""

import shutil
from pathlib import Path

import pytest

pytest.importorskip("elftools")

from codegen.elf import ElfError, read_elf  # noqa: E402


@pytest.fixture(scope="module")
def elves(pipeline):
    from hil.host.build import load

    out = {"host": Path(load().__file__)}
    if shutil.which("powerpc-linux-gnu-gcc") is not None:
        from hil.budget import build_elf

        out["ppc"] = build_elf()
    return out


def _direct(path: Path) -> dict:
    from elftools.elf.elffile import ELFFile

    with open(path, "rb") as f:
        e = ELFFile(f)
        symtab = e.get_section_by_name(".symtab")
        syms = list(symtab.iter_symbols())
        objects: dict = {}
        for s in syms:  # the first of a name (static locals of several units share one)
            if s.name and s["st_info"]["type"] == "STT_OBJECT" and isinstance(s["st_shndx"], int):
                objects.setdefault(s.name, (s["st_value"], s["st_size"]))
        return {
            "objects": objects,
            "functions": sorted((s["st_value"], s["st_value"] + s["st_size"], s.name) for s in syms
                                if s["st_info"]["type"] == "STT_FUNC" and s["st_size"] > 0),
            "sizes": {s.name: s["sh_size"] for s in e.iter_sections()},
            "loads": [(g["p_vaddr"], g["p_memsz"], len(g.data())) for g in e.iter_segments() if g["p_type"] == "PT_LOAD"],
            "little": e.little_endian, "shared": e["e_type"] == "ET_DYN",
        }


@pytest.mark.parametrize("kind", ["host", "ppc"])
def test_it_reads_what_pyelftools_reads(elves, kind):
    if kind not in elves:
        pytest.skip("powerpc-linux-gnu-gcc not installed")
    img, want = read_elf(elves[kind]), _direct(elves[kind])
    for name, (value, size) in want["objects"].items():
        assert (img.symbols[name].value, img.symbols[name].size) == (value, size), name
    assert list(img.functions) == want["functions"] and len(img.functions) > 20
    assert img.section_sizes == want["sizes"]
    assert [(a, m, len(d)) for a, m, d in img.segments] == want["loads"]
    assert (img.little_endian, img.shared, img.kind) == (want["little"], want["shared"], kind)
    assert img.xcp_address("dg_cal") == img.symbols["dg_cal"].value - img.base
    assert img.read("dg_cal_ref", 0, 4) is not None  # the reference page (flash) has its bytes in the file


def test_the_budget_and_xcp_read_through_it(elves):
    if "ppc" not in elves:
        pytest.skip("powerpc-linux-gnu-gcc not installed")
    from hil.budget.elf import SECTIONS, section_sizes
    from hil.xcp.names import elf_symbols

    img = read_elf(elves["ppc"])
    assert section_sizes(elves["ppc"]) == {k: v for k, v in img.section_sizes.items() if k in SECTIONS}
    assert elf_symbols(elves["ppc"], ["dg_cal", "dg_meas"]) == \
        {n: (img.symbols[n].value, img.symbols[n].size) for n in ("dg_cal", "dg_meas")}


def test_a_missing_or_foreign_file_is_one_line_naming_it(tmp_path):
    with pytest.raises(ElfError, match=r"does not exist: build it \(`make build`"):
        read_elf(tmp_path / "none.so")
    bad = tmp_path / "bad.so"
    bad.write_bytes(b"not an elf at all" * 10)
    with pytest.raises(ElfError, match="bad.so is not an ELF file pyelftools can read"):
        read_elf(bad)
    from codegen.a2l import A2lError
    from codegen.a2l import read_elf as a2l_read_elf

    with pytest.raises(A2lError, match="is not an ELF file"):
        a2l_read_elf(bad)
