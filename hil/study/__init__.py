"""The software study (paper §IV-A): the float controllers over the scenario catalog in the one loop
(:func:`simulate`), the study's set of laws (:func:`study_controllers`); its report and figures
(:mod:`hil.study.report`, :mod:`hil.study.figures`, matplotlib: imported by name, not here), the SIL
run's report (:mod:`hil.study.sil_report`), the benchmarks (:mod:`hil.study.bench`) and the record
fingerprints over every transport (:mod:`hil.study.fingerprint`)."""

from hil.study.runs import make_controller, simulate, study_controllers, tuned_pids

__all__ = ["make_controller", "simulate", "study_controllers", "tuned_pids"]
