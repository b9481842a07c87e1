"""The crank-angle geometry of one engine step and what the sensors see of it.

A step of the engine covers ``length`` grid points from a start index; its geometry (each
cylinder's position in its cycle, the torque weights of the manifold pressures, the crank-wheel
and cam edges inside the step) depends only on the start modulo one cycle and the length, so it
is computed once and cached (:class:`SegmentCache`). :class:`SensorView` times the edges of a
step from the step's time grid, with tooth jitter, and gives the step's duration and speed as a
tooth timer measures them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .cycle import CycleTables
from .record import NormalStream, steps_view
from .sensors import CrankWheel

__all__ = ["MAX_CACHED_SEGMENTS", "Segment", "SegmentCache", "SensorView"]

MAX_CACHED_SEGMENTS = 1024


@dataclass
class Segment:
    """Geometry of one step, cached by (start index mod N, length)."""

    flat: np.ndarray  # (6, L+1) index into trace.ravel()
    g_im: np.ndarray  # (L+1,) sum over cylinders of w_im dV/dtheta: torque per pascal of p_im
    g_em: np.ndarray  # (L+1,) the same for p_em
    dv_sum_p0: np.ndarray  # (L+1,) p_amb * sum of dV/dtheta: the crankcase side of the pistons
    flat_rec_t: np.ndarray  # (L, 6) the recorded points (the step's end is the next step's start)
    w_im_rec: np.ndarray  # (6, L) weight of p_im in each cylinder's pressure
    w_em_rec: np.ndarray  # (6, L) weight of p_em
    tooth_rel: np.ndarray  # grid steps after the start
    tooth_id: np.ndarray
    cam_rel: np.ndarray
    ends_on_tooth: bool  # a tooth edge lies exactly at the end of the step
    tooth_at: np.ndarray | None = None  # tooth_rel as grid indices, when every edge is on the grid (else None)
    cam_at: np.ndarray | None = None  # the same for cam_rel
    _lists: tuple | None = None
    # (9, L+1): the cylinders' p dV/dtheta (rows 0-5, taken at each step), p_im g_im, p_em g_em and
    # -dv_sum_p0: their sum over the first axis is the compound torque, in the order of
    # ``trace.take(flat).sum(axis=0) + p_im g_im + p_em g_em - dv_sum_p0``
    stack: np.ndarray | None = None
    stack_rows: tuple | None = None  # views of stack: (the cylinders' rows, the p_im row, the p_em row)
    kernel_args: tuple | None = None  # flat, g_im, g_em, dv_sum_p0 as the compiled kernel's pointers (plant.crank)

    def __getstate__(self) -> dict:
        """Copies and pickles: the views of ``stack`` and the kernel's pointers are made again on the
        copy's own arrays (a copied view would be an array of its own, written to in vain)."""
        return {**self.__dict__, "kernel_args": None, "stack_rows": None}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        if self.stack is not None:
            n_cyl = self.stack.shape[0] - 3
            self.stack_rows = (self.stack[:n_cyl], self.stack[n_cyl], self.stack[n_cyl + 1])

    def lists(self) -> tuple[list[float], list[float], list[float]]:
        """``g_im``, ``g_em`` and ``dv_sum_p0`` as Python lists (a short step's integration)."""
        if self._lists is None:
            self._lists = (self.g_im.tolist(), self.g_em.tolist(), self.dv_sum_p0.tolist())
        return self._lists


class SegmentCache:
    """The :class:`Segment` of every (start mod N, length) met so far, at most
    ``MAX_CACHED_SEGMENTS`` of them (odd step lengths: memory stays bounded).

    Parameters
    ----------
    tables : CycleTables
        The cycle tables (grid, volume derivative, pressure weights).
    wheel : CrankWheel
        The crank wheel and cam.
    p0_pa : float
        Ambient pressure, Pa (the crankcase side of the pistons).
    tdc_off, ivc_off : list of int, int
        Each cylinder's firing TDC and the intake valve closing, as grid steps after TDC 1.
    """

    def __init__(self, tables: CycleTables, wheel: CrankWheel, p0_pa: float, tdc_off: list[int], ivc_off: int):
        self.tables = tables
        self.wheel = wheel
        self.p0 = p0_pa
        self.tdc_off = tdc_off
        self.ivc_off = ivc_off
        self._segments: dict[tuple[int, int], Segment] = {}

    def get(self, start: int, length: int) -> Segment:
        t = self.tables
        n = t.n
        key = (start % n, length)
        seg = self._segments.get(key)
        if seg is not None:
            return seg
        res = t.res_deg
        n_cyl = len(self.tdc_off)
        steps = np.arange(length + 1)
        psi = np.array(
            [(key[0] + steps - self.tdc_off[c] - self.ivc_off) % n for c in range(n_cyl)]
        )
        flat = psi + (np.arange(n_cyl) * n)[:, None]
        a0 = key[0] * res
        teeth, ids = self.wheel.edges_between(a0, a0 + length * res)
        cams = self.wheel.cam_between(a0, a0 + length * res)
        dv = t.dvolume[psi]
        seg = Segment(
            flat=flat, g_im=(t.w_im[psi] * dv).sum(axis=0),
            g_em=(t.w_em[psi] * dv).sum(axis=0), dv_sum_p0=self.p0 * dv.sum(axis=0),
            flat_rec_t=np.ascontiguousarray(flat[:, :-1].T), w_im_rec=np.ascontiguousarray(t.w_im[psi[:, :-1]]),
            w_em_rec=np.ascontiguousarray(t.w_em[psi[:, :-1]]),
            tooth_rel=(teeth - a0) / res, tooth_id=ids.astype(np.int64), cam_rel=(cams - a0) / res,
            ends_on_tooth=bool(teeth.size) and abs(teeth[-1] - (a0 + length * res)) < 1e-9,
        )
        seg.tooth_at, seg.cam_at = _on_grid(seg.tooth_rel, length), _on_grid(seg.cam_rel, length)
        seg.stack = np.empty((n_cyl + 3, length + 1))
        np.negative(seg.dv_sum_p0, out=seg.stack[n_cyl + 2])
        seg.stack_rows = (seg.stack[:n_cyl], seg.stack[n_cyl], seg.stack[n_cyl + 1])
        if len(self._segments) >= MAX_CACHED_SEGMENTS:
            self._segments.clear()
        self._segments[key] = seg
        return seg


def _on_grid(rel: np.ndarray, length: int) -> np.ndarray | None:
    """Edge positions (grid steps after a step's start) as indices of the step's time grid, when
    they all fall on it (there ``np.interp`` gives the grid's own times, exactly); else None."""
    idx = np.rint(rel)
    if rel.size and not (np.array_equal(idx, rel) and idx.min() >= 0 and idx.max() <= length):
        return None
    return idx.astype(np.intp)


def _edge_times(rel: np.ndarray, at: np.ndarray | None, length: int, times: np.ndarray) -> np.ndarray:
    """The times of edges at grid-relative positions ``rel`` of a step (``times`` on its grid):
    none, a take where they lie on the grid (``at``, from :func:`_on_grid`), else interpolated."""
    if not rel.size:
        return rel
    if at is not None:
        return times.take(at)
    return np.interp(rel, steps_view(length), times)


class SensorView:
    """The crank-wheel and cam edges of each step in time, and the step as a tooth timer sees it.

    Parameters
    ----------
    noise : NormalStream
        The measurement-noise stream (tooth jitter, then speed noise, in that order per step).
    jitter_s : float
        1-sigma tooth jitter, s (0: none).
    speed_noise_rpm : float
        1-sigma noise on the measured speed, r/min (0: none).
    rpm_s_per_step : float
        r/min times seconds per grid step (speed = this * steps / duration).
    """

    def __init__(self, noise: NormalStream | None, jitter_s: float, speed_noise_rpm: float, rpm_s_per_step: float):
        self.noise = noise
        self.jitter_s = jitter_s
        self.speed_noise_rpm = speed_noise_rpm
        self.rpm_s_per_step = rpm_s_per_step
        self.jitter_prev = 0.0

    def observe(self, seg: Segment, length: int, times: np.ndarray, h_s: float) -> tuple[
            np.ndarray, np.ndarray, float, float]:
        """Tooth and cam edge times of the step (``times`` on its grid), its measured duration and
        measured mean speed: ``(tooth_t, cam_t, measured_h_s, measured_speed_rpm)``."""
        # np.interp(rel, grid, times): on the grid (as the packaged wheel's edges at 1 deg), a take
        tooth_t = _edge_times(seg.tooth_rel, seg.tooth_at, length, times)
        cam_t = _edge_times(seg.cam_rel, seg.cam_at, length, times)
        jitter_end = 0.0
        if self.noise is not None and self.jitter_s > 0.0:
            # the step's end is timed by the tooth there if there is one, as a tooth timer does
            ends_on_tooth = seg.ends_on_tooth
            jit = self.noise.block(tooth_t.size + (0 if ends_on_tooth else 1)) * self.jitter_s
            tooth_t = tooth_t + jit[: tooth_t.size]
            jitter_end = float(jit[-1])
        measured_h = h_s + jitter_end - self.jitter_prev
        self.jitter_prev = jitter_end
        measured_speed = self.rpm_s_per_step * length / measured_h
        if self.noise is not None and self.speed_noise_rpm > 0.0:
            measured_speed += self.speed_noise_rpm * self.noise.one()
        return tooth_t, cam_t, measured_h, measured_speed
