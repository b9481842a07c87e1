"""The firmware's share of DOLMMPC's predictive options (design file ``[mpc_options]``).

Ported:

* (c) the scheduled weights (:class:`controllers.predictive.WeightBlend`). A design with
  ``mpc_options.scheduled_weights = 1`` renders two more DOLMMPC table sets, read-only in flash,
  ``dg_tables_steady`` and ``dg_tables_transient`` (the folded rows at γ_u steady and transient, in the
  formats of ``dg_tables``: :func:`option_tables` joins the format choice), and the blend's constants;
  the firmware's DOLMMPC (``dg_law_dolmmpc.c``) then blends the two rows' moves by the held speed error.
* (a) the wave oscillator, not the ramp (:class:`controllers.predictive.HarmonicPredictor`). A design
  with ``mpc_options.disturbance_oscillator = 1`` renders ``dg_osc_bins`` (per table and per period
  bin: the estimator's turn and gain, and per row the first move's coefficients on the oscillation's
  (c, s), the predicted increments' effect through T_d precomputed) and ``dg_osc_edges`` (the period
  grid's bin edges in microseconds), read-only in flash, and the tracker's constants
  (:func:`oscillator_context`); the firmware's DOLMMPC runs the estimator and the zero-crossing period
  tracker every step and subtracts the wave's term from each row's move while a wave is tracked.

A design with both switches off renders the C it always did. The others (the ramp, the constrained
moves, the Kalman observer) are float only (``controllers/predictive.py``, ``controllers/kalman.py``)
and refused here; the ablation (``hil/study/ablation.py``) says which pay.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from controllers.models import gain_table

from .fixedpoint import FormatError, QFormat, choose, quantisation_error

W_FRAC = 30  # the transient share w in Q30


# the options the firmware does not have: a design with one on is refused, so that the firmware never
# runs another law than the float one it is compared with
FLOAT_ONLY = ("disturbance_ramp", "constrained_moves", "kalman_observer")


def option_tables(design) -> tuple:
    """The extra DOLMMPC gain tables the design's options need: (steady, transient) per reference
    speed, each a tuple of :class:`controllers.models.GainTable`; empty without ``scheduled_weights``.

    Raises
    ------
    FormatError
        An option the firmware does not have is on (:data:`FLOAT_ONLY`).
    """
    p = design.params
    on = [k for k in FLOAT_ONLY if getattr(p, k)]
    if on:
        raise FormatError(f"mpc_options.{on[0]} = 1 is in the float DOLMMPC only; the firmware has "
                          "mpc_options.disturbance_oscillator and scheduled_weights: switch the others off to generate "
                          "the C")
    if not p.scheduled_weights:
        return ()
    out = []
    for gamma_u in (p.gamma_u_steady, p.gamma_u_transient):
        params = replace(p, gamma_u=gamma_u)
        out.append(tuple(gain_table(m, params) for m in design.linear))
    return tuple(out)


def blend_context(design, x_fmt: QFormat, t_fmt: QFormat) -> dict:
    """The blend's constants for dg_tables.h.

    ``rate_x``: the held error's release, blend_error_rpm / blend_hold_s in r/min/s, Q F_X (times h in
    Q F_T it gives the release of one step; INT32_MAX for a hold of 0: no hold). ``inv_e``:
    1 / blend_error_rpm in its own format ``DG_F_IBL``; held error times it, shifted to Q30, is w.

    Parameters
    ----------
    design : controllers.design.Design
        With ``scheduled_weights`` on.
    x_fmt, t_fmt : QFormat
        The speed's and the step time's formats.

    Returns
    -------
    dict
        ``{"rate_x", "inv_e", "f_ibl", "w_frac"}``.

    Raises
    ------
    FormatError
        A release rate that does not fit Q F_X, or a product the Q30 shift cannot take.
    """
    p = design.params
    rate = p.blend_error_rpm / p.blend_hold_s if p.blend_hold_s > 0.0 else None
    if rate is not None and rate >= x_fmt.max_value:
        raise FormatError(f"mpc_options.blend_error_rpm / blend_hold_s = {rate:.6g} r/min/s does not fit "
                          f"Q{x_fmt.frac}: lengthen blend_hold_s")
    ibl = choose("blend 1/error", 1.0 / p.blend_error_rpm, unit="1/(r/min)")
    if x_fmt.frac + ibl.frac < W_FRAC:
        raise FormatError(f"the blend's share needs F_X + F_IBL >= {W_FRAC}, got {x_fmt.frac} + {ibl.frac}")
    return {"rate_x": x_fmt.quantise(rate) if rate is not None else "INT32_MAX", "inv_e": ibl.quantise(1.0 / p.blend_error_rpm),
            "f_ibl": ibl.frac, "w_frac": W_FRAC}


# ------------------------------------------------------------------ (a) the wave oscillator --
TURN_FRAC = 30  # cos θ, sin θ in Q30
L1_STEPS = 20000  # the impulse responses' sums run this many steps (the slowest estimator: |A^j| < 1e-9)


def _closed_matrix(des) -> np.ndarray:
    """A = (I − K H) F of the harmonic estimator's correction ξ ← F ξ + K (d − H F ξ) (3 states)."""
    f = np.eye(3)
    f[1:, 1:] = [[des.cos_theta, -des.sin_theta], [des.sin_theta, des.cos_theta]]
    hm = np.array([[1.0, 1.0, 0.0]])
    return (np.eye(3) - np.outer(des.gain, hm)) @ f


def _l1_gains(a: np.ndarray, k: np.ndarray) -> np.ndarray:
    """For a stack of estimators (A of shape (n, 3, 3), K of shape (n, 3)): per estimator the largest over
    the states of Σ_j |(A^j K)_i| (the l1 gain from d to the state: |state| <= it times sup |d|) plus
    sup_j ‖A^j e_0‖_∞ (the free response of the mean's start value, d at the first step).

    Raises
    ------
    FormatError
        An estimator whose A^j has not decayed below 1e-9 within :data:`L1_STEPS` steps.
    """
    n = a.shape[0]
    l1, free = np.zeros((n, 3)), np.zeros(n)
    apow = np.broadcast_to(np.eye(3), a.shape).copy()
    for _ in range(L1_STEPS):
        if np.abs(apow).max() < 1e-9:  # every estimator has settled: the rest of the sums is below that
            break
        l1 += np.abs(np.einsum("nij,nj->ni", apow, k))
        free = np.maximum(free, np.abs(apow[:, :, 0]).max(axis=1))
        apow = np.einsum("nij,njk->nik", a, apow)
    if not np.abs(apow).max() < 1e-9:
        raise FormatError("the wave oscillator's estimator does not settle within "
                          f"{L1_STEPS} steps: raise mpc_options.oscillator_q_ratio")
    return l1.max(axis=1) + free


def oscillator_context(design, tables, f: dict) -> tuple[dict, dict]:
    """The wave oscillator's constants for dg_tables.[ch] (option a, ``disturbance_oscillator``).

    Per table (its step h) and per period of the grid (:func:`controllers.predictive.period_grid_s`):
    cos θ, sin θ (Q30) and the estimator's gain on [mean, c, s] (Q F_KO); and per row the move's
    coefficients on (c, s), Q F_KW: the predicted increments are linear in (c, s), ΔD(k+j) = c (cos jθ −
    cos (j−1)θ) − s (sin jθ − sin (j−1)θ) for j = 1 .. p−1, and they enter the first move as
    −k·T_d ΔD, so w_c = k·T_d a, w_s = k·T_d b with a, b those two bases (the firmware subtracts
    w_c c + w_s s). The rows: the folded row of each table, or with ``scheduled_weights`` the steady
    and the transient rows (the float law blends the rows, so the firmware blends the two moves).

    The period tracker's constants in whole microseconds (the step's own clock, exact): the accepted
    interval range, the grid's bin edges in Q F_P µs (a period p falls in bin #{edges <= p}, as
    :func:`controllers.predictive.period_bin` rounds in log), the magnitude's EMA rate 0.01 (Q30) and
    the least transient share ``wave_share`` (Q30).

    Parameters
    ----------
    design : controllers.design.Design
        With ``disturbance_oscillator`` on.
    tables : sequence of controllers.models.GainTable
        The design's tables (``design.gain_tables()``).
    f : dict of str to QFormat
        The formats so far (X, D, U).

    Returns
    -------
    (dict, dict)
        The context (``bins``: per table a list of per-bin dicts; ``edges``, ``period_min_us``,
        ``period_max_us``, ``f_p``, ``mag_rate``, ``wave_share``, ``rows``, ``n_bins``, ``bound_mg``)
        and the new formats ``OSC`` (the states, r/min/s), ``KO`` and ``KW``.

    Raises
    ------
    FormatError
        A period range the microsecond clock cannot take, an estimator that does not settle, or a
        value that does not fit its format.
    """
    from controllers.predictive import PERIOD_BINS, HarmonicPredictor, MpcOptions, option_table

    p = design.params
    opt = MpcOptions.of(p)
    pred = HarmonicPredictor(opt, [t.h_s for t in tables])
    ext = [option_table(t, p, opt) for t in tables]
    rows = [[e.k_steady, e.k_transient] for e in ext] if opt.scheduled else [[t.k] for t in tables]
    n_p = p.prediction_horizon
    j = np.arange(n_p)
    gains, waves, mats = [], [], []
    for ti, (e, krows) in enumerate(zip(ext, rows)):
        for des in pred.designs[ti]:
            theta = math.atan2(des.sin_theta, des.cos_theta)
            a = np.concatenate([[0.0], np.diff(np.cos(j * theta))])
            b = np.concatenate([[0.0], -np.diff(np.sin(j * theta))])
            waves.append([[float(k @ e.t_d @ a), float(k @ e.t_d @ b)] for k in krows])
            gains.append(des.gain)
            mats.append(_closed_matrix(des))
    l1_max = float(_l1_gains(np.array(mats), np.array(gains)).max())
    # d = dx/h − rate is the one-step disturbance, the quantity the observer's z2 estimates: the firmware
    # saturates it into D's proven bound (DG_FAULT_ARITH when it had to), so the states stay within l1 d_lim
    d_lim = f["D"].bound
    osc = choose("wave oscillator mean, c, s", l1_max * d_lim, unit="r/min/s")
    ko_fmt = choose("wave oscillator gain", float(np.abs(gains).max()), unit="1")
    kw_fmt = choose("wave move w_c, w_s", float(np.abs(waves).max()), unit="mg per r/min/s")
    lo_us, hi_us = round(opt.wave_period_min_s * 1e6), round(opt.wave_period_max_s * 1e6)
    if not 0 < lo_us < hi_us < 2**31:  # (the design file's range, at most 120 s, keeps it well inside)
        raise FormatError(f"mpc_options.wave_period_max_s = {opt.wave_period_max_s:g}: the period tracker counts "
                          "whole microseconds in 31 bits (at most 2147 s)")
    f_p = min(8, int(math.floor(math.log2((2**32 - 1) / hi_us))))  # the running mean's Q F_P us, uint32
    lo, hi = math.log(opt.wave_period_min_s), math.log(opt.wave_period_max_s)
    edges = [math.ceil(math.exp(lo + (b - 0.5) / (PERIOD_BINS - 1) * (hi - lo)) * 1e6 * 2**f_p)
             for b in range(1, PERIOD_BINS)]
    turn = QFormat("wave turn cos, sin", TURN_FRAC, 1.0)
    bins, i = [], 0
    for ti in range(len(tables)):
        row = []
        for des in pred.designs[ti]:
            row.append({"cos": turn.quantise(des.cos_theta), "sin": turn.quantise(des.sin_theta),
                        "gain": ko_fmt.quantise_all(gains[i]), "wave": [kw_fmt.quantise_all(w) for w in waves[i]]})
            i += 1
        bins.append(row)
    # the first move's worst-case error from the wave term, for the same estimator state (bin, validity,
    # c, s: as _error_bound takes the observer's dD, the estimate rounded): the coefficients' rounding on
    # states at their bound, the states' rounding (1/2 LSB each) and the term's own rounding. What the
    # estimator's fixed point adds over a run (d from truncated speeds, the update's roundings, fed back)
    # is measured against the float law (tests/firmware/test_dolmmpc_osc.py), as the observer's is.
    w_abs = float(np.abs(waves).sum(axis=-1).max())
    bound = 2.0 * quantisation_error(kw_fmt, waves) * osc.bound + w_abs * 0.5 * osc.lsb + f["U"].lsb
    return ({"bins": bins, "n_bins": PERIOD_BINS, "rows": len(rows[0]), "edges": edges, "f_p": f_p,
             "period_min_us": lo_us, "period_max_us": hi_us, "mag_rate": round(0.01 * 2**TURN_FRAC),
             "wave_share": round(opt.wave_share * 2**W_FRAC), "turn_frac": TURN_FRAC, "bound_mg": bound,
             "d_lim": f["D"].quantise(d_lim), "l1": float(f"{l1_max:.6g}")},
            {"OSC": osc, "KO": ko_fmt, "KW": kw_fmt})
