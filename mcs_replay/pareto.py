"""What a ranking of generator settings may use: the metrics meaningful for a setting, and the Pareto front.

Numeric core (no io, no CLI, no job), used by ``sweep``.

**Metrics that are not meaningful for a setting.** A metric of a generator's
output ranks settings only if that output depends on the setpoint. The rule,
:func:`constant_outputs`: an output (q, q̇ or q̈) whose response to the setpoint
is identically zero *by construction of the generator* -- whatever the log --
is constant, and every metric of it (its RMS, its peak, its noise gain, the
jerk computed from it) measures the generator's formula, not the signal's
smoothness. For a linear generator (:class:`~mcs_replay.filters.LinearForm`
``s' = A s + B x``, ``y = C s + D x``) that is exact: output ``r`` does not
depend on the input iff its Markov parameters ``D_r`` and ``C_r A^k B`` vanish for
``k = 0 .. m-1`` (by Cayley–Hamilton the later ones are combinations of these).
They are compared, made dimensionless by ``h0^r``, with :data:`ZERO_TOL` times
the largest of q's (so ``h`` given in seconds, where h0/h is 0.5 only to rounding,
is caught too). Which settings it catches:

- ``mcs`` at ``h0/h = 0.5`` exactly: q̈ (the paper's eq. 21: q̈ = (6 - 12 h0/h)/h ·
  ((x - q)/h - q̇); in :func:`mcs_replay.filters.mcs_coefficients` c1 = c2 = 0): every
  q̈ metric (``rms_qdd``, ``peak_qdd``, ``rms_jerk``, ``noise_gain_qdd``) is 0 for
  every log. q and q̇ are never constant for 0 < h0/h < 1 (λ1 = 3r² - 2r³ > 0,
  b1 = 6r(1 - r)/h > 0).
- ``sg`` of ``order=0`` (q̇ and q̈) and ``order=1`` (q̈): the fitted polynomial has no
  such derivative.

A second, declared rule (:func:`declared_not_meaningful`): ``mcs`` at ``h0/h > 0.5``
-- the paper's remark after Lemma 3 bounds h0/h < 0.5 for the second derivative:
the factor 6 - 12 h0/h of eq. 21 is negative, so q̈ has the sign opposite to the
spline's pull toward the setpoint; its metrics are not those of an acceleration.

A third rule (:func:`passes_setpoint`): a generator whose q *is* the setpoint by
construction (``fd``, ``bd``: ``D_q = 1`` and every ``C_q A^k B = 0``) has a q lag
and a q tracking error of 0 whatever the log; ``lag_s`` and ``rms_error`` then
measure the formula q = x, and would make it "win" both. They do not rank it
(:data:`PASSTHROUGH_METRICS`); its q̇ is judged like every other generator's
(``lag_qd_s``, ``rms_error_qd`` against the reference derivative of
:func:`mcs_replay.metrics.reference_derivative`, ``noise_gain_qd``), and so is the
roughness of its q (``rms_d2q``) and the noise it passes (``noise_gain_q`` = 1).

Generators without a linear form (``levant``, ``ruckig``) are not checked by the
first and third rules: their outputs are states of their own integrators and
depend on the setpoint.

These are different from the *undefined* values of :mod:`mcs_replay.metrics`
(a NaN with its reason: no step in the setpoint, no command): those are the
signal's, these the generator's; the value is kept as computed, and only the
ranking and the front leave it out.

**Pareto front.** :func:`pareto_front` marks the settings that no other setting
beats in both of two lower-is-better metrics (e.g. lag and roughness): the
trade-off curve a user picks from, instead of one winner per metric, each at
one end of the grid.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from typing import Any

import numpy as np

from .filters import FilterDef, LinearForm

__all__ = [
    "BOUND_TOL",
    "OUTPUT_OF_METRIC",
    "PASSTHROUGH_METRICS",
    "ZERO_TOL",
    "at_bounds",
    "constant_outputs",
    "declared_not_meaningful",
    "not_meaningful",
    "pareto_front",
    "passes_setpoint",
]

ZERO_TOL = 1e-9
"""An output's dimensionless Markov parameters below this fraction of q's largest count as zero."""

OUTPUTS = ("q", "qd", "qdd")
_EARLY = 8
"""Markov parameters computed before :func:`constant_outputs` may stop (every output depends on the input)."""
_SYMBOL = {"q": "q", "qd": "q̇", "qdd": "q̈"}

OUTPUT_OF_METRIC: dict[str, str] = {
    "lag_qd_s": "qd", "rms_error_qd": "qd",
    "rms_qd": "qd", "peak_qd": "qd", "noise_gain_qd": "qd",
    "rms_qdd": "qdd", "peak_qdd": "qdd", "rms_jerk": "qdd", "noise_gain_qdd": "qdd",
}
"""The open-loop metrics that measure one of the generator's own derivative outputs, and which.

The others (``lag_s``, ``rms_error``, ``noise_gain_q``, ``rms_d2q``) measure q, which
every generator computes from the setpoint, so the first two rules exclude none of them."""

PASSTHROUGH_METRICS = ("lag_s", "rms_error")
"""The metrics of q that are 0 by construction when q is the setpoint itself (:func:`passes_setpoint`)."""


def passes_setpoint(form: LinearForm, tol: float = ZERO_TOL) -> bool:
    """Whether a linear generator's q is its input itself, whatever the input (``D_q = 1``, no dynamics in q).

    Parameters
    ----------
    form : LinearForm
        The generator's recursion.
    tol : float
        How close ``D_q`` must be to 1, and the Markov parameters ``C_q A^k B`` to 0.

    Returns
    -------
    bool
        True for ``fd`` and ``bd`` (q = x at every tick).
    """
    if abs(float(form.D[0]) - 1.0) > tol:
        return False
    v = np.asarray(form.B, dtype=np.float64)
    for _ in range(form.order):
        if abs(float(form.C[0] @ v)) > tol:
            return False
        v = form.A @ v
    return True


def constant_outputs(form: LinearForm, h0: float, tol: float = ZERO_TOL) -> list[str]:
    """The outputs of a linear generator that do not depend on its input at all (constant by construction).

    Parameters
    ----------
    form : LinearForm
        The generator's recursion at tick period ``h0``.
    h0 : float
        The tick period, s (makes q̇'s and q̈'s Markov parameters dimensionless: × h0, × h0²).
    tol : float
        The fraction of q's largest Markov parameter below which one counts as zero.

    Returns
    -------
    list of str
        Among ``"q"``, ``"qd"``, ``"qdd"``: those whose Markov parameters ``D_r``,
        ``C_r B``, ..., ``C_r A^(m-1) B`` are all zero (module docstring).
    """
    m = form.order
    weight = h0 ** np.arange(3)
    markov = np.zeros((3, m + 1))
    markov[:, 0] = np.abs(form.D) * weight
    v = np.asarray(form.B, dtype=np.float64)

    def constant(upto: int) -> list[str] | None:
        scale = float(np.max(markov[0, :upto]))
        if not (math.isfinite(scale) and scale > 0.0):
            return None
        return [OUTPUTS[r] for r in range(3) if float(np.max(markov[r, :upto])) <= tol * scale]

    for k in range(m):
        markov[:, k + 1] = np.abs(form.C @ v) * weight
        v = form.A @ v
        # every output already depends on the input (the usual case): the rest cannot change that
        if k == min(m, _EARLY) - 1 and constant(k + 2) == []:
            return []
    return constant(m + 1) or []


def declared_not_meaningful(name: str, resolved: Mapping[str, Any]) -> dict[str, str]:
    """The outputs a generator's own documentation says are not usable at these parameters.

    Parameters
    ----------
    name : str
        The registered generator's name.
    resolved : Mapping
        Its effective parameters (:meth:`~mcs_replay.filters.FilterDef.describe`).

    Returns
    -------
    dict
        Output (``"qd"``, ``"qdd"``) -> why; today only ``mcs`` at h0/h > 0.5 (q̈).
    """
    if name == "mcs":
        r = float(resolved.get("ratio", math.nan))
        if r > 0.5:
            return {"qdd": f"h0/h = {r:.4g} > 0.5: the factor 6 - 12 h0/h of the paper's eq. 21 is negative, "
                           "so q̈ has the wrong sign (the remark after Lemma 3 bounds h0/h < 0.5)"}
    return {}


def not_meaningful(fdef: FilterDef, params: Mapping[str, Any], h0: float,
                   metrics: list[str] | tuple[str, ...] | None = None) -> dict[str, str]:
    """The metrics that do not rank a setting, with why (the module docstring's three rules).

    Parameters
    ----------
    fdef : FilterDef
        The generator.
    params : Mapping
        The setting's parameters as given.
    h0 : float
        The tick period, s.
    metrics : sequence of str, optional
        The metric names to consider (default: see Returns).

    Returns
    -------
    dict
        Metric name -> reason, e.g. ``{"rms_qdd": "q̈ is identically zero by construction ..."}``;
        empty when every metric is meaningful. ``metrics`` default: every key of
        :data:`OUTPUT_OF_METRIC` and :data:`PASSTHROUGH_METRICS`.
    """
    why: dict[str, str] = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the generator's own warnings: told when the settings were checked
        form = fdef.linear_form(h0, 0.0, params) if fdef.linear is not None else None
        resolved = fdef.describe(h0, params)
    if form is not None:
        for out in constant_outputs(form, h0):
            why[out] = (f"{_SYMBOL[out]} is identically zero by construction of {fdef.name} at these "
                        "parameters, whatever the setpoint (its response to the setpoint vanishes)")
    if fdef.name == "mcs" and "qdd" in why:
        why["qdd"] = (f"q̈ is identically zero by construction at h0/h = {float(resolved['ratio']):.4g}: "
                      "the factor 6 - 12 h0/h of the paper's eq. 21 vanishes, whatever the setpoint")
    for out, reason in declared_not_meaningful(fdef.name, resolved).items():
        why.setdefault(out, reason)
    known = (*OUTPUT_OF_METRIC, *PASSTHROUGH_METRICS)
    names = list(known) if metrics is None else [m for m in metrics if m in known]
    out = {m: why[OUTPUT_OF_METRIC[m]] for m in names if m in OUTPUT_OF_METRIC and OUTPUT_OF_METRIC[m] in why}
    if form is not None and passes_setpoint(form):
        for m in names:
            if m in PASSTHROUGH_METRICS:
                out[m] = (f"q is the setpoint itself by construction of {fdef.name} (q = x): its "
                          f"{'lag' if m == 'lag_s' else 'tracking error'} is 0 whatever the setpoint; "
                          "its q̇ is ranked instead (lag_qd_s, rms_error_qd)")
    return out


def pareto_front(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Which points no other point beats in both coordinates (both lower is better).

    A point is on the front unless another has ``x' <= x`` and ``y' <= y`` with one
    of them strictly smaller; equal points are on it together. A point with a
    non-finite coordinate (NaN: undefined or excluded; ±inf) is never on the front
    and beats no other.

    Parameters
    ----------
    x, y : numpy.ndarray
        Shape (n,), float64: the two metrics of each point, any units.

    Returns
    -------
    numpy.ndarray
        Shape (n,), bool: on the front.
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError(f"x and y must be one-dimensional of one shape, got {x.shape} and {y.shape}")
    ok = np.isfinite(x) & np.isfinite(y)
    idx = np.flatnonzero(ok)
    front = np.zeros(x.shape, dtype=bool)
    if not idx.size:
        return front
    order = idx[np.lexsort((y[idx], x[idx]))]  # by x, then y
    best_y = math.inf  # the least y among points with a smaller x (or equal x and smaller y)
    i = 0
    while i < order.size:
        j = i
        while j + 1 < order.size and x[order[j + 1]] == x[order[i]]:
            j += 1
        group = order[i:j + 1]  # one x, sorted by y: only its least y (and ties) can be on the front
        y_min = y[group[0]]
        if y_min < best_y:
            front[group[y[group] == y_min]] = True
            best_y = y_min
        i = j + 1
    return front


BOUND_TOL = 1e-3
"""A value within this fraction of its search span from a bound is at that bound."""


def at_bounds(values: Mapping[str, float], bounds: Mapping[str, tuple[float, float]],
              tol: float = BOUND_TOL) -> dict[str, str]:
    """Which of a search's best values lie at the edge of their bounds (the optimum may lie beyond).

    Parameters
    ----------
    values : Mapping
        Name -> the best value found.
    bounds : Mapping
        Name -> (low, high) searched.
    tol : float
        The fraction of ``high - low`` that counts as at a bound.

    Returns
    -------
    dict
        Name -> ``"lower"`` or ``"upper"``, for the names at a bound.
    """
    out = {}
    for name, v in values.items():
        if name not in bounds:
            continue
        lo, hi = (float(b) for b in bounds[name])
        span = hi - lo
        if not (math.isfinite(v) and span > 0):
            continue
        if v <= lo + tol * span:
            out[name] = "lower"
        elif v >= hi - tol * span:
            out[name] = "upper"
    return out
