"""The firmware's share of DOLMMPC's predictive options (design file ``[mpc_options]``).

Ported: (c) the scheduled weights (:class:`controllers.predictive.WeightBlend`). A design with
``mpc_options.scheduled_weights = 1`` renders two more DOLMMPC table sets, read-only in flash,
``dg_tables_steady`` and ``dg_tables_transient`` (the folded rows at γ_u steady and transient, in the
formats of ``dg_tables``: :func:`option_tables` joins the format choice), and the blend's constants;
the firmware's DOLMMPC (``dg_law_dolmmpc.c``) then blends the two rows' moves by the held speed
error. A design with the switch off renders the C it always did.

The others are float only (``controllers/predictive.py``, ``controllers/kalman.py``); the ablation
(``hil/study/ablation.py``) says which pay.
"""

from __future__ import annotations

from dataclasses import replace

from controllers.models import gain_table

from .fixedpoint import FormatError, QFormat, choose

W_FRAC = 30  # the transient share w in Q30


# the options the firmware does not have: a design with one on is refused, so that the firmware never
# runs another law than the float one it is compared with
FLOAT_ONLY = ("disturbance_oscillator", "disturbance_ramp", "constrained_moves", "kalman_observer")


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
                          "mpc_options.scheduled_weights alone: switch the others off to generate the C")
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
