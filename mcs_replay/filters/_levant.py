"""Levant's robust exact differentiator of second order, discretized by explicit Euler.

A. Levant, "Higher-order sliding modes, differentiation and output-feedback
control", International Journal of Control 76(9/10), 924-941, 2003. For an
input whose second derivative has Lipschitz constant L (|x⁽³⁾| <= L), the
second-order differentiator with Levant's gains λ0, λ1, λ2 = 1.1, 1.5, 2 is

    v0  = -λ2 L^(1/3) |z0 - x|^(2/3) sign(z0 - x) + z1,      ż0 = v0
    v1  = -λ1 L^(1/2) |z1 - v0|^(1/2) sign(z1 - v0) + z2,    ż1 = v1
    ż2  = -λ0 L sign(z2 - v1)

and converges in finite time to z0 = x, z1 = ẋ, z2 = ẍ. Outputs q = z0,
q̇ = z1, q̈ = z2.

Discretization: explicit Euler in ``substeps`` equal steps δ = h0/substeps per
tick. Between ticks the input is the straight line from x[k-1] to x[k] (known
at tick k, so causal), evaluated at each step's start; the output at tick k is
the state after the period that ends there. With ``substeps = 1`` this is
Levant's sampled differentiator (the state at tick k is then computed from
x[k-1] and earlier). Its accuracy after convergence is |z_i - x⁽ⁱ⁾| <= μ_i L δ^(3-i)
(Levant 2003, discrete sampling) and its Euler bias on curved signals is of order δ;
the default of 10 substeps cuts both tenfold at ten times the arithmetic of
one step a tick. Measured at 100 Hz on sin 5t with L = 1000: max |q̈ - ẍ| is 25
(as large as ẍ itself) with 1 substep, 4.1 with 10. The state starts at rest:
z0 = q0, z1 = z2 = 0, and the input before tick 0 is q0.

:func:`levant_reference` is the recursion one step at a time in Python (the
specification); :func:`levant` is the same loop compiled.
"""

from __future__ import annotations

import math

import numpy as np

from ..exceptions import FilterParameterError
from ._base import FilterDef, FilterOutput, Param, as_input, check_limit, check_whole, parse_int
from ._jit import jit_kernel

__all__ = ["DEFAULT_L", "DEFAULT_SUBSTEPS", "FILTER", "LAMBDAS", "levant", "levant_reference"]

LAMBDAS = (1.1, 1.5, 2.0)
"""λ0, λ1, λ2: Levant's (2003) gains for the second-order differentiator."""
DEFAULT_L = 1000.0
"""L, unit/s³: covers sinusoids of amplitude 1 up to 10 rad/s (|x⁽³⁾| = Aω³); a unit step settles in
≈ 3.7 (1/L)^(1/3) = 0.37 s (measured; the time scales as (A/L)^(1/3) by homogeneity)."""
DEFAULT_SUBSTEPS = 10
"""Euler steps per tick (module docstring)."""


def _check(L: float, substeps: int) -> tuple[float, int]:
    L = check_limit("L", L, "a Lipschitz bound > 0 (unit/s³) on the setpoint's second derivative")
    s = check_whole("substeps", substeps, minimum=1)
    if s > 10_000:
        raise FilterParameterError(f"substeps = {s} is more than 10000 Euler steps a tick")
    return L, s


def _gains(L: float) -> tuple[float, float, float]:
    l0, l1, l2 = LAMBDAS
    return l2 * L ** (1.0 / 3.0), l1 * math.sqrt(L), l0 * L


def _sign(v: float) -> float:
    return 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)


def levant_reference(x: np.ndarray, h0: float, L: float = DEFAULT_L, substeps: int = DEFAULT_SUBSTEPS,
                     q0: float | None = None) -> FilterOutput:
    """The discretized differentiator, one Euler step at a time (the specification of :func:`levant`).

    Parameters
    ----------
    x, h0, L, substeps, q0
        As :func:`levant`.
    """
    x, h0, q0 = as_input(x, h0, q0)
    L, substeps = _check(L, substeps)
    k2, k1, k0 = _gains(L)
    dt = h0 / substeps
    n = x.shape[0]
    q, qd, qdd = np.empty(n), np.empty(n), np.empty(n)
    z0, z1, z2 = q0, 0.0, 0.0
    x_prev = q0
    for k in range(n):
        slope = (float(x[k]) - x_prev) / substeps
        for i in range(substeps):
            f = x_prev + slope * i  # the line from x[k-1] to x[k] at this step's start
            e0 = z0 - f
            v0 = -k2 * abs(e0) ** (2.0 / 3.0) * _sign(e0) + z1
            e1 = z1 - v0
            v1 = -k1 * math.sqrt(abs(e1)) * _sign(e1) + z2
            v2 = -k0 * _sign(z2 - v1)
            z0 = z0 + dt * v0
            z1 = z1 + dt * v1
            z2 = z2 + dt * v2
        q[k], qd[k], qdd[k] = z0, z1, z2
        x_prev = float(x[k])
    return FilterOutput(q, qd, qdd)


@jit_kernel(plain_work=lambda x, q0, dt, substeps, *_: x.shape[0] * substeps)
def _levant_kernel(x, q0, dt, substeps, k2, k1, k0, q, qd, qdd):  # pragma: no cover - compiled
    z0 = q0
    z1 = 0.0
    z2 = 0.0
    x_prev = q0
    for k in range(x.shape[0]):
        slope = (x[k] - x_prev) / substeps
        for i in range(substeps):
            f = x_prev + slope * i
            e0 = z0 - f
            s0 = 1.0 if e0 > 0.0 else (-1.0 if e0 < 0.0 else 0.0)
            v0 = -k2 * abs(e0) ** (2.0 / 3.0) * s0 + z1
            e1 = z1 - v0
            s1 = 1.0 if e1 > 0.0 else (-1.0 if e1 < 0.0 else 0.0)
            v1 = -k1 * math.sqrt(abs(e1)) * s1 + z2
            e2 = z2 - v1
            s2 = 1.0 if e2 > 0.0 else (-1.0 if e2 < 0.0 else 0.0)
            v2 = -k0 * s2
            z0 = z0 + dt * v0
            z1 = z1 + dt * v1
            z2 = z2 + dt * v2
        q[k] = z0
        qd[k] = z1
        qdd[k] = z2
        x_prev = x[k]


def levant(x: np.ndarray, h0: float, L: float = DEFAULT_L, substeps: int = DEFAULT_SUBSTEPS,
           q0: float | None = None) -> FilterOutput:
    """Run Levant's second-order robust exact differentiator over a setpoint sampled at ``h0``.

    Parameters
    ----------
    x, h0
        See :mod:`mcs_replay.filters`.
    L : float
        The Lipschitz constant of the setpoint's second derivative (a bound on
        |x⁽³⁾|), unit/s³; default 1000. Convergence after a step of size A takes
        about 3.7 (A/L)^(1/3) s; the residual chattering grows with L.
    substeps : int
        Explicit Euler steps per tick, >= 1; default 10 (module docstring).
    q0 : float, optional
        The state starts at rest at z0 = q0, and the input before tick 0 is q0;
        default ``x[0]``.

    Returns
    -------
    FilterOutput
        ``q = z0``, ``qd = z1``, ``qdd = z2``, by explicit Euler (module docstring).

    Raises
    ------
    FilterParameterError
        If ``L`` is not positive or ``substeps`` is not a whole number from 1 to 10000.
    """
    x, h0, q0 = as_input(x, h0, q0)
    L, substeps = _check(L, substeps)
    n = x.shape[0]
    q, qd, qdd = np.empty(n), np.empty(n), np.empty(n)
    _levant_kernel(x, q0, h0 / substeps, substeps, *_gains(L), q, qd, qdd)
    return FilterOutput(q, qd, qdd)


def _resolve(h0: float, L: float = DEFAULT_L, substeps: int = DEFAULT_SUBSTEPS) -> dict[str, float]:
    L, substeps = _check(L, substeps)
    k2, k1, k0 = _gains(L)
    dt = h0 / substeps
    return {"L": L, "substeps": float(substeps), "dt": dt, "k0": k0, "k1": k1, "k2": k2}


FILTER = FilterDef(
    name="levant",
    func=levant,
    params=(
        Param("L", "Lipschitz constant of the setpoint's second derivative (|x'''| <= L), unit/s³",
              default=DEFAULT_L),
        Param("substeps", "explicit Euler steps per tick (>= 1)", default=DEFAULT_SUBSTEPS, parse=parse_int),
    ),
    resolve=_resolve,
    summary="Levant's second-order robust exact differentiator (sliding modes), explicit Euler with substeps",
    reference=("Levant, 'Higher-order sliding modes, differentiation and output-feedback control', "
               "Int. J. Control 76(9/10), 2003"),
)
