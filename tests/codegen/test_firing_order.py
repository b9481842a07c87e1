"""The engine's firing order in the generated C: rendered from the design's engine facts
(plant/engine.toml geometry.firing_order, through identify), sized by the cylinder count, refused
by name when it is not a permutation of the cylinders."""

from __future__ import annotations

import dataclasses
import re

import pytest

from codegen.generate import generate
from controllers.config import DesignError
from controllers.design_file import design_from_json
from hil.host.build import DESIGN
from plant.params import load_engine_params


@pytest.fixture(scope="module")
def design():
    return design_from_json(DESIGN.read_text())


def _order(tables_c: str) -> list[int]:
    return [int(v) for v in re.search(r"\.firing_order = \{ ([^}]*) \}", tables_c).group(1).split(", ")]


def test_the_firing_order_is_the_engine_files_sized_by_the_cylinders(design):
    files = generate(design)
    geometry = load_engine_params().geometry
    assert _order(files["dg_tables.c"]) == list(geometry.firing_order) == list(design.engine["firing_order"])
    assert "uint8_t firing_order[DG_CYLINDERS];" in files["dg_tables.h"]
    assert not re.search(r"firing_order\[\d+\]", files["dg_tables.h"])  # no cylinder count written by hand
    assert f"#define DG_CYLINDERS {geometry.cylinders}U" in files["dg_formats.h"]


def test_another_firing_order_is_rendered_and_a_wrong_one_refused(design):
    other = dataclasses.replace(design, engine={**design.engine, "firing_order": [1, 4, 2, 6, 3, 5]})
    assert _order(generate(other)["dg_tables.c"]) == [1, 4, 2, 6, 3, 5]
    for wrong in ([1, 5, 3, 6, 2, 2], [1, 5, 3, 6, 2], [0, 1, 2, 3, 4, 5]):
        bad = dataclasses.replace(design, engine={**design.engine, "firing_order": wrong})
        with pytest.raises(DesignError, match=r"engine\.firing_order = .* must be a permutation of 1\.\.6"):
            generate(bad)


def test_the_built_firmware_fires_in_the_engines_order():
    from hil.host.build import load

    lib = load("release").lib
    geometry = load_engine_params().geometry
    assert list(lib.dg_cal.firing_order) == list(geometry.firing_order)
    assert lib.DG_CYLINDERS == geometry.cylinders


def test_the_calibration_page_describes_as_many_cylinders_as_the_struct_holds(design):
    """The A2L's cal.firing_order (codegen/calpage.py) spans the struct's DG_CYLINDERS bytes."""
    from codegen.generate import build_context

    ctx = build_context(design)
    (obj,) = [o for o in ctx["calibration"]["objects"] if o["name"] == "cal.firing_order"]
    assert obj["count"] == ctx["timing"]["cylinders"] == len(ctx["cal"]["firing_order"])
