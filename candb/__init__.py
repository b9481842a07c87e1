"""The bench's CAN database, below both ``codegen`` and ``hil``: ``candb/engine.dbc`` through cantools.

* :mod:`candb.database` loads and checks the DBC once (:func:`load_database`) and answers the facts
  other stages need from it: :func:`frame_id`, :func:`signal_range`, :func:`clip_to_signal`,
  :func:`physical_to_raw`, :func:`choice_value`, :func:`cycle_times_s` (``GenMsgCycleTime``),
  :func:`raw_limits`, :func:`is_protected` and the E2E header's layout;
* :mod:`candb.scales`: a signal's scale as the firmware's shift (:func:`scale_frac`) or integer factor
  (:func:`units_per_raw`, :func:`raw_per_unit`), from which codegen renders the C's conversions;
* :mod:`candb.governor`: ``SpeedReference.Governor`` follows the controller registry's ``on_ecu`` laws
  (:func:`governor_choices`); ``python -m candb --write`` (run by ``make generate``) writes them into
  the shipped DBC and ``python -m candb --check`` says whether it is up to date.

It imports nothing from ``hil`` or ``codegen``; of the project only ``controllers.registry``.
"""

from candb.database import (COUNTER_MODULO, COUNTER_SIGNAL, CRC_SIGNAL, DBC_PATH, E2E_SIGNALS, FRAME_LENGTH, DbcError,
                            choice_value, clip_to_signal, cycle_times_s, frame_id, is_protected, load_database,
                            physical_to_raw, raw_limits, signal_range)
from candb.governor import (GOVERNOR_FRAME, GOVERNOR_SIGNAL, GovernorChoiceError, check_governor_signal,
                            governor_choices, governor_dbc_text, law_macro)
from candb.scales import ScaleError, raw_per_unit, scale_frac, units_per_raw

__all__ = [
    "COUNTER_MODULO",
    "COUNTER_SIGNAL",
    "CRC_SIGNAL",
    "DBC_PATH",
    "DbcError",
    "E2E_SIGNALS",
    "FRAME_LENGTH",
    "GOVERNOR_FRAME",
    "GOVERNOR_SIGNAL",
    "GovernorChoiceError",
    "ScaleError",
    "check_governor_signal",
    "choice_value",
    "clip_to_signal",
    "cycle_times_s",
    "frame_id",
    "governor_choices",
    "governor_dbc_text",
    "is_protected",
    "law_macro",
    "load_database",
    "physical_to_raw",
    "raw_limits",
    "raw_per_unit",
    "scale_frac",
    "signal_range",
    "units_per_raw",
]
