"""The generator-set type test (ISO 8528-5 classes G1, G2, G3 and IACS UR M3): class limits and the
bmep load-step sequence as data (:mod:`~hil.typetest.limits`), criteria on a trace
(:mod:`~hil.typetest.criteria`), the event and its scenario (:mod:`~hil.typetest.events`), the runs
(:mod:`~hil.typetest.runner`; the overspeed cut forced: :mod:`~hil.typetest.overspeed`) and the report
(:mod:`~hil.typetest.report`)."""

from hil.typetest.events import Event, ForcedOverspeed, event_scenario, forced_overspeed_scenario
from hil.typetest.limits import TypeTestError, bmep_bar, load_classes, load_sequences, sequence_for
from hil.typetest.overspeed import CutResult, run_forced_overspeed
from hil.typetest.runner import judge, run_event, run_typetest
from hil.typetest.report import TYPETEST_FILES, write_report

__all__ = ["Event", "event_scenario", "ForcedOverspeed", "forced_overspeed_scenario", "TypeTestError", "bmep_bar",
           "load_classes", "load_sequences", "sequence_for", "CutResult", "judge", "run_event", "run_forced_overspeed",
           "run_typetest", "TYPETEST_FILES", "write_report"]
