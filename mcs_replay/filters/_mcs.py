"""The Modified Cubic Spline (MCS) online trajectory generator.

Toksöz, Efe and Gazi, "Online and Real-Time Trajectory Generation Method for
Unforeseen Events Using a Modified Spline Approach", IEEE Robotics and
Automation Letters 8(1), 2023 (published online November 2022),
doi:10.1109/LRA.2022.3224658 -- Section II and Algorithm 1.

At every tick the generator fits a cubic from its own last position and
velocity ``(q[k], qd[k])`` to the newest setpoint ``x[k+1]`` over a horizon
``h`` longer than the tick period ``h0``, and evaluates the cubic and its
analytic derivatives one tick ahead. :func:`mcs_reference` is Algorithm 1
written out line by line; it is the specification. :func:`mcs` is the same
recursion reduced to its two-state linear form and compiled; a test holds the
two equal.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from ..exceptions import FilterParameterError, McsReplayWarning, UnstableFilterError
from ._base import FilterDef, FilterOutput, LinearForm, Param, as_input, check_limit, parse_float
from ._jit import jit_kernel

__all__ = [
    "D1",
    "D2",
    "FILTER",
    "mcs",
    "mcs_coefficients",
    "mcs_poles",
    "mcs_reference",
    "resolve_ratio",
]

D1 = 0.5 - math.sqrt(3.0) / 6.0
"""h0/h of Lemma 2: q̇ is the difference quotient (x - q)/h (≈ 0.2113)."""

D2 = 5.0 / 12.0
"""h0/h of Lemma 3: q̈ is the difference quotient of q̇ (≈ 0.4167)."""

DEFAULT_RATIO = D1
_NAMED_RATIOS = {"d1": D1, "d2": D2}


def _parse_ratio(text: str) -> float:
    named = _NAMED_RATIOS.get(text.strip().lower())
    return named if named is not None else parse_float(text)


def resolve_ratio(h0: float, ratio: float | str | None = None, h: float | None = None) -> float:
    """Return the ratio h0/h from whichever of ``ratio`` and ``h`` is given.

    Parameters
    ----------
    h0 : float
        The tick period, s.
    ratio : float or {"d1", "d2"}, optional
        h0/h directly, or the name of one of the paper's optima.
    h : float, optional
        The spline horizon, s.

    Raises
    ------
    FilterParameterError
        If both are given or ``h`` is not positive.
    UnstableFilterError
        If the ratio is outside (0, 1): the message gives the pole magnitude.
    """
    if ratio is not None and h is not None:
        raise FilterParameterError("give either ratio or h, not both")
    if h is not None:
        r = h0 / check_limit("h", h, "a positive number of seconds")
    elif ratio is None:
        r = DEFAULT_RATIO
    elif isinstance(ratio, str):
        r = _parse_ratio(ratio)
    else:
        r = float(ratio)
    if not math.isfinite(r):
        raise FilterParameterError(f"ratio must be finite, got {r!r}")
    if not 0.0 < r < 1.0:
        mag = float(np.max(np.abs(mcs_poles(r))))
        raise UnstableFilterError(
            f"ratio h0/h = {r:.6g} is outside (0, 1): the filter's largest pole has magnitude "
            f"{mag:.6g}, so it {'diverges' if mag > 1.0 else 'does not converge'}; "
            "use 0 < ratio < 1 (the paper's optima: d1 = 0.2113, d2 = 0.4167)"
        )
    if r > 0.5:
        warnings.warn(
            f"mcs ratio h0/h = {r:.4g} > 0.5: the second derivative changes sign "
            "(Lemma 3's remark); q̈ is not a usable acceleration",
            McsReplayWarning,
            stacklevel=3,
        )
    return r


def mcs_coefficients(ratio: float, h0: float) -> tuple[float, float, float, float, float, float]:
    """Return the six coefficients of the two-state form of Algorithm 1.

    With ``e = x[k+1] - q[k]`` and ``v = qd[k]``::

        q[k+1]   = q[k] + a1*e + a2*v        (a1 = λ1 of Lemma 1, a2 = λ2)
        qd[k+1]  =        b1*e + b2*v        (eq. 18)
        qdd[k+1] =        c1*e + c2*v        (eq. 21)

    Parameters
    ----------
    ratio : float
        h0/h.
    h0 : float
        The tick period, s.

    Returns
    -------
    tuple of float
        ``(a1, a2, b1, b2, c1, c2)``.
    """
    r = ratio
    h = h0 / r
    a1 = 3.0 * r * r - 2.0 * r * r * r
    a2 = h0 * (1.0 - r) * (1.0 - 2.0 * r)
    g = 6.0 * r * (1.0 - r)
    b1 = g / h
    b2 = 1.0 - g
    c1 = (6.0 - 12.0 * r) / (h * h)
    c2 = -(6.0 - 12.0 * r) / h
    return a1, a2, b1, b2, c1, c2


def mcs_poles(ratio: float, h0: float = 1.0) -> np.ndarray:
    """Return the two poles of the MCS recursion (they depend on ``ratio`` only).

    The state ``(q, qd)`` evolves as ``s[k+1] = A s[k] + B x[k+1]`` with
    ``A = [[1 - a1, a2], [-b1, b2]]``; the poles are the eigenvalues of A.

    Parameters
    ----------
    ratio : float
        h0/h (any real number: outside (0, 1) the filter is not stable).
    h0 : float
        The tick period, s; it scales the state but not the poles.

    Returns
    -------
    numpy.ndarray
        Shape (2,), complex128.
    """
    r = float(ratio)
    if r == 0.0:
        return np.array([1.0 + 0j, 1.0 + 0j])
    a1, a2, b1, b2, _, _ = mcs_coefficients(r, h0)
    return np.linalg.eigvals(np.array([[1.0 - a1, a2], [-b1, b2]])).astype(np.complex128)


def mcs_reference(x: np.ndarray, h0: float, ratio: float | str | None = None,
                  h: float | None = None, q0: float | None = None) -> FilterOutput:
    """Algorithm 1 of the paper, line by line, one sample at a time (the specification of :func:`mcs`).

    Parameters
    ----------
    x, h0, ratio, h, q0
        As :func:`mcs` (``x`` is the paper's x^d).
    """
    x, h0, q0 = as_input(x, h0, q0)
    h = h0 / resolve_ratio(h0, ratio, h)
    n = x.shape[0]
    q = [0.0] * n
    q_dot = [0.0] * n
    q_dot_dot = [0.0] * n
    q[0] = q0  # initialization: q[0] <- x[0] (value of the measured state), q_dot[0] <- 0
    for k in range(n - 1):
        xd = float(x[k + 1])  # 1: read the external reference x^d[k+1]
        alpha = -2.0 / h**3 * (xd - q[k]) + 2.0 / h**2 * q_dot[k]  # 2
        beta = 3.0 / h**2 * (xd - q[k]) - 3.0 / h * q_dot[k]  # 3
        gamma = q_dot[k]  # 4
        delta = q[k]  # 5
        q[k + 1] = alpha * h0**3 + beta * h0**2 + gamma * h0 + delta  # 6
        q_dot[k + 1] = 3.0 * alpha * h0**2 + 2.0 * beta * h0 + gamma  # 7
        q_dot_dot[k + 1] = 6.0 * alpha * h0 + 2.0 * beta  # 8
    return FilterOutput(np.array(q), np.array(q_dot), np.array(q_dot_dot))


@jit_kernel(plain_work=lambda x, *_: x.shape[0])
def _mcs_kernel(x, q0, a1, a2, b1, b2, c1, c2, q, qd, qdd):  # pragma: no cover - compiled
    qk = q0
    vk = 0.0
    q[0] = q0
    qd[0] = 0.0
    qdd[0] = 0.0
    for k in range(1, x.shape[0]):
        e = x[k] - qk
        qn = qk + a1 * e + a2 * vk
        vn = b1 * e + b2 * vk
        qdd[k] = c1 * e + c2 * vk
        q[k] = qn
        qd[k] = vn
        qk = qn
        vk = vn


def mcs(x: np.ndarray, h0: float, ratio: float | str | None = None, h: float | None = None,
        q0: float | None = None) -> FilterOutput:
    """Run the Modified Cubic Spline generator over a setpoint sampled at period ``h0``.

    Parameters
    ----------
    x, h0
        See :mod:`mcs_replay.filters`.
    ratio : float or {"d1", "d2"}, optional
        h0/h, in (0, 1); ``"d1"`` = 1/2 - √3/6 (Lemma 2), ``"d2"`` = 5/12
        (Lemma 3). Default d1. Smaller ratios smooth more; above 0.5 q̈ changes sign.
    h : float, optional
        The spline horizon in seconds, instead of ``ratio``.
    q0 : float, optional
        q[0], the measured state at the first tick; default ``x[0]``.
        q̇[0] = q̈[0] = 0. At tick k+1 the generator reads ``x[k+1]`` and
        outputs q, q̇, q̈ of tick k+1 (no added delay).

    Returns
    -------
    FilterOutput
        See :mod:`mcs_replay.filters`.

    Raises
    ------
    UnstableFilterError
        If the ratio is outside (0, 1).
    """
    x, h0, q0 = as_input(x, h0, q0)
    r = resolve_ratio(h0, ratio, h)
    n = x.shape[0]
    q = np.empty(n)
    qd = np.empty(n)
    qdd = np.empty(n)
    _mcs_kernel(x, q0, *mcs_coefficients(r, h0), q, qd, qdd)
    return FilterOutput(q, qd, qdd)


def _resolve(h0: float, ratio: float | str | None = None, h: float | None = None) -> dict[str, float]:
    r = resolve_ratio(h0, ratio, h)
    poles = np.abs(mcs_poles(r))
    return {"ratio": r, "h": h0 / r, "lambda1": 3 * r * r - 2 * r**3,
            "max_pole": float(poles.max())}


def _linear(h0: float, q0: float, ratio: float | str | None = None,
            h: float | None = None) -> LinearForm:
    a1, a2, b1, b2, c1, c2 = mcs_coefficients(resolve_ratio(h0, ratio, h), h0)
    A = np.array([[1.0 - a1, a2], [-b1, b2]])
    return LinearForm(A=A, B=np.array([a1, b1]), C=np.array([A[0], A[1], [-c1, c2]]),
                      D=np.array([a1, b1, c1]), s0=np.array([float(q0), 0.0]), reads_first=False,
                      y0=np.array([float(q0), 0.0, 0.0]))


FILTER = FilterDef(
    name="mcs",
    func=mcs,
    params=(
        Param("ratio", "h0/h in (0, 1), or d1 (= 1/2 - √3/6, Lemma 2) or d2 (= 5/12, Lemma 3)",
              default=DEFAULT_RATIO, parse=_parse_ratio, per_tick=True),
        Param("h", "the spline horizon, s (instead of ratio): the same filter at every tick rate",
              instead_of="ratio"),
    ),
    resolve=_resolve,
    summary="Modified Cubic Spline online trajectory generator (Algorithm 1)",
    reference="Toksöz, Efe, Gazi, IEEE RA-L 2022, doi:10.1109/LRA.2022.3224658, Sec. II, Alg. 1",
    linear=_linear,
)
