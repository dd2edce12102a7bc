"""The ``fit`` job: identify the helicopter's free parameters from a log of the command sent and the reading.

The plant of :mod:`mcs_replay.plants.helicopter` is simulated open loop under
the logged command -- eq. (25) and the 12-bit PWM register turn each ``u`` into
the duty held over its tick (:func:`mcs_replay.controllers.pid.pwm_duty`) --
with the plant's own integrator (:func:`~mcs_replay.plants.helicopter.simulate_open_loop`,
RK4, mechanical stops), and the simulated reading is fitted to the measured one
by :func:`scipy.optimize.least_squares` (trust-region reflective, bounds,
``x_scale``, a sparse Jacobian by finite differences).

**What can be identified.** From the command and the angle alone only
combinations are: the thrust gain ``L_m k_T (k_Ω (V_s - V_d))² / J``, the
gravity term ``M / J``, ``b / J``, ``c / J``, the motor time constant, and the
pot mapping (offset and span) -- masses, lengths and voltages cannot be told
apart (``samples/README.md``). So the fit moves one physical parameter per
combination and holds every other at its value (the defaults, or
``--plant-params``). The default set, :data:`DEFAULT_FIT_PARAMS`, is
``thrust_coefficient`` (thrust gain), ``mass_load`` (the balancing load: the
gravity term; it also moves J a little), ``viscous_friction``,
``coulomb_friction`` and ``motor_time_constant``. The pot mapping
(``pot_angle_at_zero``, ``pot_angle_at_one``) is held: it is a calibration, and
fitted together with the rest it converges only from a start within a few per
cent (a narrow valley shared with the Coulomb friction and the gravity term);
``--params`` adds it when the start is that close. Parameters fitted together
whose estimates correlate beyond 0.999 are reported as not told apart.

**Multiple shooting.** Above the horizontal the lever's equilibrium is
unstable (at +54°, an e-folding time of about 0.3 s), so one open-loop
simulation over the whole log would amplify any error in a parameter until the
lever sits on a stop. The log is cut into segments of :data:`SEGMENT_S`
seconds; each starts from its own reading and reading rate (unknowns fitted
with the parameters), and the motor speed, which does not depend on the lever,
runs on from segment to segment from one fitted initial speed. Each segment's
first tick ties its start to the measured reading.

**Report**: the residual RMS (normalized reading and ADC counts), R² of the
fitted readings, each fitted parameter with its start, default and standard
error (from the Jacobian at the solution and the residual variance), and the
identifiable combinations before and after.

**Poor fits are said, not hidden** (:attr:`FitResult.problems`, on stderr and
as ``# POOR FIT`` comments in the parameter file): R² below
:data:`POOR_FIT_R2`; a parameter that ends at one of its search bounds; a
Jacobian that does not determine a parameter (a direction of its null space --
singular values below :data:`RANK_TOLERANCE` of the largest -- moves it); a
standard error larger than the value itself. A standard error is not
available (NaN, printed ``unavailable``) for a parameter at a bound (the
linearization there does not hold) or one the Jacobian does not determine; it
is never printed as 0. Note the R² counts the shooting segments' own starts as
fitted too: with one segment per :data:`SEGMENT_S` the segments alone explain
part of any slow signal, so R² is a lenient figure, and the threshold is a
high one.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..exceptions import InputError, McsReplayError, McsReplayWarning, SpecError
from ..identify import RANK_TOLERANCE, standard_errors
from ..signals import SignalSpec
from .progress import NullProgress, Progress
from .sampling import Sampling, sample_log

__all__ = [
    "DEFAULT_FIT_PARAMS",
    "POOR_FIT_R2",
    "RANK_TOLERANCE",
    "SEGMENT_S",
    "FitJob",
    "FitResult",
    "fit_helicopter",
    "identifiable_combinations",
    "params_toml",
    "run_fit_job",
    "simulate_segments",
    "standard_errors",
]

DEFAULT_FIT_PARAMS: tuple[str, ...] = ("thrust_coefficient", "mass_load", "viscous_friction",
                                       "coulomb_friction", "motor_time_constant")
"""The parameters fitted when ``--params`` is not given (one per identifiable combination)."""

SEGMENT_S = 0.25
"""Length of a shooting segment, s (module docstring)."""

CORRELATION_LIMIT = 0.999
"""Fitted parameters whose estimates correlate beyond this are reported as not told apart."""

POOR_FIT_R2 = 0.9
"""A fit whose R² is below this is reported as poor (the helicopter sample fits to R² 0.999998)."""


_BOUND_TOLERANCE = 1e-6  # a parameter within this fraction of its bounds' span of one is "at the bound"

_ADC = 4095.0


def identifiable_combinations(p: Any) -> dict[str, float]:
    """The combinations of the helicopter's parameters that its command and angle determine.

    Parameters
    ----------
    p : HelicopterParams
        The plant.

    Returns
    -------
    dict
        ``thrust_gain`` (rad/s², lever acceleration from full thrust:
        ``L_m k_T (k_Ω V_max)² / J``), ``gravity_term`` (rad/s², ``M / J``),
        ``viscous_term`` (1/s, ``b / J``), ``coulomb_term`` (rad/s², ``c / J``),
        ``motor_time_constant`` (s), ``level_reading`` (the reading of the level
        lever, ``-pot_angle_at_zero / span``) and ``pot_span`` (rad per unit reading).
    """
    span = p.pot_angle_at_one - p.pot_angle_at_zero
    return {"thrust_gain": p.arm_motor * p.thrust_max / p.inertia,
            "gravity_term": p.gravity_moment / p.inertia,
            "viscous_term": p.viscous_friction / p.inertia,
            "coulomb_term": p.coulomb_friction / p.inertia,
            "motor_time_constant": p.motor_time_constant,
            "level_reading": -p.pot_angle_at_zero / span,
            "pot_span": span}


@dataclass(frozen=True, eq=False)
class FitResult:
    """What a fit found."""

    names: tuple[str, ...]
    """The fitted parameters."""
    params: Any
    """The fitted plant (the held parameters at their start values)."""
    start: dict[str, float]
    """Parameter name -> the value the fit started from, SI units."""
    default: dict[str, float]
    """Name -> the default (``HelicopterParams()``), SI units."""
    fitted: dict[str, float]
    """Name -> the fitted value, SI units."""
    stderr: dict[str, float]
    """Name -> the fitted value's standard error, SI units."""
    rms: float
    """Residual RMS, normalized reading."""
    r2: float
    """Coefficient of determination of the fitted readings."""
    n_ticks: int
    """Ticks fitted."""
    n_segments: int
    """Shooting segments."""
    initial_motor_speed: float
    """The fitted motor speed at the first tick, rad/s."""
    nfev: int
    """Residual evaluations of the solver (Jacobian columns included)."""
    message: str
    """The solver's reason for stopping."""
    combinations: dict[str, tuple[float, float]]
    """Name -> (start, fitted) of :func:`identifiable_combinations`."""
    correlated: list[tuple[str, str, float]]
    """(name, name, correlation) of fitted parameters not told apart."""
    simulated: np.ndarray
    """Shape (n,): the fitted reading at each tick, normalized."""
    measured: np.ndarray
    """Shape (n,): the measured reading at each tick, normalized."""
    stderr_notes: dict[str, str] = field(default_factory=dict)
    """Name -> why its standard error is not available (NaN in ``stderr``): at a bound, not determined by
    the Jacobian; names with one only."""
    problems: list[str] = field(default_factory=list)
    """What makes the fit poor, one plain sentence each (module docstring); empty for a good fit."""
    bounds: dict[str, tuple[float, float]] = field(default_factory=dict)
    """Name -> (low, high): the search bounds of each fitted parameter."""

    @property
    def poor(self) -> bool:
        """Whether the fit is poor (:attr:`problems` is not empty)."""
        return bool(self.problems)

    @property
    def rms_lsb(self) -> float:
        """Residual RMS in ADC counts (1 LSB = 1/4095)."""
        return self.rms * _ADC


def _duty(u: np.ndarray) -> np.ndarray:
    from ..controllers.pid import pwm_duty

    return np.array([pwm_duty(float(v)) for v in np.clip(u, -1.0, 1.0)])


def _plant_vector(p: Any) -> np.ndarray:
    return np.array([p.arm_motor, p.thrust_coefficient, p.gravity_moment, p.viscous_friction,
                     p.coulomb_friction, p.coulomb_velocity, p.inertia,
                     p.motor_speed_constant * p.motor_voltage_max, p.motor_time_constant, p.stop_low,
                     p.stop_high])


def _segments_kernel_py(theta0, omega0, speed0, duty, seg_len, h0, substeps, plant, out):  # pragma: no cover
    # The plant's derivatives() and rk4_step() (stops after each step), per segment: segment s starts
    # from (theta0[s], omega0[s]) and the motor speed the previous segment ended with (speed0 for the
    # first: the motor does not depend on the lever). out[k] = theta at tick k. Tested against
    # simulate_open_loop.
    arm, k_thrust, g_moment, visc, coul, coul_v, inertia, speed_gain, tau_m, stop_lo, stop_hi = (
        plant[0], plant[1], plant[2], plant[3], plant[4], plant[5], plant[6], plant[7], plant[8], plant[9],
        plant[10])
    dt = h0 / substeps
    sp = speed0
    for s in range(theta0.shape[0]):
        th = theta0[s]
        om = omega0[s]
        for j in range(seg_len):
            k = s * seg_len + j
            out[k] = th
            d = min(max(duty[k], 0.0), 1.0)
            speed_ss = speed_gain * d
            for _ in range(substeps):
                a_th, a_om, a_sp = th, om, sp
                s_th, s_om, s_sp = 0.0, 0.0, 0.0
                for stage in range(4):
                    thrust = k_thrust * a_sp * abs(a_sp)
                    torque = (arm * thrust - g_moment * math.cos(a_th) - visc * a_om
                              - coul * math.tanh(a_om / coul_v))
                    d_th = a_om
                    d_om = torque / inertia
                    d_sp = (speed_ss - a_sp) / tau_m
                    w = 1.0 if (stage == 0 or stage == 3) else 2.0
                    s_th += w * d_th
                    s_om += w * d_om
                    s_sp += w * d_sp
                    c = dt if stage == 2 else 0.5 * dt
                    a_th, a_om, a_sp = th + c * d_th, om + c * d_om, sp + c * d_sp
                th = th + (dt / 6.0) * s_th
                om = om + (dt / 6.0) * s_om
                sp = sp + (dt / 6.0) * s_sp
                if th <= stop_lo:
                    th = stop_lo
                    om = max(om, 0.0)
                elif th >= stop_hi:
                    th = stop_hi
                    om = min(om, 0.0)


_COMPILED: list = []


def _segments_kernel(*args: object) -> None:
    if not _COMPILED:
        from numba import njit

        _COMPILED.append(njit(cache=True, nogil=True)(_segments_kernel_py))
    _COMPILED[0](*args)


def simulate_segments(theta0: np.ndarray, omega0: np.ndarray, speed0: float, duty: np.ndarray, h0: float,
                      params: Any, substeps: int = 5) -> np.ndarray:
    """The lever angle under a duty sequence, restarted at the start of each segment (compiled kernel).

    Segment ``s`` covers ticks ``s L .. (s+1) L - 1`` (``L = duty.size // S``)
    and starts from ``(theta0[s], omega0[s])``; the motor speed runs on across
    the segments from ``speed0`` (it does not depend on the lever). Within a
    segment this is :func:`~mcs_replay.plants.helicopter.simulate_open_loop`.

    Parameters
    ----------
    theta0 : numpy.ndarray
        Shape (S,): each segment's initial lever angle, rad.
    omega0 : numpy.ndarray
        Shape (S,): each segment's initial lever rate, rad/s.
    speed0 : float
        The motor speed at the first tick, rad/s.
    duty : numpy.ndarray
        Shape (S L,): the duty held over each tick, in [0, 1].
    h0 : float
        The tick period, s.
    params : HelicopterParams
        The plant.
    substeps : int
        RK4 steps per tick.

    Returns
    -------
    numpy.ndarray
        Shape (S L,): the lever angle at each tick, rad.
    """
    th0 = np.ascontiguousarray(theta0, dtype=np.float64)
    om0 = np.ascontiguousarray(omega0, dtype=np.float64)
    d = np.ascontiguousarray(duty, dtype=np.float64)
    seg_len = d.size // th0.size
    out = np.empty(d.size)
    _segments_kernel(th0, om0, float(speed0), d, seg_len, float(h0), int(substeps), _plant_vector(params),
                     out)
    return out


def _bounds(name: str, start: float, default: float) -> tuple[float, float]:
    from ..plants import helicopter as heli

    if name in heli._POSITIVE:
        return (start / 100.0, start * 100.0)
    if name in heli._NON_NEGATIVE:
        ref = max(start, default, 1e-9)
        return (0.0, 100.0 * ref)
    return (start - math.pi / 2.0, start + math.pi / 2.0)


def fit_helicopter(reading: np.ndarray, command: np.ndarray, h0: float, *,
                   names: Sequence[str] = DEFAULT_FIT_PARAMS, start: Any = None,
                   segment_s: float = SEGMENT_S, substeps: int = 5) -> FitResult:
    """Fit helicopter parameters to a measured reading under a logged command (module docstring).

    Parameters
    ----------
    reading : numpy.ndarray
        Shape (n,): the measured normalized pot reading at each tick.
    command : numpy.ndarray
        Shape (n,): the controller output ``u`` sent at each tick, in [-1, 1]
        (held over the tick after eq. (25)).
    h0 : float
        The tick period, s.
    names : sequence of str
        The parameters to fit (fields of ``HelicopterParams``).
    start : HelicopterParams, optional
        The start of the fit and the values of the parameters held; default the defaults.
    segment_s : float
        The shooting segments' length, s.
    substeps : int
        RK4 steps per tick.

    Returns
    -------
    FitResult
        The fit and its figures.

    Raises
    ------
    SpecError
        If a name is not a parameter or given twice.
    InputError
        If the arrays differ in length, hold fewer than 20 ticks or non-finite values.
    """
    from scipy.optimize import least_squares
    from scipy.sparse import lil_matrix

    from ..plants.helicopter import HelicopterParams, equilibrium_duty

    p0 = HelicopterParams() if start is None else start
    defaults = HelicopterParams()
    names = tuple(names)
    valid = HelicopterParams.field_names()
    for nm in names:
        if nm not in valid:
            raise SpecError(f"{nm!r} is not a helicopter parameter (parameters: {', '.join(valid)})",
                            where="--params")
    if len(set(names)) != len(names) or not names:
        raise SpecError("give each parameter once, at least one", where="--params")
    y = np.asarray(reading, dtype=np.float64)
    u = np.asarray(command, dtype=np.float64)
    if y.shape != u.shape or y.ndim != 1:
        raise InputError(f"the reading and the command must be 1-D of one length, got {y.shape} and "
                         f"{u.shape}")
    if y.size < 20:
        raise InputError(f"{y.size} ticks are too few to fit (at least 20)")
    bad = np.flatnonzero(~(np.isfinite(y) & np.isfinite(u)))
    if bad.size:
        raise InputError("not a finite number", where=f"tick {int(bad[0])}")
    n = y.size
    L = max(2, round(segment_s / h0))
    L = min(L, n)
    S = math.ceil(n / L)
    starts = np.arange(S) * L
    duty = _duty(u)
    dpad = np.concatenate([duty, np.full(S * L - n, duty[-1])])
    k = len(names)

    def plant_of(x: np.ndarray) -> Any:
        values = {nm: float(v) for nm, v in zip(names, x[:k], strict=True)}
        return HelicopterParams.from_mapping(values, base=p0)

    def simulate(x: np.ndarray) -> np.ndarray:
        p = plant_of(x)
        span = p.pot_angle_at_one - p.pot_angle_at_zero
        seg = x[k + 1:].reshape(S, 2)
        theta = simulate_segments(p.pot_angle_at_zero + span * seg[:, 0], span * seg[:, 1], float(x[k]), dpad,
                                  h0, p, substeps)[:n]
        return (theta - p.pot_angle_at_zero) / span

    def residuals(x: np.ndarray) -> np.ndarray:
        try:
            r = simulate(x) - y
        except McsReplayError:  # a combination the plant rejects (e.g. stops crossed)
            return np.ones(n)
        return np.where(np.isfinite(r), r, 1.0)

    # the start: segments from the measured reading and its (smoothed) rate
    kernel = np.ones(9) / 9.0
    ys = np.convolve(np.pad(y, 4, mode="edge"), kernel, mode="valid")
    rate = np.gradient(ys, h0)
    x_params = np.array([getattr(p0, nm) for nm in names], dtype=np.float64)
    full_speed = p0.motor_speed_constant * p0.motor_voltage_max
    span0 = p0.pot_angle_at_one - p0.pot_angle_at_zero
    theta0 = p0.pot_angle_at_zero + span0 * y[0]
    on_stop = min(abs(theta0 - p0.stop_low), abs(theta0 - p0.stop_high)) <= 3.0 / _ADC * abs(span0)
    d_eq = float(equilibrium_duty(min(max(theta0, p0.stop_low), p0.stop_high), p0))
    omega0 = 0.0 if (on_stop or not math.isfinite(d_eq)) else full_speed * d_eq
    x0 = np.concatenate([x_params, [omega0], np.column_stack([y[starts], rate[starts]]).ravel()])
    lo = np.concatenate([[_bounds(nm, getattr(p0, nm), getattr(defaults, nm))[0] for nm in names], [0.0],
                         np.tile([-0.5, -50.0], S)])
    hi = np.concatenate([[_bounds(nm, getattr(p0, nm), getattr(defaults, nm))[1] for nm in names],
                         [2.0 * full_speed], np.tile([1.5, 50.0], S)])
    x0 = np.clip(x0, lo, hi)
    scale_params = np.array([abs(v) if v != 0 else max(abs(getattr(defaults, nm)), 1e-6)
                             for nm, v in zip(names, x_params, strict=True)])
    x_scale = np.concatenate([scale_params, [full_speed], np.tile([0.01, 0.2], S)])
    sparsity = lil_matrix((n, x0.size), dtype=np.int8)
    sparsity[:, : k + 1] = 1
    for s in range(S):
        sparsity[s * L: min((s + 1) * L, n), k + 1 + 2 * s: k + 3 + 2 * s] = 1
    res = least_squares(residuals, x0, bounds=(lo, hi), x_scale=x_scale, jac_sparsity=sparsity.tocsr(),
                        method="trf")
    p = plant_of(res.x)
    r = res.fun
    ssr = float(r @ r)
    sst = float(np.sum((y - y.mean()) ** 2))
    # covariance sigma² (JᵀJ)⁺ from the SVD of the column-scaled Jacobian (conditioning: not JᵀJ itself)
    J = (res.jac.toarray() if hasattr(res.jac, "toarray") else np.asarray(res.jac)) * x_scale[None, :]
    span_b = hi[:k] - lo[:k]
    active = np.asarray(res.active_mask[:k])  # least_squares: -1 at the lower bound, +1 at the upper
    at_lo = (res.x[:k] - lo[:k] <= _BOUND_TOLERANCE * span_b) | (active < 0)
    at_hi = (hi[:k] - res.x[:k] <= _BOUND_TOLERANCE * span_b) | (active > 0)
    at_bound = list(at_lo | at_hi)
    se, cov, se_notes = standard_errors(J, ssr, n - x0.size, x_scale, k, at_bound)
    correlated = []
    for i in range(k):
        for j in range(i + 1, k):
            if se[i] > 0 and se[j] > 0:
                c = float(cov[i, j] / (se[i] * se[j]))
                if abs(c) > CORRELATION_LIMIT:
                    correlated.append((names[i], names[j], c))
    before, after = identifiable_combinations(p0), identifiable_combinations(p)
    r2 = 1.0 - ssr / sst if sst > 0 else float("nan")
    problems = []
    if not r2 >= POOR_FIT_R2:
        problems.append(f"R² {r2:.4g} is below {POOR_FIT_R2:g}: the model does not explain the reading "
                        "(is it the helicopter's, with -u the command that moved it?)")
    for i, nm in enumerate(names):
        if at_bound[i]:
            side = "lower" if at_lo[i] else "upper"
            problems.append(f"{nm} ended at its {side} search bound "
                            f"({lo[i] if side == 'lower' else hi[i]:.4g}): the optimum may lie beyond it")
        elif se_notes[i] is not None:
            problems.append(f"{nm}: {se_notes[i]} (hold it, or fit a log that excites it)")
        elif se[i] > abs(res.x[i]):
            problems.append(f"{nm}: its standard error {se[i]:.3g} exceeds its value {res.x[i]:.3g}: "
                            "not determined by this log")
    return FitResult(
        names=names, params=p, start={nm: float(getattr(p0, nm)) for nm in names},
        default={nm: float(getattr(defaults, nm)) for nm in names},
        fitted={nm: float(getattr(p, nm)) for nm in names},
        stderr={nm: float(s) for nm, s in zip(names, se, strict=True)},
        rms=math.sqrt(ssr / n), r2=r2, n_ticks=n, n_segments=S,
        initial_motor_speed=float(res.x[k]), nfev=int(res.nfev + (res.njev or 0)), message=str(res.message),
        combinations={c: (before[c], after[c]) for c in before}, correlated=correlated,
        simulated=y + r, measured=y,
        stderr_notes={nm: note for nm, note in zip(names, se_notes, strict=True) if note is not None},
        problems=problems, bounds={nm: (float(lo[i]), float(hi[i])) for i, nm in enumerate(names)})


# --------------------------------------------------------------------------------------------------
# The job
# --------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class FitJob(Sampling):
    """Everything ``mcs-replay fit`` is asked to do (``read``, ``window``: :class:`~.sampling.Sampling`)."""

    log: Path
    """The input log."""
    measured: SignalSpec
    """``-m``: the measured reading."""
    command: SignalSpec
    """``-u``: the command sent."""
    plant: str = "helicopter"
    """The plant (only ``helicopter`` can be fitted)."""
    params: list[str] = field(default_factory=list)
    """The parameters to fit; empty: :data:`DEFAULT_FIT_PARAMS`."""
    plant_params: Path | None = None
    """A TOML file: the start and the held parameters."""
    segment_s: float = SEGMENT_S
    """The shooting segments' length, s."""
    out: Path | None = None
    """The parameter file (TOML) to write."""
    rrd: Path | None = None
    """``--rrd``: the measured and the fitted angle, the residual and the command (Rerun; ``-``: stdout)."""
    live: str | None = None
    """Stream the recording into a viewer too: ``spawn`` (``--spawn``) or a gRPC address (``--connect``)."""
    plot: Path | None = None
    """``--plot``: the same as a picture, ``.png``, ``.svg`` or ``.html`` (matplotlib)."""


def run_fit_job(job: FitJob, *, progress: Progress | None = None) -> FitResult:
    """Run one ``fit`` job: read the log, fit, write the parameter file, the recording and the picture.

    The outputs appear together or not at all (:func:`mcs_replay.io.atomic.output_set`); their paths are
    checked before the log is read.

    Parameters
    ----------
    job : FitJob
        What to do.
    progress : Progress, optional
        Told of each stage and of the file written.

    Returns
    -------
    FitResult
        The fit.

    Raises
    ------
    SpecError
        If the plant is not the helicopter, or a parameter is unknown.
    """
    from ..io.atomic import OutputPath, atomic_output, check_outputs, output_set
    from ..io.plot_writer import PLOT_SUFFIXES
    from ..io.rerun_writer import recording_file
    from ..sim.registry import get_plant, load_plant_params

    progress = progress or NullProgress()
    plant = get_plant(job.plant)
    if plant.name != "helicopter":
        raise SpecError(f"fit identifies the helicopter only, not the {plant.name}", where="--plant")
    if not (math.isfinite(job.segment_s) and job.segment_s > 0):
        raise SpecError(f"the segment length must be a positive number of seconds, got {job.segment_s!r}",
                        where="--segment")
    check_outputs([OutputPath(job.out, "-o", (".toml",), "the parameter file"),
                   OutputPath(recording_file(job.rrd), "--rrd", (".rrd",), "the Rerun recording"),
                   OutputPath(job.plot, "--plot", PLOT_SUFFIXES, "the plot")], [job.log])
    start = load_plant_params(plant, job.plant_params)
    progress.stage(f"reading {job.log}")
    sampled = sample_log(job.log, [job.measured, job.command], read=job.read, window=job.window, plant=plant,
                         by_axis=False, note=progress.info)
    grid, rate = sampled.grid, sampled.rate.rate_hz
    y, u = sampled.setpoints.values()
    names = list(job.params) or list(DEFAULT_FIT_PARAMS)
    progress.info(f"fitting {', '.join(names)} on {len(grid)} ticks at {rate:g} Hz")
    progress.stage("fitting")
    try:
        result = fit_helicopter(y, u, grid.h0, names=names, start=start, segment_s=job.segment_s)
    except InputError as e:
        raise e.at(source=str(job.log)) from None
    for problem in result.problems:
        warnings.warn(McsReplayWarning(f"poor fit of {job.log}: {problem}"), stacklevel=2)
    written: list[Path] = []
    with output_set():  # every output complete, then renamed together (or none)
        if job.out is not None:
            with atomic_output(job.out) as tmp:
                tmp.write_text(params_toml(result, source=str(job.log)))
            written.append(job.out)
        panels = _fit_panels(result, u)
        title = f"fit of {job.log.name}: {len(grid)} ticks at {rate:g} Hz, R² {result.r2:.6f}"
        if job.rrd is not None or job.live is not None:
            progress.stage(f"writing {job.rrd or 'to the viewer'}")
            _write_rrd(job.rrd, panels, grid, title, job.live)
            if recording_file(job.rrd) is not None:
                written.append(job.rrd)
        if job.plot is not None:
            progress.stage(f"drawing {job.plot}")
            _write_plot(job.plot, panels, grid, title)
            written.append(job.plot)
    for p in written:
        progress.info(f"wrote {p}")
    return result


_FIT_COLOR = (255, 127, 14)
"""The fitted simulation's color (the measured reading's: the recordings' ``MEASURED_COLOR``)."""


@dataclass(frozen=True, eq=False)
class _Curve:
    name: str
    values: np.ndarray  # shape (n,): one value per tick, in its panel's unit
    color: tuple[int, int, int]
    step: bool = False  # held over the tick (the command)
    dashed: bool = False  # in the picture (the measured reading, beside the fitted one)


def _fit_panels(result: FitResult, command: np.ndarray) -> list[tuple[str, str, str, list[_Curve]]]:
    """What the recording and the picture show, as (entity, title, y label with unit, curves): the
    measured and the fitted angle (the readings through the fitted pot mapping, rad), the residual (ADC
    counts) and the command."""
    from ..io.rerun_writer import MEASURED_COLOR, SETPOINT_COLOR

    p = result.params
    span = p.pot_angle_at_one - p.pot_angle_at_zero
    shooting = f"multiple shooting: each of the {result.n_segments} segments starts from its own fitted state"
    return [
        ("angle", f"angle: measured and fitted ({shooting})", "angle [rad]",
         [_Curve("fitted", p.pot_angle_at_zero + span * result.simulated, _FIT_COLOR),  # the measured on top
          _Curve("measured", p.pot_angle_at_zero + span * result.measured, MEASURED_COLOR, dashed=True)]),
        ("residual", f"residual: fitted − measured reading, RMS {result.rms_lsb:.3g} LSB", "residual [LSB]",
         [_Curve("residual", (result.simulated - result.measured) * _ADC, _FIT_COLOR)]),
        ("command", "the command sent (-u), held over each tick", "u [-1 to 1]",
         [_Curve("command", np.asarray(command, dtype=np.float64), SETPOINT_COLOR, step=True)]),
    ]


def _write_rrd(rrd: Path | None, panels: list[tuple[str, str, str, list[_Curve]]], grid: Any, title: str,
               live: str | None) -> None:
    """The panels of :func:`_fit_panels` as a Rerun recording on the log's timeline."""
    from ..io.rerun_writer import (
        Panel,
        PanelGroup,
        Series,
        is_relative_clock,
        recording_target,
        write_recording,
    )

    t = np.asarray(grid.t_ns, dtype=np.int64)
    series, views = [], []
    for entity, heading, ylabel, curves in panels:
        paths = [f"fit/{entity}/{c.name}" for c in curves]
        series += [Series(path, c.name, t, c.values, c.color, step=c.step)
                   for path, c in zip(paths, curves, strict=True)]
        views.append(Panel(f"{heading} — {ylabel}", tuple(paths)))
    with recording_target(rrd) as target:  # a file of the output set, stdout, or a viewer only
        write_recording(target, series, [PanelGroup("fit", tuple(views))], recording_name=title,
                        duration=is_relative_clock(grid.origin_ns), live=live)


def _write_plot(path: Path, panels: list[tuple[str, str, str, list[_Curve]]], grid: Any, title: str) -> None:
    """The panels of :func:`_fit_panels` as a picture."""
    from ..io.atomic import atomic_output
    from ..io.plot_writer import Line, PlotPanel, write_plot

    t = (np.asarray(grid.t_ns, dtype=np.int64) - grid.origin_ns) / 1e9
    drawn = [PlotPanel(heading, ylabel, [Line(c.name, t, c.values, c.color, step=c.step, dashed=c.dashed)
                                         for c in curves])
             for _, heading, ylabel, curves in panels]
    with atomic_output(path) as tmp:
        write_plot(tmp, drawn, title=title, suffix=path.suffix)


def params_toml(result: FitResult, source: str = "") -> str:
    """The fitted plant as a TOML parameter file that ``--plant-params`` loads (a flat table, SI units).

    Every parameter is written; the fitted ones carry their default and standard error in a comment
    (``unavailable`` with the reason where there is none). A poor fit says so in ``# POOR FIT:`` lines
    at the top, one per problem.

    Parameters
    ----------
    result : FitResult
        The fit.
    source : str
        The log fitted, named in the header.

    Returns
    -------
    str
        The file's text.
    """
    lines = [f"# helicopter parameters fitted by mcs-replay fit{' to ' + source if source else ''}",
             f"# residual RMS {result.rms:.4g} ({result.rms_lsb:.3g} LSB), R² {result.r2:.6f}, "
             f"{result.n_ticks} ticks",
             f"# fitted: {', '.join(result.names)}; every other value is the start's"]
    lines += [f"# POOR FIT: {problem}" for problem in result.problems]
    lines.append("")
    for name, value in dataclasses.asdict(result.params).items():
        line = f"{name} = {float(value)!r}"
        if name in result.fitted:
            note = result.stderr_notes.get(name)
            se = f"± unavailable ({note})" if note else f"± {result.stderr[name]:.3g}"
            line += f"  # fitted {se}; default {result.default[name]!r}"
        lines.append(line)
    return "\n".join(lines) + "\n"
