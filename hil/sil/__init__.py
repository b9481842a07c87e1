"""The software-in-the-loop bench over CAN: the nodes (:mod:`hil.sil.nodes`), the bus as a
governor of the one loop (:mod:`hil.sil.transport`), the runners (:mod:`hil.sil.run`), the
effects and faults (:mod:`hil.sil.effects`) and the fault matrix (:mod:`hil.sil.matrix`)."""

from hil.sil.effects import BenchConfigError, Effects, Faults, SilError
from hil.sil.nodes import EcuNode, PlantNode, open_bus
from hil.sil.run import (LOCKSTEP, SIL_FILES, SilResult, run_direct, run_plant, run_sil, serve_ecu, write_trace_csv,
                         write_trace_mf4)
from hil.sil.switch import LoopOutcome, close_loop

__all__ = ["BenchConfigError", "Effects", "Faults", "SilError", "EcuNode", "PlantNode", "open_bus", "LOCKSTEP",
           "SIL_FILES", "SilResult", "run_direct", "run_plant", "run_sil", "serve_ecu", "write_trace_csv",
           "write_trace_mf4", "LoopOutcome", "close_loop"]
