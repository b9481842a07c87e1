"""The campaign's time breakdown puts every function's time in a part of the tree, a built-in's in
its callers' parts."""

import pstats

from hil.campaign.breakdown import OTHER, ROOT, _part, attribute


def test_parts_by_path_and_builtins_by_name():
    assert _part((str(ROOT / "plant/gaspath.py"), 1, "step")) == "engine model (Python, numpy)"
    assert _part(("~", 0, "<built-in method pk_gas_step>")) == "engine model: compiled kernel"
    assert _part(("~", 0, "<built-in method dg_ecu_teeth>")) == "firmware (C, through cffi)"
    assert _part(("~", 0, "<method 'reduce' of 'numpy.ufunc' objects>")) is None  # its callers'
    assert _part(("/usr/lib/python3.11/json/decoder.py", 1, "decode")) == OTHER


def test_a_builtins_time_goes_to_its_callers_in_proportion():
    plant = (str(ROOT / "plant/crank.py"), 1, "integrate")
    loop = (str(ROOT / "hil/loop/firing.py"), 1, "_loop_on_edges")
    numpy = ("~", 0, "<method 'reduce' of 'numpy.ufunc' objects>")

    class Fake(pstats.Stats):
        def __init__(self):  # stats as pstats keeps them: key -> (cc, nc, tt, ct, callers)
            self.stats = {plant: (1, 1, 1.0, 4.0, {}), loop: (1, 1, 2.0, 2.0, {}),
                          numpy: (4, 4, 4.0, 4.0, {plant: (3, 3, 3.0, 3.0), loop: (1, 1, 1.0, 1.0)})}

    parts = attribute(Fake())
    assert parts == {"engine model (Python, numpy)": 1.0 + 3.0, "closed loop (hil/loop, hil/sil)": 2.0 + 1.0}
