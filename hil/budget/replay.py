"""Replay: the inputs a SIL run gave the ECU node, recorded through the loop's ``ecu_input`` hook,
fed into the emulated firmware; the cycles of every 120 deg control interval added up.

Per interval: the cycles of every handler call (teeth, cam, boost, reference, background check) and
of the governor task in that interval, against 150 MHz x h(k) and the speed governor's share of it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from controllers.registry import firmware_code

from hil.budget.elf import CLOCK_HZ, build_elf
from hil.budget.emulator import Emulator


@dataclass
class IntervalBudget:
    """The cycles of one replay per 120 deg control interval (:func:`measure`).

    Parameters
    ----------
    scenario : str
        The scenario's name.
    cycles : ndarray
        Cycles per control interval: every handler call in it.
    h_s : ndarray
        The interval's time, s.
    instructions : int
        Instructions executed over the replay.
    by_category : dict of str to int
        Instructions by timing class.
    tooth_cycles : ndarray, optional
        The tooth handler calls alone (the governor task included), per interval.
    stepped : ndarray of bool, optional
        The interval ended with a governor step (else: 120 deg of teeth without one).
    """

    scenario: str
    cycles: np.ndarray  # per control interval: every handler call in it
    h_s: np.ndarray
    instructions: int
    by_category: dict[str, int] = field(default_factory=dict)
    tooth_cycles: np.ndarray | None = None  # the tooth handler calls alone (the governor task included)
    stepped: np.ndarray | None = None  # the interval ended with a governor step (else: 120 deg of teeth without one)

    @property
    def share(self) -> np.ndarray:
        """Each interval's cycles as a share of 150 MHz x its time."""
        return self.cycles / (CLOCK_HZ * self.h_s)


def record_inputs(controller: str, scenario, seed: int = 0, params=None, *, faults=None,
                  effects=None) -> tuple[list, bool, float]:
    """Run the SIL on the host and record, in order, every input the ECU node took.

    The inputs are ("rx", arbitration ID, data) for each received frame, ("tick", t_us, b"") for each
    background tick (t_us = the simulated instant in us, modulo 2**32) and ("warm", 0, b"") where the
    bench hands it the running engine (the end of a warm run's pre-roll): what the emulated firmware
    is then given.

    Parameters
    ----------
    controller : str
        The firmware law the SIL run's ECU runs (a registry name).
    scenario : Scenario
        The operating condition.
    seed : int
        The run's seed.
    params : EngineParams, optional
        The engine (default the packaged one).
    faults, effects : optional
        The run's faults and bus effects (``hil.sil.effects``; default none).

    Returns
    -------
    tuple of (list, bool, float)
        (inputs, warm, u0): the inputs, whether the run started warm and its initial fuel (mg; 0 from
        rest).
    """
    from hil.sil.run import run_sil
    from plant.params import load_engine_params

    log: list[tuple[str, int, bytes]] = []

    def ecu_input(kind: str, ident: int, data: bytes) -> None:
        log.append((kind, ident, bytes(data)))

    from hil.sil.effects import Effects, Faults

    run_sil(controller, scenario, seed, params=params, ecu_input=ecu_input, faults=faults or Faults(),
            effects=effects or Effects(), expect="lost")  # whatever the outcome: its inputs are what is replayed
    params = params if params is not None else load_engine_params()
    warm = not scenario.start_from_rest
    return log, warm, (scenario.initial_fuel_mg(params) if warm else 0.0)




def _decode(codec, fid: int, data: bytes):
    """The frame as the CAN layer decodes it, or None for a frame it refuses."""
    import can

    try:
        return codec.decode(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
    except ValueError:
        return None


def _deliver(emu: Emulator, codec, fid: int, data: bytes, f_x: int, d=None) -> tuple[str | None, int]:
    """Decode one received frame as the CAN layer would (or take ``d``, already decoded) and call
    the ECU entry point it feeds.

    Returns the frame's name and the entry point's return value (non-zero from the tooth handler
    when the governor task ran), or (None, 0) for a frame the CAN layer refuses: that one never
    reaches the ECU."""
    d = d if d is not None else _decode(codec, fid, data)
    if d is None:
        return None, 0
    s = d.signals
    result = 0
    if d.name == "CrankTooth":
        result = emu.call("dg_b_tooth", int(s["EdgeTime"]))
    elif d.name == "CamEdge":
        emu.call("dg_b_cam", int(s["EdgeTime"]))
    elif d.name == "EngineSensors":
        emu.call("dg_b_boost", int(round(float(s["BoostPressure"]) * 1000)))
    elif d.name == "SpeedReference":
        emu.call("dg_b_reference", round(float(s["TargetSpeed"]) * 2**f_x), round(float(s["RampRate"]) * 2**f_x))
    return d.name, result


def interval_positions() -> int:
    """Wheel positions (teeth, missing ones included) in one control interval.

    Returns
    -------
    int
        120 deg of the engine's wheel: 20 for a 60-tooth wheel on six cylinders.
    """
    from plant.params import load_engine_params

    p = load_engine_params()
    return int(round(p.sensors.teeth * (720.0 / p.geometry.cylinders) / 360.0))


def measure(controller: str, scenario, *, seed: int = 0, emulator: Emulator | None = None,
            frames: bool = False, inputs=None) -> IntervalBudget:
    """Replay a scenario's recorded inputs into the emulated firmware; cycles per interval.

    An interval ends with a governor step (h = the firmware's h(k)) or, where there is none (before
    the first step after sync, while the engine stops), once it holds the tooth frames of one
    control interval's wheel positions (h = the time those teeth span): 120 deg either way.

    Parameters
    ----------
    controller, scenario, seed
        The firmware law (a registry name), the operating condition and the seed of the replayed run.
    emulator, inputs : optional
        An emulator to reuse (else a new one of the ELF); the recording (:func:`record_inputs`), made
        here when None.
    frames : bool
        False: the ECU's entry points (tooth handler with the governor task, cam handler, boost,
        telegraph, background check), the speed governor's work; True: the whole CAN frame handlers
        (E2E check, unpacking, packing the answers) around them.

    Returns
    -------
    IntervalBudget
    """
    from hil.host.build import load
    from hil.canbus import FrameCodec

    emu = emulator or Emulator(build_elf())
    host = load("release")
    ffi, f_u, f_x = host.ffi, host.lib.DG_F_U, host.lib.DG_F_X
    codec = FrameCodec()
    per_interval = interval_positions()
    inputs, warm, u0 = inputs if inputs is not None else record_inputs(controller, scenario, seed)
    emu.call("dg_b_init", firmware_code(controller, host.lib), round(u0 * 2**f_u), 0)
    emu.reset_counts()
    cycles, tooth_cycles, hs, stepped = [], [], [], []
    acc = acc_tooth = teeth = 0
    t_open = t_last = None  # edge times: the tooth before the interval, the interval's last tooth

    def close(h_s: float, step: bool) -> None:
        nonlocal acc, acc_tooth, teeth, t_open
        cycles.append(acc)
        tooth_cycles.append(acc_tooth)
        hs.append(h_s)
        stepped.append(step)
        acc = acc_tooth = teeth = 0
        t_open = t_last

    h_addr = emu.symbols["dg_b_ecu"] + ffi.offsetof("dg_ecu_t", "crank") + ffi.offsetof("dg_crank_t", "h_us")
    for kind, fid, data in inputs:
        d = _decode(codec, fid, data) if kind == "rx" else None
        tooth = d is not None and d.name == "CrankTooth"
        if tooth and teeth >= per_interval:  # 120 deg of teeth without a governor step
            close(((t_last - t_open) % 2**32) * 1e-6 if t_open is not None else math.nan, False)
        if kind == "warm":  # the bench's takeover, not firmware work: not counted
            emu.call_uncounted("dg_b_warm", round(u0 * 2**f_u))
            continue
        before = emu.cycles
        control = 0
        if kind == "tick":
            emu.call("dg_b_tick", fid)
        elif frames:
            emu.write("dg_b_rx", data)
            control = emu.call("dg_b_rx_frame", fid)
        else:
            control = _deliver(emu, codec, fid, data, f_x, d)[1]
        acc += emu.cycles - before
        if tooth:
            acc_tooth += emu.cycles - before
            teeth += 1
            t_last = int(d.signals["EdgeTime"])
            t_open = t_last if t_open is None else t_open
        if control and tooth:  # a governor step ran: the interval ends here
            h_us = emu.read_u32(h_addr)
            close(h_us * 1e-6 if h_us > 0 else ((t_last - t_open) % 2**32) * 1e-6, True)
    h = np.array(hs)
    if np.isnan(h).any():  # a window that began with the very first tooth: its own span, or the shortest h seen
        h[np.isnan(h)] = np.nanmin(h) if np.isfinite(h).any() else 1.0
    return IntervalBudget(scenario.name, np.array(cycles, dtype=float), h, emu.instructions,
                          dict(emu.by_category), np.array(tooth_cycles, dtype=float), np.array(stepped, dtype=bool))


def task_cycles(select: str, scenario, *, seed: int = 0, emulator: Emulator | None = None, inputs=None) -> dict:
    """Cycles of the governor task per control step, for one firmware law.

    The control tooth's handler call minus a plain tooth handler (the median of the calls without a
    step), on the inputs of a recorded SIL run of DOLMMPC.

    Parameters
    ----------
    select : str
        The firmware law (a registry name: DOLMMPC, DOLMPC, PID ...).
    scenario : Scenario
        The operating condition.
    seed : int
        The recorded run's seed.
    emulator : Emulator, optional
        An emulator to reuse.
    inputs : tuple, optional
        The DOLMMPC recording (:func:`record_inputs`), made here when None.

    Returns
    -------
    dict
        ``controller``, ``steps``, ``task_mean``, ``task_max``, ``tooth_plain``, ``tooth_mean`` (cycles).
    """
    from hil.host.build import load
    from hil.canbus import FrameCodec

    emu = emulator or Emulator(build_elf())
    host = load("release")
    codec = FrameCodec()
    inputs, warm, u0 = inputs if inputs is not None else record_inputs("DOLMMPC", scenario, seed)
    emu.call("dg_b_init", firmware_code(select, host.lib), round(u0 * 2**host.lib.DG_F_U), 0)
    plain, control = [], []
    f_x = host.lib.DG_F_X
    for kind, fid, data in inputs:
        if kind == "warm":
            emu.call_uncounted("dg_b_warm", round(u0 * 2**host.lib.DG_F_U))
            continue
        if kind == "tick":
            emu.call("dg_b_tick", fid)
            continue
        before = emu.cycles
        name, c = _deliver(emu, codec, fid, data, f_x)
        if name == "CrankTooth":
            (control if c else plain).append(emu.cycles - before)
    tooth = float(np.median(plain))  # the plain tooth (the gap and the rare slow edges are not)
    task = np.array(control, dtype=float) - tooth
    return {"controller": select, "steps": int(task.size), "task_mean": float(task.mean()),
            "task_max": float(task.max()), "tooth_plain": tooth, "tooth_mean": float(np.mean(plain))}


def summary(b: IntervalBudget, share: float) -> dict:
    """The figures of one replay against its budget share.

    Parameters
    ----------
    b : IntervalBudget
        The replay's cycles per interval.
    share : float
        The share of 150 MHz x h(k) the speed governor may take (0.1: 10 %).

    Returns
    -------
    dict
        Worst, p99 and mean cycles (all handlers and the tooth handler alone), the worst share, whether
        it is within the budget, the intervals without a step and the shortest interval's cycles.
    """
    c = b.cycles
    t = b.tooth_cycles if b.tooth_cycles is not None else c
    return {"scenario": b.scenario, "intervals": int(c.size),
            "without_step": int((~b.stepped).sum()) if b.stepped is not None else 0,
            "worst_cycles": float(c.max()), "p99_cycles": float(np.percentile(c, 99)), "mean_cycles": float(c.mean()),
            "tooth_worst_cycles": float(t.max()), "tooth_p99_cycles": float(np.percentile(t, 99)),
            "tooth_mean_cycles": float(t.mean()),
            "worst_share_pct": float(b.share.max() * 100), "budget_share_pct": share * 100,
            "within": bool(b.share.max() <= share), "min_interval_cycles": float(CLOCK_HZ * b.h_s.min())}
