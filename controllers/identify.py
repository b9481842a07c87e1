"""Least-squares identification of the control-oriented models from per-firing data.

Data are per control step k: the measured speed x(k) (mean over the last 120°, r/min), the step
h(k) (s) and the fuel u(k) (mg) commanded at k. The regressand is the speed rate over the next
step, ``y(k) = (x(k+1) − x(k)) / h(k+1)``, and

* eq (18)/(20): ``y = A0 x² + B0 x + g0 u + D0`` over all reference speeds together;
* eq (36): ``y = B x + C u + D_L0`` at each reference speed.

The constant (D0, D_L0) is the mean disturbance of the data; it is reported but not part of the
models, whose disturbance the observers estimate online. A fit whose normal equations are
singular or ill-conditioned, or whose data have too little fuel excitation, is refused.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

MIN_SAMPLES = 20
MAX_CONDITION = 1e8
MIN_FUEL_EXCITATION = 1e-3  # std of u relative to its mean


class IdentificationError(ValueError):
    """The data cannot determine the model (too few samples, too little excitation, singular)."""


@dataclass(frozen=True)
class Fit:
    """Parameters, their standard errors and the quality of one least-squares fit.

    The regressand is the speed rate y(k) = (x(k+1) − x(k)) / h(k+1), r/min/s; ``fit["B"]`` gives
    one parameter's value by name.

    Parameters
    ----------
    names : tuple of str
        The parameters' names: ``("A0", "B0", "g0", "D0")`` (:func:`fit_nonlinear`) or
        ``("B", "C", "D_L0")`` (:func:`fit_linear`).
    values : tuple of float
        Their estimates, in the order of ``names``: A0 in r/min/s per (r/min)², B0 and B in 1/s,
        g0 and C in r/min/s per mg, D0 and D_L0 (the data's mean disturbance) in r/min/s.
    std_errors : tuple of float
        Their standard errors, same order and units (from the residual variance).
    r_squared : float
        The coefficient of determination of the rates, dimensionless (0 for constant rates).
    rms_residual : float
        The root-mean-square residual of the rates, r/min/s.
    samples : int
        The regression rows (control steps) fitted.
    condition : float
        The 2-norm condition number of the column-scaled regressor matrix (below
        :data:`MAX_CONDITION`, else the fit is refused).
    """

    names: tuple[str, ...]
    values: tuple[float, ...]
    std_errors: tuple[float, ...]
    r_squared: float
    rms_residual: float  # r/min/s
    samples: int
    condition: float

    def __getitem__(self, name: str) -> float:
        return self.values[self.names.index(name)]

    def to_dict(self) -> dict:
        """The fit as the design file's ``fits`` entry stores it.

        Returns
        -------
        dict
            The fields by name (:data:`controllers.design.FIT_KEYS`).
        """
        return asdict(self)


def _rates(x: np.ndarray, h: np.ndarray) -> np.ndarray:
    return (x[1:] - x[:-1]) / h[1:]


def _lagged(u: np.ndarray, delay: int) -> np.ndarray:
    """u(k - delay) for k = 0 .. n-2 (the first ``delay`` values repeat u(0))."""
    uk = u[:-1]
    return np.concatenate((np.full(delay, uk[0]), uk[: uk.size - delay])) if delay else uk


def _check(x: np.ndarray, h: np.ndarray, u: np.ndarray, what: str) -> None:
    if not (x.shape == h.shape == u.shape and x.ndim == 1):
        raise IdentificationError(f"{what}: x, h and u must be 1-D arrays of one length, got {x.shape}, {h.shape}, {u.shape}")
    if x.size < MIN_SAMPLES + 1:
        raise IdentificationError(f"{what}: {x.size} samples; at least {MIN_SAMPLES + 1} are needed")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(h)) and np.all(np.isfinite(u))):
        raise IdentificationError(f"{what}: the data contain NaN or infinite values")
    if np.any(h <= 0):
        raise IdentificationError(f"{what}: step times h must be positive")
    scale = max(abs(float(np.mean(u))), 1e-12)
    if float(np.std(u)) / scale < MIN_FUEL_EXCITATION:
        raise IdentificationError(
            f"{what}: too little excitation: std(u)/mean(u) = {float(np.std(u)) / scale:.2e} < {MIN_FUEL_EXCITATION:g};"
            " vary the fuel (identification.excitation_fraction)"
        )


def _least_squares(reg: np.ndarray, y: np.ndarray, names: tuple[str, ...], what: str) -> Fit:
    # column scaling so that the condition number measures the information, not the units
    scale = np.linalg.norm(reg, axis=0)
    if np.any(scale == 0):
        raise IdentificationError(f"{what}: a regressor is identically zero: {names[int(np.argmin(scale))]}")
    a = reg / scale
    sv = np.linalg.svd(a, compute_uv=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else np.inf
    if not cond < MAX_CONDITION:
        raise IdentificationError(
            f"{what}: the normal equations are singular or ill-conditioned (condition {cond:.3g} >= {MAX_CONDITION:g}):"
            " the data do not separate " + ", ".join(names)
        )
    theta, *_ = np.linalg.lstsq(a, y, rcond=None)
    resid = y - a @ theta
    dof = max(y.size - len(names), 1)
    sigma2 = float(resid @ resid) / dof
    cov = sigma2 * np.linalg.inv(a.T @ a)
    values = theta / scale
    errors = np.sqrt(np.diag(cov)) / scale
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - float(resid @ resid) / ss_tot if ss_tot > 0 else 0.0
    return Fit(names, tuple(map(float, values)), tuple(map(float, errors)), r2, float(np.sqrt(np.mean(resid**2))),
               int(y.size), cond)


def fit_nonlinear(runs: list[tuple[np.ndarray, np.ndarray, np.ndarray]], *, delay: int = 0) -> Fit:
    """Fit A0, B0, g0 (and the mean disturbance D0) of eq (18)/(20) over one or more runs.

    One regression y(k) = A0 x(k)² + B0 x(k) + g0 u(k) + D0 over all runs together (e.g. one per
    reference speed; no step is taken across two runs), y(k) = (x(k+1) − x(k)) / h(k+1). With
    ``delay`` = 1 the fuel enters one step late: y(k) = A0 x(k)² + B0 x(k) + g0 u(k−1) + D0, and
    each run's first step is dropped.

    Parameters
    ----------
    runs : list of tuple of (ndarray, ndarray, ndarray)
        Per run ``(x, h, u)``, 1-D arrays of one length, at least :data:`MIN_SAMPLES` + 1: the
        speed x(k) (mean over the last firing, r/min), the step h(k) (s) and the fuel u(k) (mg).
    delay : {0, 1}
        The steps by which the fuel enters late (``mpc.input_delay_steps``).

    Returns
    -------
    Fit
        Parameters ``("A0", "B0", "g0", "D0")``.

    Raises
    ------
    IdentificationError
        No runs; a run of mismatched shapes, too few samples, non-finite values, non-positive h or
        too little fuel excitation; or normal equations singular or ill-conditioned.
    """
    what = "nonlinear model (eq 20)"
    regs, ys = [], []
    for x, h, u in runs:
        x, h, u = (np.asarray(a, dtype=float) for a in (x, h, u))
        _check(x, h, u, what)
        xk, uk = x[:-1], _lagged(u, delay)
        regs.append(np.column_stack([xk**2, xk, uk, np.ones_like(xk)])[delay:])
        ys.append(_rates(x, h)[delay:])
    if not regs:
        raise IdentificationError(f"{what}: no data")
    return _least_squares(np.vstack(regs), np.concatenate(ys), ("A0", "B0", "g0", "D0"), what)


def fit_linear(x: np.ndarray, h: np.ndarray, u: np.ndarray, *, label: str = "", delay: int = 0) -> Fit:
    """Fit B, C (and the mean disturbance D_L0) of the linear model (36) at one reference speed.

    The regression is y(k) = B x(k) + C u(k) + D_L0, y(k) = (x(k+1) − x(k)) / h(k+1); with
    ``delay`` = 1, y(k) = B x(k) + C u(k−1) + D_L0 and the first step is dropped.

    Parameters
    ----------
    x : ndarray
        The speed x(k), mean over the last firing, r/min (1-D, at least :data:`MIN_SAMPLES` + 1).
    h : ndarray
        The step h(k), s (positive), same length.
    u : ndarray
        The fuel u(k) commanded at step k, mg, same length.
    label : str
        What error messages call the data (e.g. ``"1200 r/min"``).
    delay : {0, 1}
        The steps by which the fuel enters late (``mpc.input_delay_steps``).

    Returns
    -------
    Fit
        Parameters ``("B", "C", "D_L0")``.

    Raises
    ------
    IdentificationError
        Mismatched shapes, too few samples, non-finite values, non-positive h, too little fuel
        excitation, or normal equations singular or ill-conditioned.
    """
    x, h, u = (np.asarray(a, dtype=float) for a in (x, h, u))
    what = f"linear model (eq 36){' at ' + label if label else ''}"
    _check(x, h, u, what)
    y = _rates(x, h)[delay:]
    reg = np.column_stack([x[:-1], _lagged(u, delay), np.ones(x.size - 1)])[delay:]
    return _least_squares(reg, y, ("B", "C", "D_L0"), what)
