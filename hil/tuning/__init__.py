"""Tuning over closed loops: the PID baselines (:mod:`hil.tuning.tune`, ``dieselgov tune``) and DOLMMPC
(:mod:`hil.tuning.tune_mpc`, ``dieselgov tune --mpc``); above the study and the type test, whose runs
and criteria the objectives use."""
