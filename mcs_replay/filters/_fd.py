"""Filtered derivative: the reference path of the paper's conventional controller.

Eq. (23) of Toksöz et al. (IEEE RA-L 2022) differentiates through
``s/(1 + τ1 s)`` and feeds the setpoint's second derivative forward through
``s²/(1 + τ2 s)``. Here both act on the setpoint alone (the reference path):

    q = x,   Q̇(s) = s/(1 + τ1 s) X(s),   Q̈(s) = s²/(1 + τ2 s) X(s).

Discretization: backward Euler, ``s -> (1 - z⁻¹)/h0``, the usual choice for a
derivative filter in a digital PID because its pole ``τ/(τ + h0)`` lies in
[0, 1) for every τ ≥ 0 (Tustin's pole goes negative and rings when τ < h0/2,
which Table II's τ2 = 1.4e-4 s at h0 = 0.01 s is). The difference equations::

    qd[k]  = (τ1 qd[k-1]  + x[k] - x[k-1]) / (τ1 + h0)
    qdd[k] = (τ2 qdd[k-1] + (x[k] - 2 x[k-1] + x[k-2]) / h0) / (τ2 + h0)

With τ = 0 they are the backward differences of :func:`~mcs_replay.filters.bd`. The fast path is
a compiled loop of the same two recurrences (``scipy.signal.lfilter`` gives the
same numbers but costs a second to import; the benchmark compares them).
"""

from __future__ import annotations

import numpy as np

from ._base import FilterDef, FilterOutput, LinearForm, Param, as_input, check_limit
from ._jit import jit_kernel

__all__ = ["DEFAULT_TAU", "DEFAULT_TAU2", "FILTER", "fd", "fd_reference"]

DEFAULT_TAU = 0.02
"""τ1, s: Table II, inner (attitude) loop of the conventional controller."""
DEFAULT_TAU2 = 0.99
"""τ2, s: Table II, inner (attitude) loop of the conventional controller."""


def _check(tau: float, tau2: float) -> tuple[float, float]:
    what = "a time constant >= 0 s"
    return check_limit("tau", tau, what, zero_ok=True), check_limit("tau2", tau2, what, zero_ok=True)


def fd_reference(x: np.ndarray, h0: float, tau: float = DEFAULT_TAU, tau2: float = DEFAULT_TAU2,
                 q0: float | None = None) -> FilterOutput:
    """The filtered derivatives, one sample at a time (the specification of :func:`fd`).

    Parameters
    ----------
    x, h0, tau, tau2, q0
        As :func:`fd`.
    """
    x, h0, q0 = as_input(x, h0, q0)
    tau, tau2 = _check(tau, tau2)
    n = x.shape[0]
    q, qd, qdd = np.empty(n), np.empty(n), np.empty(n)
    x1 = x2 = q0
    d = dd = 0.0
    for k in range(n):
        d = (tau * d + (x[k] - x1)) / (tau + h0)
        dd = (tau2 * dd + (x[k] - 2.0 * x1 + x2) / h0) / (tau2 + h0)
        q[k], qd[k], qdd[k] = x[k], d, dd
        x2, x1 = x1, x[k]
    return FilterOutput(q, qd, qdd)


def fd(x: np.ndarray, h0: float, tau: float = DEFAULT_TAU, tau2: float = DEFAULT_TAU2,
       q0: float | None = None) -> FilterOutput:
    """Filtered derivative and filtered feed-forward of the setpoint (eq. 23's reference path).

    Parameters
    ----------
    x, h0
        See :mod:`mcs_replay.filters`.
    tau : float
        τ1 of the derivative filter s/(1 + τ1 s), s; default 0.02 (Table II, inner loop).
    tau2 : float
        τ2 of the feed-forward filter s²/(1 + τ2 s), s; default 0.99 (Table II, inner loop).
    q0
        As :func:`~mcs_replay.filters.bd` (both filters start at rest there).

    Returns
    -------
    FilterOutput
        ``q = x``; ``qd`` and ``qdd`` by the difference equations of the module docstring.
    """
    x, h0, q0 = as_input(x, h0, q0)
    tau, tau2 = _check(tau, tau2)
    n = x.shape[0]
    q, qd, qdd = x.copy(), np.empty(n), np.empty(n)
    _fd_kernel(x, q0, h0, tau, tau2, qd, qdd)
    return FilterOutput(q, qd, qdd)


@jit_kernel(plain_work=lambda x, *_: x.shape[0])
def _fd_kernel(x, q0, h0, tau, tau2, qd, qdd):  # pragma: no cover - compiled
    x1 = q0
    x2 = q0
    d = 0.0
    dd = 0.0
    for k in range(x.shape[0]):
        d = (tau * d + (x[k] - x1)) / (tau + h0)
        dd = (tau2 * dd + (x[k] - 2.0 * x1 + x2) / h0) / (tau2 + h0)
        qd[k] = d
        qdd[k] = dd
        x2 = x1
        x1 = x[k]


def _resolve(h0: float, tau: float = DEFAULT_TAU, tau2: float = DEFAULT_TAU2) -> dict[str, float]:
    tau, tau2 = _check(tau, tau2)
    return {"tau": tau, "tau2": tau2, "pole": tau / (tau + h0), "pole2": tau2 / (tau2 + h0)}


def _linear(h0: float, q0: float, tau: float = DEFAULT_TAU, tau2: float = DEFAULT_TAU2) -> LinearForm:
    tau, tau2 = _check(tau, tau2)
    g1, g2 = 1.0 / (tau + h0), 1.0 / (h0 * (tau2 + h0))
    # state (x[k-1], x[k-2], qd[k-1], qdd[k-1])
    A = np.array([
        [0.0, 0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0, 0.0],
        [-g1, 0.0, tau * g1, 0.0],
        [-2.0 * g2, g2, 0.0, tau2 / (tau2 + h0)],
    ])
    B = np.array([1.0, 0.0, g1, g2])
    return LinearForm(A=A, B=B, C=np.array([np.zeros(4), A[2], A[3]]), D=np.array([1.0, g1, g2]),
                      s0=np.array([float(q0), float(q0), 0.0, 0.0]))


FILTER = FilterDef(
    name="fd",
    func=fd,
    params=(
        Param("tau", "τ1 of the derivative filter s/(1 + τ1 s), s", default=DEFAULT_TAU),
        Param("tau2", "τ2 of the feed-forward filter s²/(1 + τ2 s), s", default=DEFAULT_TAU2),
    ),
    resolve=_resolve,
    summary="filtered derivative s/(1+τ1 s) and feed-forward s²/(1+τ2 s) (eq. 23), backward Euler",
    reference=("Toksöz et al., IEEE RA-L 2022, eq. (23); "
               "Åström & Hägglund, Advanced PID Control (2006), Sec. 13.3"),
    linear=_linear,
)
