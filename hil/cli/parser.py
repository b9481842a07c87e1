"""The command line's parser: every verb, its options and their checks (:mod:`hil.cli.argtypes`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from controllers.design_file import GAINS_PATH
from hil.cli import argtypes as t
from hil.tuning.tune import DEFAULT_SCENARIOS as DEFAULT_TUNING
from controllers.registry import ALL_NAMES, CONTROLLER_NAMES, ECU_GOVERNORS
from hil.loop.transport import TRANSPORTS
from plant.scenarios import ALL_SCENARIO_NAMES, SCENARIO_NAMES

__all__ = ["EPILOG", "build_parser"]


EPILOG = """examples:
  dieselgov demo                      figures of the engine model into build/report/
  dieselgov identify                  identify the models, write the design file build/design/design.json
  dieselgov tune                      tune the PID and the gain-scheduled PID, write build/design/tuned.json
  dieselgov tune --mpc                tune DOLMMPC into the same file; the trade-off in build/tune/pareto.png
  dieselgov tune --family PID-GS      CMA-ES with restarts over the whole schedule; convergence in build/tune/
  dieselgov report                    the software study: metrics table and Figs. 7-11 into build/report/
  dieselgov generate                  fixed-point ECU tables and calibration (C) into build/generated/
  dieselgov a2l --elf ppc             the PowerPC ECU's A2L (XCP on CAN), checked by re-import, build/a2l/
  dieselgov sil                       the firmware governs the engine over a python-can bus (build/sil/)
  dieselgov sil --loss 0.02 --jitter-ms 1    ... with faults and semi-physical effects
  dieselgov ecu --interface socketcan --channel vcan0    the firmware as a node on vcan0, and in
  dieselgov plant --interface socketcan --channel vcan0  another shell the engine (candump vcan0 watches)
  dieselgov bench                     speed of the engine model (simulated s per wall s)
  dieselgov params --file my.toml     check a parameter file and print the engine it describes
  dieselgov scenarios                 the operating conditions of the study
  dieselgov campaign campaigns/sea_and_engine.toml   DOLMMPC vs PID-GS over engine and sea spreads (Dask)
  dieselgov replay 00017-DOLMMPC --campaign build/campaign/sea_and_engine   one campaign run again, traced
"""


def _int_list(text: str) -> tuple[int, ...]:
    """An argparse type: comma-separated whole numbers (``10,15,20``)."""
    try:
        out = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        out = ()
    if not out:
        raise argparse.ArgumentTypeError(f"{text!r}: comma-separated whole numbers, e.g. 10,15,20")
    return out


class _Parser(argparse.ArgumentParser):
    """argparse with its error on one line (no usage block above it), exit code 2."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")


def _fault_runs(text: str) -> tuple[str, ...]:
    """The budget's fault runs: matrix cases and 'random teeth', comma-separated, or none."""
    from hil.sil.matrix import CASE_NAMES

    if text.strip().lower() == "none":
        return ()
    picked = tuple(x.strip() for x in text.split(",") if x.strip())
    bad = [x for x in picked if x not in CASE_NAMES and x != "random teeth"]
    if bad or not picked:
        raise argparse.ArgumentTypeError(f"unknown or empty fault runs {bad or '(none)'}; choose from: "
                                         f"{', '.join(CASE_NAMES)}, random teeth, or none")
    return picked


def _choices(what: str, kind: str):
    """An argparse type: a comma-separated subset of the fault matrix's cases, the scenario catalog
    or the firmware governors."""
    def parse(text: str) -> tuple[str, ...]:
        from hil.sil.matrix import CASE_NAMES, FIRMWARE_GOVERNORS

        allowed = {"faults": CASE_NAMES, "scenarios": ALL_SCENARIO_NAMES, "governors": FIRMWARE_GOVERNORS,
                   "tuning": ALL_SCENARIO_NAMES + ("typetest_rejection",)}[kind]
        picked = tuple(x.strip() for x in text.split(",") if x.strip())
        bad = [x for x in picked if x not in allowed]
        if bad or not picked:
            raise argparse.ArgumentTypeError(f"unknown or empty {what} {bad or '(none)'}; choose from: "
                                             f"{', '.join(allowed)}")
        return picked
    return parse


def _engine_file(sp: argparse.ArgumentParser) -> None:
    """``--params`` (alias ``--file``): the engine parameter file."""
    sp.add_argument("--params", "--file", dest="params", type=Path, default=None, metavar="TOML",
                    help="engine parameter file (default: the packaged plant/engine.toml)")


def _seed(sp: argparse.ArgumentParser, what: str = "of noise and combustion variation") -> None:
    """``--seed``, described as the seed ``what``."""
    sp.add_argument("--seed", type=t.seed, default=0, help=f"seed {what}, 0 .. 2^32-1 (default 0)")


def _out(sp: argparse.ArgumentParser, default: str, what: str = "output folder") -> None:
    """``--out``: an output folder, ``default`` unless given."""
    sp.add_argument("--out", type=t.output_folder, default=Path(default), help=f"{what} (default {default})")


def _add_demo(sub) -> None:
    """``dieselgov demo``: engine-model figures."""
    d = sub.add_parser("demo", help="write the engine-model figures (paper Figs. 3 and 4) as PNG")
    _out(d, "build/report")
    _seed(d)
    _engine_file(d)


def _add_bench(sub) -> None:
    """``dieselgov bench``: the engine model's speed."""
    b = sub.add_parser("bench", help="print the speed of the engine model")
    b.add_argument("--seconds", type=t.positive_float, default=20.0, help="simulated seconds per run (default 20)")
    b.add_argument("--resolution", type=t.positive_float, default=1.0,
                   help="crank-angle resolution in degrees, dividing 120 (default 1)")
    b.add_argument("--repeats", type=t.positive_int, default=5,
                   help="timed runs; median and best are reported (default 5)")
    b.add_argument("--design", type=t.design_path, default=Path("build/design/design.json"),
                   help="design file for the controller figures (identified on the fly if missing)")
    _engine_file(b)


def _add_identify(sub) -> None:
    """``dieselgov identify``: identification to a design file."""
    i = sub.add_parser("identify", help="identify the control models and write the design file")
    i.add_argument("--design-params", type=Path, default=None, metavar="TOML",
                   help="controller design parameters (default: the packaged controllers/design.toml, the tuned "
                        "weights; controllers/design-paper.toml has the paper's)")
    i.add_argument("--gains", type=t.gains_file, default=GAINS_PATH, metavar="TOML|none",
                   help="tuned PID gains (PID-T, PID-GS) to attach to the design (default: the packaged "
                        "controllers/pid_gains.toml, written by `dieselgov tune --gains-out`); none: the SIMC PID only")
    i.add_argument("--out", type=t.output_file, default=Path("build/design/design.json"), help="design file to write")
    _seed(i, "of the identification runs")
    _engine_file(i)


def _add_xcp(sub) -> None:
    """``dieselgov xcp``: pyxcp as the XCP master of a SIL run."""
    xc = sub.add_parser("xcp", help="pyxcp as the XCP master of the firmware during a SIL run: read and write calibration "
                                     "values by their A2L names, record DAQ at the control step (MDF4, CSV)")
    xc.add_argument("--list", action="store_true", help="list the calibration values and measurements, with ranges")
    xc.add_argument("--get", action="append", default=[], metavar="NAME@T",
                    help="read NAME at T s simulated (repeatable), e.g. cal.pid_kp@1.0")
    xc.add_argument("--set", action="append", default=[], metavar="NAME=V@T",
                    help="write NAME (physical units; V,V.. for an array) at T s (repeatable), e.g. cal.pid_kp=0.8@1.0")
    xc.add_argument("--daq", default="", metavar="NAME,..",
                    help="measurements to record at every control step (DAQ, event channel 0), e.g. meas.x,meas.u")
    xc.add_argument("--a2l", type=t.a2l_file, default=None, metavar="FILE",
                    help="an A2L giving the names, read only (default build/a2l/dg_ecu_host.a2l, written when missing "
                         "or stale)")
    xc.add_argument("--scenario", default="load_step", help="the SIL run's scenario (default load_step)")
    xc.add_argument("--governor", choices=ECU_GOVERNORS, default="DOLMMPC")
    xc.add_argument("--out", type=t.output_folder, default=Path("build/xcp"),
                    help="where the DAQ record goes (default build/xcp)")
    _seed(xc)


def _add_tune(sub) -> None:
    """``dieselgov tune``: PID, PID-GS (or DOLMMPC) tuning."""
    tu = sub.add_parser("tune", help="tune the PID (PID-T) and the gain-scheduled PID (PID-GS) over closed loops; "
                                     "write a new design file with their gains")
    tu.add_argument("--design", type=t.design_file, default=Path("build/design/design.json"),
                    help="design file to start from, made with `dieselgov identify` (read only)")
    tu.add_argument("--out", type=t.output_file, default=Path("build/design/tuned.json"),
                    help="the tuned design file to write (default build/design/tuned.json)")
    tu.add_argument("--gains-out", type=t.output_file, default=None, metavar="TOML",
                    help="also write the tuned PIDs' gains as a tuned-gains file (what `dieselgov identify --gains` "
                         "attaches; the packaged one is controllers/pid_gains.toml)")
    tu.add_argument("--scenarios", type=_choices("scenario", "tuning"), default=None,
                    help="the tuning set, comma-separated: catalog scenarios and typetest_rejection, the type test's "
                         "rejection of rated load (default " + ",".join(DEFAULT_TUNING) + ")")
    tu.add_argument("--fuel-weight", type=t.non_negative_float, default=None,
                    help="w of the objective sum(IAE + w * fuel activity), r/min s per mg/firing (default 20)")
    tu.add_argument("--max-evals", type=t.positive_int, default=120,
                    help="closed-loop evaluations of the tuning set for PID-T (default 120)")
    tu.add_argument("--schedule-evals", type=t.positive_int, default=60,
                    help="evaluations of the local set per reference speed for PID-GS (default 60)")
    tu.add_argument("--derivative", action="store_true", help="tune Td too (default: PI, Td = 0)")
    tu.add_argument("--mpc", action="store_true",
                    help="tune DOLMMPC instead (gamma_u, the linear observer's k_h and c, optionally p) on the same "
                         "objective; adopted only where J improves; the PID gains of an existing --out are kept")
    tu.add_argument("--budget", type=t.positive_int, default=None,
                    help="with --mpc: closed-loop evaluations of the tuning set (default 60); with --family: the "
                         "CMA-ES evaluations of the tuning set over all restarts (default 120)")
    tu.add_argument("--family", choices=("PID-GS", "PID-W", "DOLMMPC-P"), default=None,
                    help="tune this family globally instead: CMA-ES with restarts, then Powell, on the tuning set "
                         "(scenarios x seeds x engines, hil/tuning/sets.py), every restart scored on the evaluation "
                         "set too; the convergence table into --plots; --gains-out written only when the result "
                         "beats the design's own gains on the evaluation set; --seed is the search's (the sets' seeds are "
                         "fixed); DOLMMPC-P (the predictive governor: its weights, blend, wave estimator and observer "
                         "k_h) from --design build/design/predictive.json, its result the --out design")
    tu.add_argument("--restarts", type=t.positive_int, default=3,
                    help="with --family: CMA-ES restarts (the first from the design's gains, the others from "
                         "seeded random points; default 3)")
    tu.add_argument("--refine-evals", type=t.non_negative_int, default=30,
                    help="with --family: Powell's evaluations from the best restart (default 30; 0: none)")
    tu.add_argument("--jobs", type=t.positive_int, default=2,
                    help="with --family: worker processes for the closed loops (default 2; the figures do not "
                         "depend on it)")
    tu.add_argument("--horizons", type=_int_list, default=None,
                    help="with --mpc: prediction horizons p to search, comma-separated (default: the design's p)")
    tu.add_argument("--variants", type=Path, default=None, metavar="TOML",
                    help="with --mpc: plant variants, [[variant]] tables of a name and engine-file overrides; "
                         "J is the mean over them (default: the engine file alone)")
    tu.add_argument("--plots", type=t.output_folder, default=Path("build/tune"),
                    help="with --mpc: folder for pareto.png and pareto.csv; with --family: for its convergence table "
                         "(default build/tune)")
    _seed(tu, "of the plant noise in the tuning runs")
    _engine_file(tu)


def _add_generate(sub) -> None:
    """``dieselgov generate``: the fixed-point C from a design."""
    g = sub.add_parser("generate", help="generate the fixed-point ECU tables and calibration (C) from the design")
    g.add_argument("--design", type=t.design_file, default=Path("build/design/design.json"),
                   help="design file, made with `dieselgov identify` (default build/design/design.json)")
    _out(g, "build/generated", "output folder, the only place written (the host and PowerPC builds read build/generated)")
    _engine_file(g)


def _add_a2l(sub) -> None:
    """``dieselgov a2l``: the A2L of a build."""
    a2 = sub.add_parser("a2l", help="the ECU's A2L (ASAM MCD-2 MC 1.7, XCP on CAN) for a build, from the generated "
                                    "calibration and the build's symbols; written once pya2ldb re-imports it cleanly")
    a2.add_argument("--elf", default="host", metavar="host|ppc|PATH",
                    help="the build it describes: host (the cffi module of `make build`, default), ppc (the PowerPC "
                         "ELF, build/ppc/dg_ecu.elf) or an ELF file's path")
    a2.add_argument("--out", type=t.output_file, default=None,
                    help="A2L file to write (default build/a2l/dg_ecu_host.a2l, build/a2l/dg_ecu_ppc.a2l, or "
                         "build/a2l/<ELF name>.a2l)")
    a2.add_argument("--generated", type=Path, default=Path("build/generated"),
                    help="generated folder whose render context (dg_context.json) the build was compiled from "
                         "(default build/generated)")


def _add_report(sub) -> None:
    """``dieselgov report``: the software study."""
    r = sub.add_parser("report", help="run the software study and write its metrics and figures")
    r.add_argument("--design", type=t.design_path, default=Path("build/design/design.json"),
                   help="design file (made with `dieselgov identify` if missing; default build/design/design.json)")
    _out(r, "build/report")
    _seed(r, "of the plant noise")
    r.add_argument("--controllers", default=None,
                   help=f"comma-separated subset of {','.join(ALL_NAMES)} (default {','.join(CONTROLLER_NAMES)}, and "
                        "PID-T and PID-GS when the design has them: by default `dieselgov identify` attaches the packaged "
                        "tuned gains)")
    r.add_argument("--scenarios", default=",".join(SCENARIO_NAMES),
                   help="comma-separated scenarios of the catalog (default the six propulsion ones; `dieselgov scenarios` "
                        "lists all)")
    _engine_file(r)


def _add_sil(sub) -> None:
    """``dieselgov sil``: software in the loop over CAN."""
    s = sub.add_parser("sil", help="software in the loop over CAN: the firmware governs the engine model")
    s.add_argument("--interface", default="dieselgov-lockstep",
                   help="python-can interface: dieselgov-lockstep (default: both nodes in this process, each frame "
                        "taken inside send), virtual (python-can's, behind a Notifier), socketcan for vcan0")
    s.add_argument("--channel", default=None, help="bus channel (default: a private virtual channel, or vcan0)")
    s.add_argument("--controllers", default=",".join(ECU_GOVERNORS),
                   help=f"firmware governors to run (default every law the ECU runs: {','.join(ECU_GOVERNORS)}; "
                        "the SIMC PID is labelled the textbook reference beside the tuned ones)")
    s.add_argument("--scenarios", default=",".join(SCENARIO_NAMES), help="comma-separated scenarios of the catalog (default the six propulsion ones; `dieselgov scenarios` lists all)")
    _out(s, "build/sil")
    _seed(s)
    s.add_argument("--log", choices=("blf", "asc", "none"), default="blf",
                   help="frame log format (default blf); an ASAM MDF4 bus log (.mf4) is written beside it (none: no log)")
    s.add_argument("--latency-ms", type=t.non_negative_float, default=0.0, help="transport latency of ECU frames")
    s.add_argument("--jitter-ms", type=t.non_negative_float, default=0.0, help="1-sigma jitter of ECU frames")
    s.add_argument("--timer-us", type=t.positive_int, default=1, help="edge timer resolution in us (default 1)")
    s.add_argument("--loss", type=t.probability, default=0.0, help="frame loss probability in [0, 1) (e.g. 0.02)")
    s.add_argument("--corrupt", type=t.probability, default=0.0, help="probability of a corrupted frame, in [0, 1)")
    s.add_argument("--command-delay-ms", type=t.non_negative_float, default=0.0,
                   help="extra delay of every injector command")
    s.add_argument("--missing-tooth-every", type=t.non_negative_int, default=0, help="drop every Nth tooth edge (0: none)")
    s.add_argument("--extra-tooth-every", type=t.non_negative_int, default=0,
                   help="add a spurious edge every N teeth (0: none)")
    s.add_argument("--cam-loss", action="store_true", help="never send the cam edge")
    s.add_argument("--silence", action=t.TimeSpan, default=None,
                   help="bus silence from START_S to END_S (0 <= START_S < END_S)")
    s.add_argument("--cam-fails-at", type=t.non_negative_float, default=None, metavar="S",
                   help="the cam sensor dies at S seconds (mid-run cam loss)")
    s.add_argument("--reference-loss", action=t.TimeSpan, default=None,
                   help="every SpeedReference frame lost from START_S to END_S (the telegraph link down)")
    s.add_argument("--expect", type=t.expectation, default=None, metavar="OUTCOME[:CAUSES]",
                   help="documented outcome of the runs, e.g. 'lost:never fuelled' (default: governed; with faults, at worst degraded)")
    s.add_argument("--generated", type=Path, default=None, metavar="DIR",
                   help="run the firmware of another design: a folder `dieselgov generate --design DESIGN --out DIR` "
                        "made from --design (e.g. the predictive governor DOLMMPC-P's, build/design/predictive.json: "
                        "its DOLMMPC is DOLMMPC-P); its host build goes into DIR-ecu/ (default: the design in force)")
    s.add_argument("--design", type=Path, default=None, help="with --generated: the design file DIR was generated from")


def _add_plant(sub) -> None:
    """``dieselgov plant``: the engine model as a CAN node."""
    pl = sub.add_parser("plant", help="run the engine model as a CAN node alone, against `dieselgov ecu` or a real ECU")
    pl.add_argument("--interface", default="socketcan")
    pl.add_argument("--channel", default="vcan0")
    pl.add_argument("--scenario", default="start", choices=ALL_SCENARIO_NAMES)
    pl.add_argument("--governor", choices=ECU_GOVERNORS, default="DOLMMPC", help="asked for in SpeedReference")
    _seed(pl)
    pl.add_argument("--wait-ms", type=t.positive_float, default=200.0,
                    help="how long to wait for the ECU's answer per firing")
    _out(pl, "build/sil", "where the log and the trace go")
    pl.add_argument("--expect", type=t.expectation, default=None, metavar="OUTCOME[:CAUSES]",
                    help="documented outcome of the run, e.g. 'lost:never fuelled' (default: governed)")


def _add_budget(sub) -> None:
    """``dieselgov budget``: the PowerPC cycle budget."""
    bu = sub.add_parser("budget", help="cycles per control interval of the firmware, cross-compiled for PowerPC and emulated")
    bu.add_argument("--scenarios", default=",".join(SCENARIO_NAMES), help="comma-separated scenarios of the catalog (default the six propulsion ones; `dieselgov scenarios` lists all)")
    bu.add_argument("--controller", choices=ECU_GOVERNORS, default="DOLMMPC")
    bu.add_argument("--share", type=t.share, default=0.10,
                    help="the speed governor's share of each interval, in (0, 1] (default 0.10)")
    bu.add_argument("--goal-cycles", type=t.positive_float, default=2000.0,
                    help="cycle goal per 120 deg window of all CPU work with the memory system (default 2000)")
    bu.add_argument("--enforce", action=argparse.BooleanOptionalAction, default=True,
                    help="exit 1 when a window exceeds --goal-cycles, as when the share is exceeded (default); "
                         "--no-enforce reports the goal without failing on it")
    bu.add_argument("--warm", action="store_true",
                    help="keep the instruction cache and flash buffers between interrupts (default: cold at every "
                         "control-point interrupt, other ECU software ran between steps)")
    bu.add_argument("--faults", type=_fault_runs, default=None, metavar="CASE,..|none",
                    help="fault runs replayed on load_step beside the scenarios: cases of `dieselgov faults` and "
                         "'random teeth' (default: the lost and extra teeth, tooth noise, resync, cam loss, lost "
                         "frames and random tooth patterns); none: no fault run")
    bu.add_argument("--timing", type=Path, default=None,
                    help="cycle table to cost the instructions with (default hil/e200z4_timing.toml; same keys)")
    _out(bu, "build/budget", "where the report goes")
    bu.add_argument("--design", type=t.design_path, default=Path("build/design/design.json"),
                    help="design file the firmware was generated from (for the host float times)")
    bu.add_argument("--generated", type=Path, default=None, metavar="DIR",
                    help="the firmware of another design: a folder `dieselgov generate --design DESIGN --out DIR` "
                         "made from --design (e.g. DOLMMPC-P's, build/design/predictive.json); its ELF and host "
                         "build go into DIR-ppc/ and DIR-ecu/ (default: build/generated, the design in force)")


def _add_ecu(sub) -> None:
    """``dieselgov ecu``: the firmware as a CAN node."""
    e = sub.add_parser("ecu", help="run the firmware as a CAN node alone (the two-process bench on vcan0)")
    e.add_argument("--interface", default="socketcan")
    e.add_argument("--channel", default="vcan0")
    e.add_argument("--governor", choices=ECU_GOVERNORS, default="DOLMMPC")
    e.add_argument("--seconds", type=t.positive_float, default=None, help="stop after this long (default: until Ctrl-C)")


def _add_params(sub) -> None:
    """``dieselgov params``: a parameter file's check."""
    pa = sub.add_parser("params", help="validate a parameter file and summarise the engine")
    _engine_file(pa)


def _add_faults(sub) -> None:
    """``dieselgov faults``: the fault matrix."""
    fm = sub.add_parser("faults", help="the fault matrix: every fault on every scenario, every law the ECU runs over "
                                       "the SIL bus, each run checked (verdict, overspeed, status bits)")
    fm.add_argument("--cases", type=_choices("fault case", "faults"), default=None,
                    help="comma-separated subset of the cases (default all; `dieselgov faults --list` names them)")
    fm.add_argument("--scenarios", type=_choices("scenario", "scenarios"), default=None,
                    help="comma-separated subset of the catalog (default all)")
    fm.add_argument("--controllers", type=_choices("firmware governor", "governors"), default=None,
                    help=f"comma-separated subset of {','.join(ECU_GOVERNORS)} (default all)")
    fm.add_argument("--jobs", type=t.positive_int, default=None, help="worker processes (default: one per core)")
    fm.add_argument("--list", action="store_true", help="print the cases with their expectations and stop")
    fm.add_argument("--pairs", choices=("all", "ci"), default=None,
                    help="every two cases of different kinds at once (all: the matrix's cases, or the --cases given; "
                         "ci: one case per kind on start, load_step and steady); report in OUT/pairs.md")
    _out(fm, "build/faults")
    _seed(fm, "of the plant and the bench faults")


def _add_typetest(sub) -> None:
    """``dieselgov typetest``: the generator-set type test."""
    tt = sub.add_parser("typetest", help="the generator-set type test (ISO 8528-5 G1-G3, IACS UR M3): load steps for "
                                         "the engine's bmep, rejection of rated load, largest step per class")
    tt.add_argument("--governor", choices=ALL_NAMES, default="DOLMMPC",
                    help="governor (float: any controller, PID-T, PID-GS and PID-W where the design has their gains; "
                         "direct: the firmware's laws; sil: the ECU's, " + ", ".join(ECU_GOVERNORS) + ")")
    tt.add_argument("--transport", choices=TRANSPORTS, default="float",
                    help="float controller, firmware called directly, or firmware over the SIL bus (default float)")
    tt.add_argument("--class", dest="klass", default="G2", help="the class whose verdict sets the exit code (default G2)")
    tt.add_argument("--steps", default=None, metavar="FILE|PCT,PCT,..",
                    help="load-step sequence: a TOML file like hil/typetest/steps.toml, or steps in %% (e.g. 33,23,18,26)")
    tt.add_argument("--classes", type=Path, default=None, metavar="TOML",
                    help="class limits (default the packaged hil/typetest/classes.toml)")
    tt.add_argument("--max-runs", type=t.positive_int, default=7, help="closed loops per class for the bisection (default 7)")
    tt.add_argument("--design", type=t.design_path, default=Path("build/design/design.json"),
                    help="design file for the float transport (default build/design/design.json)")
    _out(tt, "build/typetest")
    _seed(tt)
    _engine_file(tt)


def _add_wcet(sub) -> None:
    """``dieselgov wcet``: the static bound of each interrupt handler beside a replay's measured worst."""
    w = sub.add_parser("wcet", help="static worst-case bound of each interrupt handler of the PowerPC ELF, beside "
                                    "a short replay's measured worst (fails when a measure exceeds its bound)")
    w.add_argument("--controller", choices=ECU_GOVERNORS, default="DOLMMPC", help="the law the replay runs")
    w.add_argument("--scenario", default="steady", choices=ALL_SCENARIO_NAMES, help="the replayed scenario")
    w.add_argument("--duration-s", type=t.positive_float, default=None,
                   help="seconds of the scenario replayed, for the scenarios that take a duration (default: 2 for "
                        "steady, the scenario's own otherwise; the replay runs in unicorn)")
    w.add_argument("--all-laws", action="store_true",
                   help="bound the law dispatch over every law of dg_laws (default: the law the replay runs)")
    w.add_argument("--fault", default=None, metavar="CASE",
                   help="replay the scenario with a fault of `dieselgov faults` (or 'random teeth') instead")
    w.add_argument("--xcp-tool", action="store_true",
                   help="bound with an XCP tool attached (default: without one, the calls and loops only a "
                        "session runs left out, checked on the replay; with one the slave's loops have no bound yet)")
    w.add_argument("--timing", type=Path, default=None,
                   help="cycle table and memory model (default hil/e200z4_timing.toml; same keys)")
    _out(w, "build/budget", "where wcet.md goes")


def _add_scenarios(sub) -> None:
    """``dieselgov scenarios``: the scenario catalog."""
    sub.add_parser("scenarios", help="list the scenario catalog")


# the verbs in the order `dieselgov --help` lists them; hil.cli.campaign adds campaign and replay after
VERBS = (_add_demo, _add_bench, _add_identify, _add_xcp, _add_tune, _add_generate, _add_a2l, _add_report, _add_sil,
         _add_plant, _add_budget, _add_wcet, _add_ecu, _add_params, _add_faults, _add_typetest, _add_scenarios)


def build_parser() -> argparse.ArgumentParser:
    """The ``dieselgov`` parser with one sub-command per verb.

    Returns
    -------
    argparse.ArgumentParser
        The parser; ``args.command`` names the verb parsed. Its errors are one line, exit code 2.
    """
    from hil.cli.campaign import add_parsers as campaign_parsers

    p = _Parser(
        prog="dieselgov",
        description="Toolchain and test bench for the model-predictive speed governor of a marine diesel.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = p.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for add in VERBS:
        add(sub)
    campaign_parsers(sub, t)
    return p
