"""The fronts' points and files: each family's own non-dominated points flagged, the packaged design
marked, the sweep's designs differing only in the swept weight."""

import csv

from controllers.design_file import load_design

from hil.tuning.fronts import FrontPoint, gamma_designs, steady_gamma_designs, write


def test_each_familys_front_is_its_own_and_the_files_are_written(tmp_path):
    pts = [FrontPoint("A", "a1", {"steady": (10.0, 1.0)}, True), FrontPoint("A", "a2", {"steady": (12.0, 2.0)}, False),
           FrontPoint("B", "b1", {"steady": (11.0, 0.5)}, False)]
    paths = write(tmp_path, pts)
    assert [p.name for p in paths] == ["fronts.md", "fronts.csv", "fronts.png"] and all(p.stat().st_size for p in paths)
    rows = {r["design"]: r for r in csv.DictReader(paths[1].open())}
    # a2 is dominated by a1 within A; B's only point is on B's front although a1 has a lower IAE
    assert rows["a1"]["on_front"] == "True" and rows["a2"]["on_front"] == "False" and rows["b1"]["on_front"] == "True"
    assert "**a1**" in paths[0].read_text()


def test_the_sweeps_change_the_swept_weight_alone(pipeline):
    from hil.host.build import DESIGN

    d = load_design(DESIGN)
    pts = gamma_designs(d, (0.2, 3.0))
    assert [c for _, _, c in pts].count(True) == 1
    for label, x, chosen in pts:
        a, b = x.params.to_dict(), d.params.to_dict()
        assert a.pop("mpc")["gamma_u"] == float(label.split("=")[1].split()[0])
        b.pop("mpc")
        assert a == b
    s = steady_gamma_designs(d, (3.0,))
    assert s[0][1].params.to_dict()["mpc_options"]["gamma_u_steady"] == 3.0
