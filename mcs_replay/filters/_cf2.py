"""The second-order command filter of command-filtered backstepping.

Farrell, Polycarpou, Sharma and Dong, "Command filtered backstepping", IEEE
Transactions on Automatic Control 54(6), 1391-1395, 2009 (the MCS paper's
ref. [12]): the setpoint drives a second-order low-pass whose states are the
filtered command and its derivative,

    q̈ = -2 ζ ωn q̇ - ωn² (q - x),       outputs q, q̇, q̈.

Discretization: exact, for the input held between ticks in one of two ways
(parameter ``hold``). At tick k the filter reads x[k] and advances its state
(q, q̇) over the period that ends at tick k with the matrix exponential
Φ = exp(A h0) of the two-state system (``A = [[0, 1], [-ωn², -2ζωn]]``), in
closed form by :func:`cf2_transition` (no scipy). Then

    q̈[k] = -2 ζ ωn q̇[k] - ωn² (q[k] - x[k])     (the continuous equation at the tick).

``hold=0`` (default), zero-order hold: the input over the period is x[k]. With
e = q - x a constant input is a shift, so ``(q[k] - x[k], q̇[k]) = Φ (q[k-1] - x[k],
q̇[k-1])``. A step that reaches the filter at tick k0 gives q[k] = s((k - k0 + 1) h0),
s the continuous step response; a steady ramp lags by 2ζ/ωn - h0/2 (the held
sample is the newest one, half a period ahead of the ramp's mean over the
period), and its steps make q̈ a sawtooth.

``hold=1``, first-order hold: the input over the period is the line from
x[k-1] to x[k], slope r. Its forced response is (x - 2ζr/ωn, r), and the
deviation from it evolves by Φ. Exact for piecewise-linear setpoints: a steady
ramp lags by 2ζ/ωn exactly, with q̇ = r and q̈ = 0.

:func:`cf2_ramp_lag` gives the exact lag of either. :func:`cf2_reference` is the
recursion one sample at a time (the specification); :func:`cf2` is the same loop
compiled.
"""

from __future__ import annotations

import math

import numpy as np

from ..exceptions import FilterParameterError, UnstableFilterError
from ._base import FilterDef, FilterOutput, LinearForm, Param, as_input, check_limit
from ._jit import jit_kernel

__all__ = ["DEFAULT_WN", "DEFAULT_ZETA", "FILTER", "cf2", "cf2_ramp_lag", "cf2_reference", "cf2_transition"]

DEFAULT_WN = 20.0
"""ωn, rad/s (≈ 3.2 Hz): passes a pilot's or planner's setpoint band, settles a step in ≈ 0.22 s (2 %),
and stays far below the tick rate (ωn h0 = 0.2 at 100 Hz, 0.1 at 200 Hz)."""
DEFAULT_ZETA = 0.9
"""ζ: just under critical damping, 0.15 % overshoot, a steady ramp lag 2ζ/ωn = 90 ms with ωn = 20 rad/s."""


_HOLDS = {"0": 0, "1": 1, "zoh": 0, "foh": 1}


def _hold(value: int | float | str) -> int:
    if isinstance(value, str):
        found = _HOLDS.get(value.strip().lower())
        if found is not None:
            return found
    elif isinstance(value, (int, float, np.integer, np.floating)) and float(value) in (0.0, 1.0):
        return int(value)
    raise FilterParameterError(f"hold must be 0 (zero-order, 'zoh') or 1 (first-order, 'foh'), got {value!r}")


def _check(wn: float, zeta: float) -> tuple[float, float]:
    wn, zeta = check_limit("wn", wn, "a natural frequency > 0 rad/s"), float(zeta)
    if not math.isfinite(zeta):
        raise FilterParameterError(f"zeta must be a finite damping ratio, got {zeta!r}")
    if zeta <= 0.0:
        raise UnstableFilterError(
            f"zeta = {zeta:.6g} <= 0: the filter's poles -ζωn ± ωn√(ζ²-1) are not in the left half plane, "
            f"so it {'oscillates forever' if zeta == 0.0 else 'diverges'}; use zeta > 0 (e.g. 0.7 to 1)"
        )
    return wn, zeta


def cf2_transition(wn: float, zeta: float, h0: float) -> np.ndarray:
    """Return Φ = exp(A h0) for ``A = [[0, 1], [-ωn², -2ζωn]]``, in closed form.

    For a 2 × 2 matrix M with half-trace s and ``Δ² = s² - det M``,
    ``exp(M) = e^s (cosh Δ · I + sinh Δ / Δ · (M - s I))`` (cos and sin for
    Δ² < 0, 1 and 1 for Δ = 0), which covers the under-, critically and
    over-damped cases without a matrix exponential routine.

    Parameters
    ----------
    wn : float
        ωn, rad/s, > 0.
    zeta : float
        ζ, > 0.
    h0 : float
        The tick period, s.

    Returns
    -------
    numpy.ndarray
        Shape (2, 2): the state transition of (q - x, q̇) over one tick.
    """
    s = -zeta * wn * h0
    d2 = (wn * h0) ** 2 * (zeta * zeta - 1.0)
    if d2 > 0.0:
        r = math.sqrt(d2)
        if r < 1.0:
            es = math.exp(s)
            c, sh = es * math.cosh(r), es * math.sinh(r) / r
        else:  # e^s cosh r with r close to -s: add the exponents before exponentiating
            ep, em = math.exp(s + r), math.exp(s - r)
            c, sh = 0.5 * (ep + em), 0.5 * (ep - em) / r
    elif d2 < 0.0:
        r = math.sqrt(-d2)
        es = math.exp(s)
        c, sh = es * math.cos(r), es * math.sin(r) / r
    else:
        c = sh = math.exp(s)
    m_s = np.array([[-s, h0], [-wn * wn * h0, s]])  # M - s I with M = A h0 (trace 2s)
    return c * np.eye(2) + sh * m_s


def cf2_ramp_lag(wn: float, zeta: float, h0: float, hold: int | str = 0) -> float:
    """The exact steady lag of this discretization behind a ramp, s.

    Driven by ``x[k] = a k h0``, ``x[k] - q[k]`` tends to ``a`` times this
    value. It is ``h0 Σ j g[j]`` with ``g`` the impulse response from x to q,
    i.e. ``h0 C₀ (I - A)⁻² B`` for the linear form (A, B, C, D) of the filter.
    With the first-order hold it is 2ζ/ωn exactly; with the zero-order hold
    2ζ/ωn - h0/2 up to terms of order (ωn h0)³ h0, because the held sample is
    the newest one, half a period ahead of the ramp's mean over the period.

    Parameters
    ----------
    wn : float
        ωn, rad/s.
    zeta : float
        ζ.
    h0 : float
        The tick period, s.
    hold : {0, 1, "zoh", "foh"}
        The input hold (see :func:`cf2`).

    Returns
    -------
    float
        The lag in seconds.
    """
    form = _linear(h0, 0.0, wn, zeta, hold)
    inv = np.linalg.inv(np.eye(form.order) - form.A)
    return float(h0 * (form.C[0] @ inv @ inv @ form.B))


def cf2_reference(x: np.ndarray, h0: float, wn: float = DEFAULT_WN, zeta: float = DEFAULT_ZETA,
                  hold: int | str = 0, q0: float | None = None) -> FilterOutput:
    """The command filter, one sample at a time (the specification of :func:`cf2`).

    Parameters
    ----------
    x, h0, wn, zeta, hold, q0
        As :func:`cf2`.
    """
    x, h0, q0 = as_input(x, h0, q0)
    wn, zeta = _check(wn, zeta)
    foh = _hold(hold) == 1
    phi = cf2_transition(wn, zeta, h0)
    lag = 2.0 * zeta / wn
    n = x.shape[0]
    q, qd, qdd = np.empty(n), np.empty(n), np.empty(n)
    pos, vel, x_prev = q0, 0.0, q0
    for k in range(n):
        # the input over the period ending at tick k: u(τ) = x_prev + r τ (r = 0 for the zero-order hold),
        # whose forced response is (u - lag r, r); the deviation from it evolves by Φ
        r = (x[k] - x_prev) / h0 if foh else 0.0
        e0 = pos - x_prev + lag * r if foh else pos - x[k]
        e1 = vel - r
        e0, e1 = phi[0, 0] * e0 + phi[0, 1] * e1, phi[1, 0] * e0 + phi[1, 1] * e1
        pos = x[k] - lag * r + e0
        vel = r + e1
        q[k], qd[k] = pos, vel
        qdd[k] = -2.0 * zeta * wn * vel - wn * wn * (pos - x[k])
        x_prev = x[k]
    return FilterOutput(q, qd, qdd)


@jit_kernel(plain_work=lambda x, *_: x.shape[0])
def _cf2_kernel(x, q0, h0, foh, lag, p11, p12, p21, p22, c1, c2, q, qd, qdd):  # pragma: no cover - compiled
    pos = q0
    vel = 0.0
    x_prev = q0
    for k in range(x.shape[0]):
        xk = x[k]
        if foh:
            r = (xk - x_prev) / h0
            e0 = pos - x_prev + lag * r
        else:
            r = 0.0
            e0 = pos - xk
        e1 = vel - r
        f0 = p11 * e0 + p12 * e1
        f1 = p21 * e0 + p22 * e1
        pos = xk - lag * r + f0
        vel = r + f1
        q[k] = pos
        qd[k] = vel
        qdd[k] = c1 * vel - c2 * (pos - xk)
        x_prev = xk


def cf2(x: np.ndarray, h0: float, wn: float = DEFAULT_WN, zeta: float = DEFAULT_ZETA,
        hold: int | str = 0, q0: float | None = None) -> FilterOutput:
    """Run the second-order command filter of Farrell et al. (2009) over a setpoint sampled at ``h0``.

    Parameters
    ----------
    x, h0
        See :mod:`mcs_replay.filters`.
    wn : float
        ωn, the natural frequency, rad/s; default 20.
    zeta : float
        ζ, the damping ratio, > 0; default 0.9.
    hold : {0, 1, "zoh", "foh"}
        How the input is held between ticks. 0 (default): zero-order, the
        newest sample held over the period that ends at its tick; exact for a
        setpoint that is itself sampled and held, but on a sampled ramp its
        steps make q̈ a sawtooth of amplitude about ωn² |Δx| / 2. 1: first-order, the
        straight line from the previous sample to the newest; exact for
        piecewise-linear setpoints (a ramp: lag exactly 2ζ/ωn, q̇ = slope, q̈ = 0).
    q0 : float, optional
        The filter starts at rest (q = q0, q̇ = 0) one period before tick 0
        (and, with ``hold=1``, the input was q0 there); default ``x[0]``.

    Returns
    -------
    FilterOutput
        The exact discretization under the chosen hold, the input read at its
        tick (module docstring).

    Raises
    ------
    FilterParameterError
        If ``wn`` is not positive or ``hold`` is not 0 or 1.
    UnstableFilterError
        If ``zeta <= 0``.
    """
    x, h0, q0 = as_input(x, h0, q0)
    wn, zeta = _check(wn, zeta)
    foh = _hold(hold) == 1
    phi = cf2_transition(wn, zeta, h0)
    n = x.shape[0]
    q, qd, qdd = np.empty(n), np.empty(n), np.empty(n)
    _cf2_kernel(x, q0, h0, foh, 2.0 * zeta / wn, phi[0, 0], phi[0, 1], phi[1, 0], phi[1, 1],
                -2.0 * zeta * wn, wn * wn, q, qd, qdd)
    return FilterOutput(q, qd, qdd)


def _resolve(h0: float, wn: float = DEFAULT_WN, zeta: float = DEFAULT_ZETA,
             hold: int | str = 0) -> dict[str, float]:
    wn, zeta = _check(wn, zeta)
    h = _hold(hold)
    poles = np.abs(np.linalg.eigvals(cf2_transition(wn, zeta, h0)))
    return {"wn": wn, "zeta": zeta, "hold": float(h), "ramp_lag": 2.0 * zeta / wn,
            "ramp_lag_discrete": cf2_ramp_lag(wn, zeta, h0, hold=h), "max_pole": float(poles.max())}


def _linear(h0: float, q0: float, wn: float = DEFAULT_WN, zeta: float = DEFAULT_ZETA,
            hold: int | str = 0) -> LinearForm:
    wn, zeta = _check(wn, zeta)
    p = cf2_transition(wn, zeta, h0)
    c1, c2 = -2.0 * zeta * wn, wn * wn
    if _hold(hold) == 0:
        # state (q[k-1], q̇[k-1]); q[k] = Φ11 q + Φ12 v + (1 - Φ11) x, q̇[k] = Φ21 q + Φ22 v - Φ21 x
        A = p.copy()
        B = np.array([1.0 - p[0, 0], -p[1, 0]])
        C = np.array([A[0], A[1], c1 * A[1] - c2 * A[0]])
        D = np.array([B[0], B[1], c1 * B[1] - c2 * (B[0] - 1.0)])
        return LinearForm(A=A, B=B, C=C, D=D, s0=np.array([float(q0), 0.0]))
    # state (q[k-1], q̇[k-1], x[k-1]); the deviation e = E_s s + E_x x[k] before the period, Φ e after it
    lag = 2.0 * zeta / wn
    E_s = np.array([[1.0, 0.0, -1.0 - lag / h0], [0.0, 1.0, 1.0 / h0]])
    E_x = np.array([lag / h0, -1.0 / h0])
    Q_s = np.array([0.0, 0.0, lag / h0]) + p[0] @ E_s
    Q_x = 1.0 - lag / h0 + p[0] @ E_x
    V_s = np.array([0.0, 0.0, -1.0 / h0]) + p[1] @ E_s
    V_x = 1.0 / h0 + p[1] @ E_x
    A = np.array([Q_s, V_s, np.zeros(3)])
    B = np.array([Q_x, V_x, 1.0])
    C = np.array([Q_s, V_s, c1 * V_s - c2 * Q_s])
    D = np.array([Q_x, V_x, c1 * V_x - c2 * (Q_x - 1.0)])
    return LinearForm(A=A, B=B, C=C, D=D, s0=np.array([float(q0), 0.0, float(q0)]))


FILTER = FilterDef(
    name="cf2",
    func=cf2,
    params=(
        Param("wn", "ωn, the natural frequency, rad/s", default=DEFAULT_WN),
        Param("zeta", "ζ, the damping ratio (> 0)", default=DEFAULT_ZETA),
        Param("hold", "input hold between ticks: 0 = zero-order (zoh), 1 = first-order (foh)", default=0,
              parse=_hold),
    ),
    resolve=_resolve,
    summary=("second-order command filter q̈ = -2ζωn q̇ - ωn²(q - x), "
             "discretized exactly (zero- or first-order hold)"),
    reference=("Farrell, Polycarpou, Sharma, Dong, 'Command filtered backstepping', "
               "IEEE TAC 54(6), 2009"),
    linear=_linear,
)
