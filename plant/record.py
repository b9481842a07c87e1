"""What the cylinder-by-cylinder engine records: one :class:`FiringRecord` per step, and the
crank-angle-resolved log behind :meth:`plant.engine.CylinderEngine.trace`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["FiringRecord", "NormalStream", "Recorder", "RPM_PER_RAD_S", "steps_view"]

RPM_PER_RAD_S = 30.0 / math.pi


@dataclass(slots=True)
class FiringRecord:
    """What one step produced.

    Attributes
    ----------
    time_s, angle_deg : float
        simulated time and cumulative crank angle at the end of the step.
    speed_rpm : float
        instantaneous speed at the end of the step.
    h_s : float
        duration of the step (the paper's h(k) for a 120° step).
    measured_h_s : float
        the same duration as a tooth-timed measurement sees it (tooth jitter included).
    mean_speed_rpm, measured_speed_rpm : float
        mean speed over the step from ``h_s`` and from ``measured_h_s`` (+ speed noise).
    tooth_time_s, tooth_id : ndarray
        crank-wheel edges in the step (times with jitter, tooth number after the gap).
    cam_time_s : ndarray
        cam edges in the step.
    next_cylinder : int
        the cylinder whose firing TDC comes next.
    p_im_pa, p_em_pa, lambda_, turbo_rpm, load_nm : float
        gas-path state at the end, the air-fuel ratio of the last combustion, the mean load.
    stalled : bool
    """

    time_s: float
    angle_deg: float
    speed_rpm: float
    h_s: float
    measured_h_s: float
    mean_speed_rpm: float
    measured_speed_rpm: float
    tooth_time_s: np.ndarray
    tooth_id: np.ndarray
    cam_time_s: np.ndarray
    next_cylinder: int
    p_im_pa: float
    p_em_pa: float
    lambda_: float
    turbo_rpm: float
    load_nm: float
    stalled: bool = False


class Recorder:
    """The crank-angle log: growing column buffers (no allocation per step) and per-step scalars."""

    def __init__(self, n_cyl: int):
        self.n_cyl = n_cyl
        self.pos = 0
        self._grow(4096)
        self.steps: list[tuple] = []  # (segment geometry, points, scalars)
        self.teeth: list[np.ndarray] = []
        self.tooth_ids: list[np.ndarray] = []
        self.cams: list[np.ndarray] = []

    def _grow(self, cap: int) -> None:
        old = getattr(self, "time", None)
        # float64 where the resolution matters (time), float32 elsewhere: a long log touches less
        # new memory (a first touch costs ~10 us a page on this kind of VM)
        new = {"time": np.zeros(cap), "speed": np.zeros(cap, np.float32), "m_ip": np.zeros(cap, np.float32),
               "starter": np.zeros(cap, np.float32)}
        closed = np.zeros((cap, self.n_cyl), np.float32)
        if old is not None:
            for name in new:
                new[name][: self.pos] = getattr(self, name)[: self.pos]
            closed[: self.pos] = self.closed[: self.pos]
        for name, arr in new.items():
            setattr(self, name, arr)
        self.closed = closed
        self.cap = cap

    def add(self, engine, seg, length, times, speed, m_ip, starter, scalars, tooth_t, cam_t) -> None:
        a, b = self.pos, self.pos + length
        if b > self.cap:
            self._grow(2 * max(self.cap, length))
        self.time[a:b] = times[:-1]
        self.speed[a:b] = speed[:-1]
        self.m_ip[a:b] = m_ip[:-1]
        if starter is not None:
            self.starter[a:b] = starter
        engine.cylinders.trace.take(seg.flat_rec_t, out=self.closed[a:b])
        self.pos = b
        self.steps.append((seg, length, scalars))
        if tooth_t.size:
            self.teeth.append(tooth_t)
            self.tooth_ids.append(seg.tooth_id)
        if cam_t.size:
            self.cams.append(cam_t)

    def trace(self, shaft, res: float) -> dict[str, np.ndarray]:
        """The record as the columns of :meth:`plant.engine.CylinderEngine.trace`.

        Parameters
        ----------
        shaft : plant.loads.ShaftTorques
            For the friction torque along the recorded speed.
        res : float
            The crank-angle grid, degrees.
        """
        rec = self
        if not rec.steps:
            raise RuntimeError("no trace recorded: the engine has not been stepped (or record=False)")
        n = rec.pos
        lengths = np.array([s[1] for s in rec.steps])
        cols = list(zip(*(s[2] for s in rec.steps)))  # per-step scalars
        speed = rec.speed[:n].astype(float)
        m_ip = rec.m_ip[:n].astype(float)
        fric = shaft.friction(speed)
        load = np.repeat(np.asarray(cols[1]), lengths) * speed**2 + np.repeat(np.asarray(cols[2]), lengths)
        k_el = np.asarray(cols[8], dtype=float)
        if k_el.any():  # the alternator's torque k_el / speed (generator-set operation)
            load = load + np.repeat(k_el, lengths) / speed
        starter = rec.starter[:n].astype(float)
        angle = np.concatenate([(i0 + np.arange(k)) * res for i0, k in zip(cols[0], lengths)])
        pres = rec.closed[:n].T.astype(float)  # the closed-cycle part, then the manifolds' share
        pos = 0
        for (seg, k, scalars) in rec.steps:
            pres[:, pos : pos + k] += seg.w_im_rec * scalars[3] + seg.w_em_rec * scalars[4]
            pos += k
        out = {
            "time_s": rec.time[:n].copy(),
            "angle_deg": angle,
            "speed_rpm": speed,
            "pressure_pa": pres,
            "torque_ip_nm": m_ip,
            "friction_nm": fric,
            "load_nm": load,
            "starter_nm": starter,
            "net_torque_nm": m_ip - fric - load + starter,
            "brake_power_w": (m_ip - fric) * speed / RPM_PER_RAD_S,
        }
        for key, col in zip(("p_im_pa", "p_em_pa", "lambda", "turbo_rpm", "fuel_mg"), cols[3:8]):
            out[key] = np.repeat(np.asarray(col, dtype=float), lengths)
        out["tooth_time_s"] = np.concatenate(rec.teeth) if rec.teeth else np.zeros(0)
        out["tooth_id"] = np.concatenate(rec.tooth_ids) if rec.tooth_ids else np.zeros(0, np.int64)
        out["cam_time_s"] = np.concatenate(rec.cams) if rec.cams else np.zeros(0)
        return out


class NormalStream:
    """Standard normal draws taken from pre-drawn blocks of one generator (fast and reproducible)."""

    def __init__(self, rng: np.random.Generator):
        self.rng = rng
        self.buf = np.zeros(0)
        self._floats: list[float] | None = None  # buf as Python floats (made at the first one())
        self.pos = 0

    def block(self, k: int) -> np.ndarray:
        if self.pos + k > self.buf.size:
            self.buf = self.rng.standard_normal(max(4096, k))
            self._floats = None
            self.pos = 0
        out = self.buf[self.pos : self.pos + k]
        self.pos += k
        return out

    def one(self) -> float:
        """The next draw as a float: ``float(self.block(1)[0])``, read from the block as a list.

        Returns
        -------
        float
            a standard normal draw.
        """
        pos = self.pos
        if pos + 1 > self.buf.size:
            return float(self.block(1)[0])
        floats = self._floats
        if floats is None:
            floats = self._floats = self.buf.tolist()
        self.pos = pos + 1
        return floats[pos]


_STEPS_CACHE: dict[int, np.ndarray] = {}


def steps_view(length: int) -> np.ndarray:
    """0..length as floats (cached): the grid positions of a step."""
    a = _STEPS_CACHE.get(length)
    if a is None:
        a = _STEPS_CACHE[length] = np.arange(length + 1, dtype=float)
    return a
