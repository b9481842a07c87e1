"""The crank's integration over one step of :class:`plant.engine.CylinderEngine`.

The compound torque of eq (2) over the step is the sum over cylinders of (p - p_amb) dV/dθ
(:class:`plant.cylinders.Cylinders` holds each cylinder's p dV/dθ; the open stages are weights of
the manifold pressures in the step's :class:`plant.crankview.Segment`). The speed follows from the
kinetic-energy balance in the angle domain ``d(J ω²/2)/dθ = M_ip − M_f − M_load (+ M_starter)``,
integrated over the grid as a cumulative sum (trapezoids): a predictor with the losses at the
start speed, a corrector with the losses along the predicted speed; time follows from
``dt = dθ/ω``.

The hot path of the model (one call per step, a few per firing): the arrays are short (a step has
at most 121 grid points), so the time goes to the number of numpy calls and Python operations, not
to arithmetic. Every array operation is the same, in the same order, as the plain form it replaces
(written in the comments): the results are bit for bit the same (tests/plant/test_hotpath.py). A
step of at most :data:`SHORT_STEPS` grid points (one tooth: 7) is integrated on Python floats
(:meth:`Crank.integrate_short`), where numpy's cost per call outweighs the arithmetic.
"""

from __future__ import annotations

import math

import numpy as np

from .crankview import Segment
from .kernel import PK_OK, PK_STALL, kernel
from .loads import ShaftTorques
from .record import RPM_PER_RAD_S

__all__ = ["Crank", "SHORT_STEPS", "STALLED"]

STALLED = "stalled"  # Crank.integrate_kernel: the engine stalls in the step

SHORT_STEPS = 12  # a step of at most this many grid points is integrated on Python floats (integrate_short)

_acc = np.add.accumulate
_add = np.add
_mul = np.multiply
_add_reduce = np.add.reduce
_min_reduce = np.minimum.reduce
sqrt = math.sqrt


class Crank:
    """The speed and time of the crank over a step, from its torques.

    Parameters
    ----------
    shaft : ShaftTorques
        friction, propeller and starter torques of the shaft.
    res_rad : float
        the crank-angle grid, rad.
    e_per_rpm2 : float
        kinetic energy per (r/min)², J: ``J_total / 2 (π/30)²``.
    e_stall : float
        the kinetic energy below which the engine has stalled, J.
    """

    def __init__(self, shaft: ShaftTorques, res_rad: float, e_per_rpm2: float, e_stall: float):
        self.shaft = shaft
        self.half = 0.5 * res_rad
        self.k_e = 1.0 / e_per_rpm2
        self.e_stall = e_stall
        self._attach_kernel()

    def _attach_kernel(self) -> None:
        k = kernel()
        self._k = None if k is None else (k.ffi, k.lib.pk_crank_integrate, k.ffi.new("pk_crank *", (
            self.half, self.k_e, self.e_stall, RPM_PER_RAD_S, self.shaft.starter_torque, self.shaft.starter_free)))
        self._dv = (None, None)  # trace_dv and its pointer
        self._out: tuple = ()  # times, speed, energy, m_ip (scratch, length + 1 used) and their pointers

    def __getstate__(self) -> dict:  # copies and pickles: the kernel's pointers are made again
        return {k: v for k, v in self.__dict__.items() if k not in ("_k", "_dv", "_out")}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._attach_kernel()

    def integrate_kernel(self, seg: Segment, trace_dv: np.ndarray, n_cyl: int, length: int, p_im: float,
                         p_em: float, e0: float, loss: float, a2: float, a1: float, a0: float, k_el: float,
                         starter: bool, t_start: float):
        """:meth:`integrate` in the compiled kernel (:mod:`plant.kernel`), bit for bit the same.

        Parameters
        ----------
        seg, trace_dv, n_cyl, length, p_im, p_em, e0, loss, a2, a1, a0, k_el, starter, t_start
            as :meth:`integrate`'s.

        Returns
        -------
        tuple, STALLED or None
            (times, speed, energy, m_ip) as :meth:`integrate`'s (views of scratch arrays, valid until
            the next step); :data:`STALLED`: the engine stalls in the step; None: no kernel here, or a
            value that is not finite: :meth:`integrate` decides.
        """
        if self._k is None:
            return None
        ffi, step, consts = self._k
        if trace_dv is not self._dv[0]:
            if not trace_dv.flags.c_contiguous or trace_dv.dtype != np.float64:
                return None  # (never: Cylinders owns a C-ordered float array, written in place)
            self._dv = (trace_dv, ffi.from_buffer("double[]", trace_dv))
        args = seg.kernel_args
        if args is None:
            keep = (np.ascontiguousarray(seg.flat, np.int64), np.ascontiguousarray(seg.g_im, float),
                    np.ascontiguousarray(seg.g_em, float), np.ascontiguousarray(seg.dv_sum_p0, float))
            args = seg.kernel_args = (ffi.from_buffer("int64_t[]", keep[0]),
                                      *(ffi.from_buffer("double[]", a) for a in keep[1:]), keep)
        out = self._out
        if not out or out[0].size <= length:
            arrays = [np.empty(max(length + 1, 128)) for _ in range(4)]
            out = self._out = (*arrays, *(ffi.from_buffer("double[]", a) for a in arrays))
        rc = step(consts, self._dv[1], args[0], args[1], args[2], args[3], n_cyl, length, p_im, p_em, e0, loss,
                  a2, a1, a0, k_el, bool(starter), t_start, out[4], out[5], out[6], out[7])
        if rc == PK_OK:
            n = length + 1
            return out[0][:n], out[1][:n], out[2][:n], out[3][:n]
        return STALLED if rc == PK_STALL else None

    def integrate(self, seg: Segment, trace_dv: np.ndarray, n_cyl: int, length: int, p_im: float, p_em: float,
                  e0: float, loss: float, a2: float, a1: float, a0: float, k_el: float, starter: bool,
                  t_start: float):
        """The step of ``length`` grid points on numpy arrays.

        Parameters
        ----------
        seg : Segment
            the step's geometry (grid indices into ``trace_dv``, manifold weights).
        trace_dv : numpy.ndarray
            every cylinder's p dV/dθ over its cycle, (n_cyl, grid).
        n_cyl, length : int
            cylinders; grid points of the step.
        p_im, p_em : float
            the manifold pressures held over the step, Pa.
        e0 : float
            kinetic energy at the start, J.
        loss : float
            the losses at the start speed, N m (the predictor's).
        a2, a1, a0 : float
            the speed-dependent losses ``(a2 n + a1) n + a0``, N m with n in r/min.
        k_el : float
            the alternator's torque times speed, N m r/min (0: none).
        starter : bool
            the starter engaged.
        t_start : float
            time at the start, s.

        Returns
        -------
        tuple or None
            (times, speed, energy, m_ip), arrays over the step's length + 1 grid points; None: the
            engine stalls in the step.
        """
        # m_ip = trace_dv.take(flat).sum(axis=0); m_ip += p_im g_im; m_ip += p_em g_em; m_ip -= dv_sum_p0
        rows_cyl, row_im, row_em = seg.stack_rows  # stack[:n_cyl], stack[n_cyl], stack[n_cyl + 1]
        trace_dv.take(seg.flat, out=rows_cyl, mode="clip")  # every index is in range
        _mul(seg.g_im, p_im, out=row_im)
        _mul(seg.g_em, p_em, out=row_em)
        m_ip = _add_reduce(seg.stack, 0)
        half, k_e, e_stall = self.half, self.k_e, self.e_stall
        energy = np.empty(length + 1)
        energy[0] = e0
        e1 = energy[1:]
        net = m_ip - loss
        # energy[1:] = _acc(net[1:] + net[:-1]) * half + e0
        _add(net[1:], net[:-1], out=e1)
        _acc(e1, out=e1)
        e1 *= half
        e1 += e0
        if _min_reduce(energy) > e_stall:
            speed = np.sqrt(energy * k_e)
            net = m_ip - a0
            net -= (a2 * speed + a1) * speed
            if starter:
                net += self.shaft.starter(speed)
            if k_el:
                net -= k_el / speed
            _add(net[1:], net[:-1], out=e1)
            _acc(e1, out=e1)
            e1 *= half
            e1 += e0
        if not _min_reduce(energy) > e_stall:
            return None
        speed = np.sqrt(energy * k_e)
        inv_w = RPM_PER_RAD_S / speed
        times = np.empty(length + 1)
        times[0] = t_start
        t1 = times[1:]
        # times[1:] = _acc(inv_w[1:] + inv_w[:-1]) * half + t_start
        _add(inv_w[1:], inv_w[:-1], out=t1)
        _acc(t1, out=t1)
        t1 *= half
        t1 += t_start
        return times, speed, energy, m_ip

    def integrate_short(self, seg: Segment, trace_dv: np.ndarray, p_im: float, p_em: float, e0: float, loss: float,
                        a2: float, a1: float, a0: float, k_el: float, starter: bool, t_start: float):
        """:meth:`integrate` for a step of a few grid points of a six-cylinder engine: the same
        operations in the same order on Python floats (IEEE double, correctly rounded as numpy's),
        element by element; the sum over cylinders in numpy's order for a reduction over the first
        axis (cylinder 1 first).

        Parameters
        ----------
        seg, trace_dv, p_im, p_em, e0, loss, a2, a1, a0, k_el, starter, t_start
            as :meth:`integrate`'s.

        Returns
        -------
        tuple or None
            (times as an array, t_end, n_end, energy at the end); None: the engine stalls.
        """
        g_im, g_em, dv0 = seg.lists()
        m_ip = [(((((c0 + c1) + c2) + c3) + c4) + c5 + p_im * gi) + p_em * ge - d
                for c0, c1, c2, c3, c4, c5, gi, ge, d in zip(*trace_dv.take(seg.flat).tolist(), g_im, g_em, dv0)]
        half = self.half
        e_stall = self.e_stall
        energy = _cumulate([x - loss for x in m_ip], half, e0)
        if all(e > e_stall for e in energy):  # _min_reduce(energy) > e_stall (a NaN fails both)
            k_e = self.k_e
            speed = [sqrt(e * k_e) for e in energy]
            net = [(x - a0) - (a2 * v + a1) * v for x, v in zip(m_ip, speed)]
            if starter:  # ShaftTorques.starter, element by element
                st, free = self.shaft.starter_torque, self.shaft.starter_free
                net = [x + st * max(0.0, 1.0 - v / free) for x, v in zip(net, speed)]
            if k_el:
                net = [x - k_el / v for x, v in zip(net, speed)]
            energy = _cumulate(net, half, e0)
        if not all(e > e_stall for e in energy):
            return None
        k_e = self.k_e
        speed = [sqrt(e * k_e) for e in energy]
        times = _cumulate([RPM_PER_RAD_S / v for v in speed], half, t_start)
        return np.array(times), times[-1], speed[-1], energy[-1]


def _cumulate(net: list[float], half: float, start: float) -> list[float]:
    """``[start] + list(np.add.accumulate(net[1:] + net[:-1]) * half + start)`` on Python floats."""
    out = [start]
    acc = None
    prev = net[0]
    for x in net[1:]:
        y = x + prev
        acc = y if acc is None else acc + y
        out.append(acc * half + start)
        prev = x
    return out
