"""A causal (one-sided) Savitzky–Golay differentiator.

Savitzky and Golay, "Smoothing and differentiation of data by simplified least
squares procedures", Analytical Chemistry 36(8), 1627-1639, 1964; the
one-sided, end-point form as in Gorry, "General least-squares smoothing and
differentiation by the convolution (Savitzky-Golay) method", Analytical
Chemistry 62(6), 570-573, 1990.

At tick k a polynomial p of degree ``order`` is fitted by least squares to the
last ``window`` samples x[k - window + 1], ..., x[k] at times -(window - 1) h0,
..., 0, and the generator outputs its value and derivatives at the newest
sample: q[k] = p(0), q̇[k] = p'(0), q̈[k] = p''(0) (zero for order < 2, q̇ zero
for order 0). Samples before the first tick are q0. It is a finite impulse
response filter: no recursion, no discretization choice; the fit is exact on
polynomials of degree <= ``order`` once the window holds only real samples, so
a ramp's q̇ is its slope with no lag (order >= 1).

:func:`sg_reference` fits the polynomial at every tick (the specification);
:func:`sg` convolves with the fit's weights from :func:`sg_coefficients`.
"""

from __future__ import annotations

import functools
import math
from fractions import Fraction

import numpy as np

from ..exceptions import FilterParameterError
from ._base import FilterDef, FilterOutput, LinearForm, Param, as_input, check_whole, parse_int

__all__ = ["DEFAULT_ORDER", "DEFAULT_WINDOW", "FILTER", "MAX_ORDER", "sg", "sg_coefficients", "sg_reference"]

DEFAULT_WINDOW = 25
"""Samples in the fit: 0.24 s at 100 Hz; with order 2 the white-noise gain of q̇ is 10.7/s·σ at 100 Hz
(backward difference: 141/s) and of q̈ 86/s² (backward difference: 24 500/s²)."""
DEFAULT_ORDER = 2
"""Polynomial degree: 2, the lowest that gives q̈; exact on ramps and parabolas."""
MAX_ORDER = 10
"""Higher degrees make the fit ill-conditioned and are no use as a differentiator."""


def _check(window: int, order: int) -> tuple[int, int]:
    w, o = check_whole("window", window), check_whole("order", order)
    if not 0 <= o <= MAX_ORDER:
        raise FilterParameterError(f"order must be 0 to {MAX_ORDER}, got {o}")
    if w < o + 1:
        raise FilterParameterError(f"window must be at least order + 1 = {o + 1} samples, got {w}")
    return w, o


def _basis(window: int, order: int) -> tuple[np.ndarray, float]:
    """The Vandermonde matrix at the scaled times -j/(window - 1), j = 0 (newest) ... window - 1."""
    span = float(max(window - 1, 1))
    tau = -np.arange(window) / span
    return tau[:, None] ** np.arange(order + 1)[None, :], span


def sg_coefficients(window: int, order: int, h0: float) -> np.ndarray:
    """Return the weights of the end-point least-squares fit: output = weights @ (x[k], x[k-1], ...).

    Parameters
    ----------
    window : int
        The number of samples fitted, >= order + 1.
    order : int
        The polynomial degree, 0 to :data:`MAX_ORDER`.
    h0 : float
        The tick period, s.

    Returns
    -------
    numpy.ndarray
        Shape (3, window): row 0 gives q (unit per unit), row 1 q̇ (1/s), row 2
        q̈ (1/s²); column j weighs x[k - j]. Rows of derivatives above ``order``
        are zero. Equal to ``scipy.signal.savgol_coeffs(window, order, deriv=d,
        delta=h0, pos=window - 1, use="conv")``.
    """
    window, order = _check(window, order)
    W = np.zeros((3, window))
    for d, weights in enumerate(_exact_weights(window, order)):
        W[d] = weights / h0**d
    return W


@functools.lru_cache(maxsize=256)
def _exact_weights(window: int, order: int) -> tuple[np.ndarray, ...]:
    """d!·(row d of the fit's pseudo-inverse) at the integer times -j, for d = 0 .. min(order, 2).

    Computed in exact rational arithmetic and rounded once: the normal equations' matrix of power sums
    is inverted as fractions, each weight is an integer polynomial in j over one common denominator,
    and Python's int division rounds it correctly. A floating-point pseudo-inverse of the Vandermonde
    matrix loses up to cond · ε (5e-10 relative at order 10), and by how much depends on the machine's
    LAPACK; these weights are the same to the bit everywhere.
    """
    n = order + 1
    sums = [sum((-j) ** k for j in range(window)) for k in range(2 * order + 1)]
    aug = [[Fraction(sums[r + c]) for c in range(n)] + [Fraction(int(r == c)) for c in range(n)]
           for r in range(n)]
    for c in range(n):  # Gauss-Jordan on [N | I]; N is positive definite, so no pivot is zero
        pivot = aug[c][c]
        aug[c] = [v / pivot for v in aug[c]]
        for r in range(n):
            if r != c and aug[r][c] != 0:
                f = aug[r][c]
                aug[r] = [a - f * b for a, b in zip(aug[r], aug[c], strict=True)]
    out = []
    for d in range(min(order, 2) + 1):
        row = aug[d][n:]
        den = math.lcm(*(v.denominator for v in row))
        num = [v.numerator * (den // v.denominator) * math.factorial(d) for v in row]
        weights = np.array([sum(c * (-j) ** i for i, c in enumerate(num)) / den for j in range(window)])
        weights.flags.writeable = False  # cached: shared by every caller
        out.append(weights)
    return tuple(out)


def sg_reference(x: np.ndarray, h0: float, window: int = DEFAULT_WINDOW, order: int = DEFAULT_ORDER,
                 q0: float | None = None) -> FilterOutput:
    """Fit the polynomial at every tick (the specification of :func:`sg`).

    Parameters
    ----------
    x, h0, window, order, q0
        As :func:`sg`.
    """
    x, h0, q0 = as_input(x, h0, q0)
    window, order = _check(window, order)
    V, span = _basis(window, order)
    T = span * h0
    n = x.shape[0]
    q, qd, qdd = np.zeros(n), np.zeros(n), np.zeros(n)
    for k in range(n):
        recent = np.array([x[k - j] if k - j >= 0 else q0 for j in range(window)])  # newest first
        c = np.linalg.lstsq(V, recent, rcond=None)[0]
        q[k] = c[0]
        if order >= 1:
            qd[k] = c[1] / T
        if order >= 2:
            qdd[k] = 2.0 * c[2] / T**2
    return FilterOutput(q, qd, qdd)


def sg(x: np.ndarray, h0: float, window: int = DEFAULT_WINDOW, order: int = DEFAULT_ORDER,
       q0: float | None = None) -> FilterOutput:
    """Run the causal Savitzky–Golay differentiator over a setpoint sampled at period ``h0``.

    Parameters
    ----------
    x, h0
        See :mod:`mcs_replay.filters`.
    window : int
        The number of samples fitted, the newest included; >= order + 1; default 25.
    order : int
        The degree of the fitted polynomial, 0 to 10; default 2.
    q0 : float, optional
        The value of the samples before the first tick; default ``x[0]``.

    Returns
    -------
    FilterOutput
        The fit's value and derivatives at the newest sample (module docstring).

    Raises
    ------
    FilterParameterError
        If ``window`` or ``order`` is not a whole number, ``order`` is outside
        0 to 10 or ``window <= order``.
    """
    x, h0, q0 = as_input(x, h0, q0)
    window, order = _check(window, order)
    W = sg_coefficients(window, order, h0)
    padded = np.concatenate((np.full(window - 1, q0), x))
    out = [np.convolve(padded, W[d], mode="valid") if d <= order else np.zeros(x.shape[0]) for d in range(3)]
    return FilterOutput(*out)


def _resolve(h0: float, window: int = DEFAULT_WINDOW, order: int = DEFAULT_ORDER) -> dict[str, float]:
    window, order = _check(window, order)
    W = sg_coefficients(window, order, h0)
    gains = np.sqrt(np.sum(W * W, axis=1))
    return {"window": float(window), "order": float(order), "span": (window - 1) * h0,
            "noise_gain_q": float(gains[0]), "noise_gain_qd": float(gains[1]),
            "noise_gain_qdd": float(gains[2])}


def _linear(h0: float, q0: float, window: int = DEFAULT_WINDOW, order: int = DEFAULT_ORDER) -> LinearForm:
    window, order = _check(window, order)
    W = sg_coefficients(window, order, h0)
    m = window - 1  # state (x[k-1], ..., x[k-window+1]): the window's past samples
    A = np.eye(m, k=-1)
    B = np.zeros(m)
    if m:
        B[0] = 1.0
    return LinearForm(A=A, B=B, C=W[:, 1:].copy(), D=W[:, 0].copy(), s0=np.full(m, float(q0)))


FILTER = FilterDef(
    name="sg",
    func=sg,
    params=(
        Param("window", "samples fitted, the newest included (>= order + 1)", default=DEFAULT_WINDOW,
              parse=parse_int),
        Param("order", f"degree of the fitted polynomial, 0 to {MAX_ORDER}", default=DEFAULT_ORDER,
              parse=parse_int),
    ),
    resolve=_resolve,
    summary="causal Savitzky–Golay: least-squares polynomial over the last samples, at the newest",
    reference=("Savitzky & Golay, Anal. Chem. 36(8), 1964; one-sided end-point form: "
               "Gorry, Anal. Chem. 62(6), 1990"),
    linear=_linear,
)
