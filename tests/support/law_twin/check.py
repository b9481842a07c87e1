"""Run inside a copy of the tree that has the test law PID-TWIN (tests/test_new_law.py): what followed
from its registry entry, printed as one JSON object."""

from __future__ import annotations

import json
import sys

import numpy as np


def main() -> int:
    from controllers import registry
    from controllers.design_file import load_design
    from hil.budget.report import COMPARED
    from hil.campaign.spec import spec_from_dict
    from hil.cli.parser import build_parser
    from hil.host.build import DESIGN, load
    from hil.loop.transport import LoopRequest, TransportError, governors
    from hil.sil.switch import close_loop
    from hil.study.runs import study_controllers
    from plant.scenarios import scenario

    import candb

    out: dict = {}
    design = load_design(DESIGN)
    out["registry"] = [c.name for c in registry.CONTROLLERS]
    out["transports"] = {t: list(governors(t)) for t in ("float", "direct", "sil")}
    out["study"] = list(study_controllers(design))
    out["budget"] = list(COMPARED)
    lib = load("release").lib
    out["firmware"] = {"code": int(lib.DG_GOV_PID_TWIN), "n_laws": int(lib.DG_GOV_N_LAWS)}
    out["dbc_choices"] = sorted(str(v) for v in candb.load_database().get_message_by_name("SpeedReference")
                                .get_signal_by_name("Governor").choices.values())
    args = build_parser().parse_args(["typetest", "--governor", "PID-TWIN"])
    out["cli_typetest"] = args.governor
    spec = spec_from_dict({"campaign": {"name": "twin", "runs": 1, "seed": 1, "governors": ["PID-TWIN", "PID"],
                                        "transport": "direct"},
                           "scenario": {"name": "load_step"}})
    out["campaign_governors"] = list(spec.governors)
    try:
        LoopRequest("sil", "PID-TWIN", scenario("load_step"), 0)
        out["sil_refusal"] = None
    except TransportError as exc:
        out["sil_refusal"] = str(exc)
    sc = scenario("load_step")
    same = {}
    for transport in ("float", "direct"):
        runs = {g: close_loop(LoopRequest(transport, g, sc, 0, design=design if transport == "float" else None)).run
                for g in ("PID", "PID-TWIN")}
        a, b = runs["PID"], runs["PID-TWIN"]
        same[transport] = {"columns": sorted(a.columns) == sorted(b.columns),
                           # every column but the host's wall-clock time of each decision (compute_s)
                           "equal": all(np.array_equal(a.columns[k], b.columns[k], equal_nan=True)
                                        for k in a.columns if k != "compute_s"),
                           "rows": int(len(next(iter(a.columns.values())))),
                           "verdict": b.verdict.outcome if b.verdict is not None else None}
    out["same_as_pid"] = same
    json.dump(out, sys.stdout)
    return 0


if __name__ == "__main__":
    sys.exit(main())
