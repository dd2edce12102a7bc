"""Identify the rate-loop twin of one body axis from its recorded setpoint, rate and command.

Numeric core (numpy, scipy; no file format): :func:`identify_axis` takes one
axis's streams, cut to the segments flown, and returns the fitted plant terms
of :mod:`mcs_replay.plants.rate_twin` with their validation on the held-out
part beside a naive baseline.

**Simulation error, closed loop.** Each trial of the parameters runs the
whole closed loop -- the log's own controller (gains from its parameters) on
the twin -- driven by the recorded rate setpoint, from trim at the start of
each segment, and is scored on the recorded rate and, where the log has it,
the recorded command (both normalized by their standard deviation on the fit
part, equal weights). Closed loop, not open loop driven by the recorded
command, because the rate plant integrates: an open-loop simulation drifts
away with any error in the trim or the gain within a second, so it would fit
the drift; the closed loop is stable, and it is exactly what a replay runs
(the ``px4`` run). It also fits logs without a command (newer PX4 logs often
record only ``actuator_motors``, after the mixer): the rate alone then
determines the terms, less well (the standard errors say how well). The
price: a wrong controller model is absorbed by the plant terms.

**Held-out validation.** The fit sees the first ``1 - holdout`` of the flown
time; the rest is never seen by the optimizer. On it the twin's simulated rate
is compared with the recorded one (R², NRMSE = RMS error / standard deviation
of the recorded rate) beside the **naive baseline** "the rate is the
setpoint, delayed": ``ω̂(t) = ω_sp(t - d)``, its delay ``d`` chosen on the fit
part like the twin's parameters.

**Optimizer**: :func:`scipy.optimize.least_squares` (trust-region reflective,
bounds, finite-difference Jacobian), started from three gains a factor of four
apart (the cost has local minima in the gain-delay plane), the best kept.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from .exceptions import InputError
from .plants.rate_twin import PLANT_TERMS, RateTwinParams

__all__ = ["POOR_FIT_R2", "RANK_TOLERANCE", "AxisData", "AxisFit", "baseline_delay", "identify_axis",
           "r2_nrmse", "simulate_axis", "standard_errors"]

GOOD_START_R2 = 0.9
"""A start whose fit explains this much of the fitted samples' variance (normalized) needs no other start."""
RANK_TOLERANCE = 1e-10
"""Singular values of the column-scaled Jacobian below this fraction of the largest count as zero."""
POOR_FIT_R2 = 0.5
"""A twin whose held-out R² is below this is reported as a poor fit (it explains less than half the
variance of the rate it was not fitted on)."""
BASELINE_MAX_DELAY = 0.3
"""s: the longest delay the naive baseline may take."""
MIN_EXCITATION = 0.05
"""rad/s (about 3°/s): a rate setpoint whose standard deviation on the fit part is below this does not
excite the loop enough to identify it (a hover: what moves is noise and the wind)."""

# search bounds of the plant terms (the delay's is the twin's own limit)
_BOUNDS = {"gain": (1.0, 1e5), "damping": (0.0, 100.0), "motor_tau": (1e-3, 0.3), "delay": (0.0, 0.1),
           "bias": (-1e3, 1e3)}


@dataclass(frozen=True)
class AxisData:
    """One axis's recorded streams, inside the segments flown, on the controller's tick grid."""

    axis: str
    """``roll``, ``pitch`` or ``yaw``."""
    t_s: np.ndarray
    """Shape (n,), s: the ticks."""
    setpoint: np.ndarray
    """Shape (n,), rad/s: the rate setpoint held at each tick (as the controller had it)."""
    rate_t: np.ndarray
    """Shape (m,), s: when each rate sample was measured (inside a segment)."""
    rate: np.ndarray
    """Shape (m,), rad/s: the recorded body rate."""
    segments: tuple[tuple[int, int], ...]
    """Tick index ranges ``[i0, i1)`` flown; each is simulated from trim at its start."""
    split_s: float
    """Samples at or after this time are held out."""
    command_t: np.ndarray | None = None
    """Shape (c,), s: when each command sample was logged; None: the log has no command."""
    command: np.ndarray | None = None
    """Shape (c,), unit command: the recorded torque command."""


@dataclass(frozen=True)
class AxisFit:
    """The fit of one axis."""

    axis: str
    """``roll``, ``pitch`` or ``yaw``."""
    params: dict[str, float]
    """Plant term (:data:`~mcs_replay.plants.rate_twin.PLANT_TERMS`) -> fitted value, SI."""
    stderr: dict[str, float]
    """Term -> standard error (NaN where unavailable, with the reason in :attr:`stderr_notes`)."""
    stderr_notes: dict[str, str]
    """Term -> why its standard error is not available."""
    r2_fit: float
    """R² of the simulated rate on the fit part."""
    r2_holdout: float
    """R² of the simulated rate on the held-out part."""
    nrmse_holdout: float
    """RMS error / standard deviation of the recorded rate, held-out part."""
    baseline_delay_s: float
    """The naive baseline's delay, s (chosen on the fit part)."""
    baseline_r2_holdout: float
    """The baseline's R² on the held-out part."""
    baseline_nrmse_holdout: float
    """The baseline's NRMSE on the held-out part."""
    n_fit: int
    """Rate samples fitted."""
    n_holdout: int
    """Rate samples held out."""
    command_used: bool
    """Whether the recorded command was fitted too."""
    command_r2_holdout: float = float("nan")
    """R² of the simulated command on the held-out part (NaN without a command)."""
    nfev: int = 0
    """Simulations the optimizer ran."""
    problems: list[str] = field(default_factory=list)
    """Why the fit is poor, one line each (empty: none found)."""

    @property
    def beats_baseline(self) -> bool:
        """Whether the twin's held-out R² is above the baseline's."""
        return bool(self.r2_holdout > self.baseline_r2_holdout)


def r2_nrmse(y: np.ndarray, yhat: np.ndarray) -> tuple[float, float]:
    """R² and NRMSE (RMS error / standard deviation of ``y``) of a prediction; NaN where ``y`` is constant.

    Parameters
    ----------
    y, yhat : numpy.ndarray
        Shape (m,): recorded and predicted (a NaN prediction counts as the worst: R² -inf).
    """
    y = np.asarray(y, dtype=np.float64)
    yhat = np.asarray(yhat, dtype=np.float64)
    if y.size < 2:
        return float("nan"), float("nan")
    sst = float(np.sum((y - y.mean()) ** 2))
    if not np.isfinite(yhat).all():
        return float("-inf"), float("inf")
    sse = float(np.sum((y - yhat) ** 2))
    if sst == 0.0:
        return float("nan"), float("nan")
    return 1.0 - sse / sst, math.sqrt(sse / y.size) / math.sqrt(sst / y.size)


def _held(t_s: np.ndarray, x: np.ndarray, at: np.ndarray) -> np.ndarray:
    """The held (last at or before) value of ticks ``t_s`` at times ``at``; the first before the start."""
    i = np.searchsorted(t_s, at, side="right") - 1
    return x[np.clip(i, 0, len(x) - 1)]


def baseline_delay(data: AxisData, h0: float) -> tuple[float, np.ndarray]:
    """The naive baseline: its best delay on the fit part, and its prediction at every rate sample.

    Parameters
    ----------
    data : AxisData
        The axis.
    h0 : float
        The tick, s (the delays tried are whole ticks up to :data:`BASELINE_MAX_DELAY`).

    Returns
    -------
    tuple
        ``(delay_s, prediction)``, the prediction shape (m,).
    """
    fit = data.rate_t < data.split_s
    best = (math.inf, 0.0)
    for k in range(int(BASELINE_MAX_DELAY / h0) + 1):
        d = k * h0
        p = _held(data.t_s, data.setpoint, data.rate_t[fit] - d)
        sse = float(np.sum((data.rate[fit] - p) ** 2))
        if sse < best[0]:
            best = (sse, d)
    d = best[1]
    return d, _held(data.t_s, data.setpoint, data.rate_t - d)


def simulate_axis(data: AxisData, params: RateTwinParams, h0: float) -> tuple[np.ndarray, np.ndarray | None]:
    """The twin's closed loop over every segment, at the recorded samples' times.

    Parameters
    ----------
    data : AxisData
        The axis.
    params : RateTwinParams
        The twin.
    h0 : float
        The tick, s.

    Returns
    -------
    tuple
        ``(rate, command)``: shape (m,) at ``data.rate_t`` and shape (c,) at ``data.command_t`` (None
        without a command), linearly interpolated between ticks.
    """
    from .sim.rate_twin_loop import closed_loop_axis

    rate = np.full(data.rate.shape, np.nan)
    cmd = None if data.command is None else np.full(data.command.shape, np.nan)
    for i0, i1 in data.segments:
        ts = data.t_s[i0:i1]
        w0 = float(np.interp(ts[0], data.rate_t, data.rate))
        r, u = closed_loop_axis(data.setpoint[i0:i1], h0, params, data.axis, omega0=w0)
        sel = (data.rate_t >= ts[0]) & (data.rate_t <= ts[-1])
        rate[sel] = np.interp(data.rate_t[sel], ts, r)
        if cmd is not None and data.command_t is not None:
            sel = (data.command_t >= ts[0]) & (data.command_t <= ts[-1])
            cmd[sel] = np.interp(data.command_t[sel], ts, u)
    return rate, cmd


def standard_errors(jac: np.ndarray, ssr: float, dof: int, x_scale: np.ndarray, n_params: int,
                    at_bound: Sequence[bool] = ()) -> tuple[np.ndarray, np.ndarray, list[str | None]]:
    """Standard errors of the first ``n_params`` unknowns from the Jacobian at the solution.

    The covariance is ``σ² (JᵀJ)⁺`` with ``σ² = ssr / dof``, from the SVD of the column-scaled Jacobian
    (its conditioning, not JᵀJ's). A parameter moved by a direction of the null space (singular
    values below :data:`RANK_TOLERANCE` of the largest) has no standard error; nor has one at a
    bound. Those are NaN, with the reason.

    Parameters
    ----------
    jac : numpy.ndarray
        Shape (n, m): d residual / d unknown, the columns already multiplied by ``x_scale``.
    ssr : float
        The sum of squared residuals.
    dof : int
        Degrees of freedom (residuals less unknowns, at least 1).
    x_scale : numpy.ndarray
        Shape (m,): the scale of each unknown (the covariance goes back to the unknowns' units).
    n_params : int
        How many of the first unknowns are parameters (the others: nuisance unknowns).
    at_bound : sequence of bool
        Per parameter, whether it ended at a bound.

    Returns
    -------
    se : numpy.ndarray
        Shape (n_params,): the standard errors, NaN where not available.
    cov : numpy.ndarray
        Shape (m, m): the covariance of every unknown (pseudo-inverse).
    notes : list of str or None
        Per parameter, why its standard error is not available, or None.
    """
    J = np.asarray(jac, dtype=np.float64)
    _, sv, vt = np.linalg.svd(J, full_matrices=False)
    if sv.size == 0 or not np.isfinite(sv).all() or sv[0] == 0.0:
        keep = np.zeros(sv.shape, dtype=bool)
    else:
        keep = sv > sv[0] * RANK_TOLERANCE
    cov = (vt[keep].T / sv[keep] ** 2) @ vt[keep] * (ssr / max(dof, 1)) * np.outer(x_scale, x_scale)
    se = np.sqrt(np.clip(np.diag(cov)[:n_params], 0.0, None))
    # directions the data do not determine: the discarded right singular vectors, and any the thin SVD
    # does not return (more unknowns than residuals)
    null = vt[~keep]
    short = J.shape[1] - vt.shape[0]
    notes: list[str | None] = []
    flags = list(at_bound) + [False] * (n_params - len(at_bound))
    for i in range(n_params):
        if flags[i]:
            notes.append("at a search bound: the linearization does not hold there")
        elif short > 0 or (null.size and np.max(np.abs(null[:, i])) > 1e-6) or not np.any(J[:, i]):
            notes.append("singular Jacobian: the data do not determine it")
        else:
            notes.append(None)
    se = np.where([n is None for n in notes], se, np.nan)
    return se, cov, notes


def _with_terms(base: RateTwinParams, axis: str, z: np.ndarray) -> RateTwinParams:
    vals = dict(zip(PLANT_TERMS, z, strict=True))
    vals["gain"] = math.exp(vals["gain"])
    return replace(base, **{f"{axis}_{k}": float(v) for k, v in vals.items()})


def identify_axis(data: AxisData, h0: float, base: RateTwinParams, *, max_nfev: int = 200) -> AxisFit:
    """Fit one axis's plant terms by closed-loop simulation error; validate on the held-out part.

    Parameters
    ----------
    data : AxisData
        The axis's streams.
    h0 : float
        The controller's tick, s.
    base : RateTwinParams
        The controller gains (from the log) and the start of the plant terms; the other axes are untouched.
    max_nfev : int
        The optimizer's budget of simulations per start.

    Returns
    -------
    AxisFit
        The terms, their standard errors, the held-out figures and the baseline's.

    Raises
    ------
    InputError
        If the fit part or the held-out part has fewer than 20 rate samples, or the recorded rate is constant.
    """
    from scipy.optimize import least_squares

    axis = data.axis
    fit = data.rate_t < data.split_s
    hold = ~fit
    if fit.sum() < 20 or hold.sum() < 20:
        raise InputError(f"{axis}: too few rate samples to fit and validate ({int(fit.sum())} to fit, "
                         f"{int(hold.sum())} held out; need 20 each)", where="--holdout")
    s_rate = float(np.std(data.rate[fit]))
    if not s_rate > 0.0:
        raise InputError(f"{axis}: the recorded rate is constant on the fit part", where="-m")
    use_cmd = data.command is not None and data.command_t is not None and data.command.size >= 20
    cfit = (data.command_t < data.split_s) if use_cmd and data.command_t is not None else None
    s_cmd = (float(np.std(data.command[cfit]))
             if use_cmd and cfit is not None and data.command is not None else 0.0)
    use_cmd = use_cmd and s_cmd > 0.0
    # without a command the integrator hides a constant disturbance from the rate: the bias is held at
    # the start's value (0 by default) instead of fitted
    free = list(range(len(PLANT_TERMS))) if use_cmd else [i for i, t in enumerate(PLANT_TERMS) if t != "bias"]

    def full(zf: np.ndarray) -> np.ndarray:
        z = z_all.copy()
        z[free] = zf
        return z

    def residuals(zf: np.ndarray) -> np.ndarray:
        p = _with_terms(base, axis, full(zf))
        r, u = simulate_axis(data, p, h0)
        res = (r[fit] - data.rate[fit]) / s_rate
        if use_cmd and u is not None and data.command is not None:
            res = np.concatenate([res, (u[cfit] - data.command[cfit]) / s_cmd])
        return np.where(np.isfinite(res), res, 1e3)

    lo = np.array([math.log(_BOUNDS["gain"][0])] + [_BOUNDS[t][0] for t in PLANT_TERMS[1:]])
    hi = np.array([math.log(_BOUNDS["gain"][1])] + [_BOUNDS[t][1] for t in PLANT_TERMS[1:]])
    start = base.axis(axis)
    z0 = np.array([math.log(start["gain"]), start["damping"], start["motor_tau"], start["delay"],
                   start["bias"]])
    z_all = np.clip(z0, lo + 1e-9, hi - 1e-9)
    x_scale = np.array([1.0, 1.0, 0.01, 0.005, 10.0])[free]
    lo_f, hi_f = lo[free], hi[free]
    best = None
    nfev = 0
    for f in (1.0, 0.25, 4.0):  # three starts of the gain; a good first fit needs no others
        z = z_all[free].copy()
        z[0] = np.clip(z_all[0] + math.log(f), lo[0] + 1e-9, hi[0] - 1e-9)
        sol = least_squares(residuals, z, bounds=(lo_f, hi_f), x_scale=x_scale, method="trf",
                            diff_step=1e-3, max_nfev=max_nfev)
        nfev += int(sol.nfev)
        if best is None or sol.cost < best.cost:
            best = sol
        if 1.0 - 2.0 * best.cost / max(best.fun.size, 1) > GOOD_START_R2:
            break
    assert best is not None
    zf = best.x
    params = _with_terms(base, axis, full(zf))
    # a term at a physical limit (no damping, no delay) is a value, not a failure; at any other bound it is
    at_bound = [bool(hi_f[i] - zf[i] <= 1e-6 * max(1.0, abs(hi_f[i]))
                     or (zf[i] - lo_f[i] <= 1e-6 * max(1.0, abs(lo_f[i])) and lo_f[i] != 0.0))
                for i in range(len(zf))]
    ssr = float(np.sum(best.fun ** 2))
    se_f, _, notes_f = standard_errors(best.jac * x_scale, ssr, best.fun.size - len(zf), x_scale, len(zf),
                                       at_bound)
    fitted = params.axis(axis)
    se = {t: float("nan") for t in PLANT_TERMS}
    stderr_notes: dict[str, str] = {}
    for i, k in enumerate(free):
        se[PLANT_TERMS[k]] = float(se_f[i])
        if notes_f[i]:
            stderr_notes[PLANT_TERMS[k]] = str(notes_f[i])
    if not use_cmd:
        stderr_notes["bias"] = "held, not fitted: without a command the integrator hides it from the rate"
    se["gain"] = se["gain"] * fitted["gain"]  # from log K to K
    r, u = simulate_axis(data, params, h0)
    r2_fit, _ = r2_nrmse(data.rate[fit], r[fit])
    r2_h, nrmse_h = r2_nrmse(data.rate[hold], r[hold])
    d, base_pred = baseline_delay(data, h0)
    b_r2, b_nrmse = r2_nrmse(data.rate[hold], base_pred[hold])
    c_r2 = float("nan")
    if use_cmd and u is not None and data.command is not None and data.command_t is not None:
        ch = data.command_t >= data.split_s
        if ch.sum() >= 2:
            c_r2, _ = r2_nrmse(data.command[ch], u[ch])
    problems: list[str] = []
    s_sp = float(np.std(_held(data.t_s, data.setpoint, data.rate_t[fit])))
    if s_sp < MIN_EXCITATION:
        problems.append(f"{axis}: the rate setpoint barely moves on the fit part (standard deviation "
                        f"{s_sp:.3g} rad/s, {math.degrees(s_sp):.2g}°/s; at least {MIN_EXCITATION:g} rad/s "
                        "needed): "
                        "a hover does not excite the loop; fly rate steps or stick sweeps on this axis")
    if not r2_h >= POOR_FIT_R2:
        problems.append(f"{axis}: held-out R² {r2_h:.3g} is below {POOR_FIT_R2}")
    if not r2_h > b_r2:
        problems.append(f"{axis}: the twin (held-out R² {r2_h:.3g}) does not beat the naive baseline "
                        f"'the setpoint, {1e3 * d:.0f} ms late' (R² {b_r2:.3g})")
    for i, k in enumerate(free):
        if at_bound[i]:
            problems.append(f"{axis}: {PLANT_TERMS[k]} ended at a search bound "
                            f"({fitted[PLANT_TERMS[k]]:.4g})")
    for t, n in stderr_notes.items():
        if "singular" in n:
            problems.append(f"{axis}: {t} is not determined by the data ({n})")
    for t in PLANT_TERMS:
        if t == "bias" or (t in ("damping", "delay") and fitted[t] < 1e-6):  # a bias near 0, a term at 0
            continue
        if math.isfinite(se[t]) and abs(se[t]) > abs(fitted[t]):
            problems.append(f"{axis}: {t}'s standard error ({se[t]:.3g}) exceeds its value ({fitted[t]:.3g})")
    return AxisFit(axis=axis, params={t: fitted[t] for t in PLANT_TERMS}, stderr=se,
                   stderr_notes=stderr_notes, r2_fit=r2_fit, r2_holdout=r2_h, nrmse_holdout=nrmse_h,
                   baseline_delay_s=d,
                   baseline_r2_holdout=b_r2, baseline_nrmse_holdout=b_nrmse, n_fit=int(fit.sum()),
                   n_holdout=int(hold.sum()), command_used=use_cmd, command_r2_holdout=c_r2, nfev=nfev,
                   problems=problems)
