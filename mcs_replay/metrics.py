"""Metrics of a response against the setpoint it follows, on the tick grid.

Open-loop metrics (:func:`best_lag`, :func:`overshoot_pct`, :func:`rms`,
:func:`step_indices`) judge a reference generator's output against its
setpoint. Closed-loop metrics (:func:`closed_loop_metrics`,
:func:`step_metrics`, described by :data:`METRICS`) judge a plant's state --
simulated or recorded -- against the setpoint its controller was given: the
step-response figures of the paper's Sec. III-B, its ISTAE (eq. 24), the mean
square error of its Table III and the cumulative error of its Sec. IV.

**Steps** are found in the setpoint alone (:func:`detect_steps`), by amplitude,
rise window and hold time (:class:`StepDetection`), once per setpoint: every
run and the recorded response of one setpoint are measured on the same steps
(:func:`score_batch`). A sampled setpoint -- a 20 Hz PX4 attitude setpoint held
on a 250 Hz tick grid is a staircase -- has no step in each new sample.

**Undefined metrics** are NaN, never a number that only looks like one, and
say why (:attr:`Scores.undefined`): no step in the setpoint, a rise the ticks
do not resolve, a response that does not settle within the step's hold.

All inputs are arrays on the tick grid (shape (n,), float64); times in seconds.
Plain numpy: no file format, no plotting.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from .exceptions import McsReplayError, SpecError

if TYPE_CHECKING:  # scoring takes a batch; the metrics import no simulation at run time
    from .sim import SimBatch

__all__ = [
    "DEFAULT_DETECTION",
    "METRICS",
    "Metric",
    "Scores",
    "Step",
    "StepDetection",
    "Steps",
    "best_lag",
    "closed_loop_metrics",
    "detect_steps",
    "open_loop_summary",
    "overshoot_pct",
    "parse_step_detection",
    "r2_against",
    "rms",
    "score_batch",
    "scored_signals",
    "step_indices",
    "step_metrics",
    "undefined_notes",
]

RISE_LOW = 0.1
"""Rise time starts when the response has covered this fraction of the step."""
RISE_HIGH = 0.9
"""Rise time ends when the response has covered this fraction of the step."""
SETTLE_BAND = 0.02
"""Default settling band, as a fraction of the step size, around the step's target."""
STEP_THRESHOLD = 0.1
"""Smallest one-tick jump :func:`step_indices` and :func:`overshoot_pct` count, as a fraction of the range.

The closed-loop metrics find steps with :class:`StepDetection` instead."""


# --------------------------------------------------------------------------------------------------
# Open-loop metrics
# --------------------------------------------------------------------------------------------------

def rms(a: np.ndarray) -> float:
    """Root mean square.

    Parameters
    ----------
    a : numpy.ndarray
        Shape (n,), any unit.

    Returns
    -------
    float
        sqrt(mean(a²)), in the unit of ``a``; NaN when ``a`` is empty.
    """
    a = np.asarray(a, dtype=np.float64)
    return float(np.sqrt(np.mean(a * a))) if a.size else float("nan")


def best_lag(x: np.ndarray, q: np.ndarray, h0: float, max_lag_s: float = 1.0) -> float:
    """The delay, s, that best aligns ``q`` with ``x``: argmin over L of mean (q[k] - x[k-L])².

    Searched over whole ticks from 0 to ``max_lag_s`` and refined between ticks
    by a parabola through the three smallest errors.

    The errors of every lag come from one FFT cross-correlation and cumulative
    sums (O(n log n), not O(n × lags)); the lags whose error is within a
    rounding bound of the smallest, and their neighbours, are then computed
    directly, so the result is the direct search's to the last bit.

    Parameters
    ----------
    x : numpy.ndarray
        Shape (n,): the setpoint at each tick.
    q : numpy.ndarray
        Shape (n,): the generator's position at each tick, same unit.
    h0 : float
        Tick period, s.
    max_lag_s : float
        The longest delay searched, s.

    Returns
    -------
    float
        The delay, s (0 when ``x`` is constant or too short to search).
    """
    x = np.asarray(x, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    n = x.size
    lmax = int(min(round(max_lag_s / h0), n // 2))
    if lmax < 1 or np.ptp(x) == 0.0:
        return 0.0
    err = _lag_errors(x, q, lmax)
    i = int(np.argmin(err))
    frac = 0.0
    if 0 < i < lmax:
        a, b, c = err[i - 1], err[i], err[i + 1]
        den = a - 2.0 * b + c
        if den > 0:
            frac = 0.5 * (a - c) / den
    return float((i + frac) * h0)


_DIRECT_LAGS = 32
"""Up to this many lags, :func:`best_lag` computes every error directly."""


def _lag_error(x: np.ndarray, q: np.ndarray, lag: int) -> float:
    n = x.size
    return float(np.mean((q[lag:] - x[: n - lag]) ** 2))


def _next_fast_len(n: int) -> int:
    """The smallest 2^a 3^b 5^c >= ``n``: a length the FFT takes quickly."""
    best = 1 << max(0, (n - 1).bit_length())
    p5 = 1
    while p5 < best:
        p35 = p5
        while p35 < best:
            p = p35
            while p < n:
                p *= 2
            best = min(best, p)
            p35 *= 3
        p5 *= 5
    return best


def _lag_errors(x: np.ndarray, q: np.ndarray, lmax: int) -> np.ndarray:
    """mean (q[k] - x[k-L])² for L = 0..lmax: exact near the minimum, an upper-bounded estimate elsewhere.

    Every lag that could be the minimum or its neighbour holds the direct value
    (:func:`_lag_error`); the others hold the FFT estimate, which is above the
    smallest direct value by more than its rounding bound.
    """
    n = x.size
    if lmax < _DIRECT_LAGS or not (np.all(np.isfinite(x)) and np.all(np.isfinite(q))):
        return np.array([_lag_error(x, q, lag) for lag in range(lmax + 1)])
    lags = np.arange(lmax + 1)
    m = _next_fast_len(n + lmax + 1)  # numpy's FFT: no scipy import for a command's summary (start-up)
    cross = np.fft.irfft(np.fft.rfft(q, m) * np.conj(np.fft.rfft(x, m)), m)[: lmax + 1]  # sum_k q[k] x[k-L]
    q2 = np.cumsum((q * q)[::-1])[::-1]   # q2[L] = sum_{k >= L} q[k]²
    x2 = np.cumsum(x * x)                 # x2[j] = sum_{k <= j} x[k]²
    count = n - lags
    est = (q2[lags] + x2[n - 1 - lags] - 2.0 * cross) / count
    # rounding of the FFT and the sums: far below 1e-9 of the energy per term (generous on purpose)
    bound = 1e-9 * (q2[0] + x2[-1]) / count
    candidates = np.flatnonzero(est - bound <= np.min(est + bound))
    if candidates.size > _DIRECT_LAGS:
        return np.array([_lag_error(x, q, lag) for lag in range(lmax + 1)])
    err = est + bound  # an upper bound of every error not computed directly ...
    exact = set()
    for c in candidates:
        exact.update(int(j) for j in (c - 1, c, c + 1) if 0 <= j <= lmax)
    for j in exact:
        err[j] = _lag_error(x, q, j)
    # ... and above every candidate's direct value only if it is no candidate: make sure
    lowest = min(err[j] for j in candidates)
    outside = np.ones(lmax + 1, dtype=bool)
    outside[list(exact)] = False
    if np.any(est[outside] - bound[outside] <= lowest) or int(np.argmin(err)) not in set(candidates.tolist()):
        return np.array([_lag_error(x, q, lag) for lag in range(lmax + 1)])
    return err


def step_indices(x: np.ndarray, rel_threshold: float = 0.1) -> np.ndarray:
    """Ticks where the setpoint jumps by at least ``rel_threshold`` of its range in one tick.

    Parameters
    ----------
    x : numpy.ndarray
        Shape (n,): the setpoint at each tick.
    rel_threshold : float
        The smallest jump counted, as a fraction of ``max(x) - min(x)``.

    Returns
    -------
    numpy.ndarray
        Shape (m,), int64: the first tick of each new level (never 0).
    """
    x = np.asarray(x, dtype=np.float64)
    span = float(np.ptp(x)) if x.size else 0.0
    if span == 0.0:
        return np.array([], dtype=np.int64)
    return np.flatnonzero(np.abs(np.diff(x)) >= rel_threshold * span) + 1


def overshoot_pct(x: np.ndarray, q: np.ndarray, rel_threshold: float = 0.1,
                  start_value: float | None = None) -> float:
    """The largest overshoot of ``q`` past a step of ``x``, in % of the step (0 if none).

    Each step runs from a jump of ``x`` (see :func:`step_indices`; the first
    tick counts as a step from ``start_value`` when given) to the next; its
    overshoot is how far ``q`` goes past the new level in the step's direction.

    Parameters
    ----------
    x : numpy.ndarray
        Shape (n,): the setpoint at each tick.
    q : numpy.ndarray
        Shape (n,): the response, same unit.
    rel_threshold : float
        The smallest jump counted as a step, as a fraction of the setpoint's range.
    start_value : float, optional
        Where ``q`` started (q[0]); counts a step at tick 0 when it differs from ``x[0]``.

    Returns
    -------
    float
        The worst overshoot over the steps, % of the step size; 0 when there is no step.
    """
    x = np.asarray(x, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    starts = list(step_indices(x, rel_threshold))
    prev = {int(k): float(x[k - 1]) for k in starts}
    if start_value is not None and x.size and abs(x[0] - start_value) > 0:
        starts = [0, *starts]
        prev[0] = float(start_value)
    worst = 0.0
    for j, k in enumerate(starts):
        end = starts[j + 1] if j + 1 < len(starts) else x.size
        level, before = x[k], prev[k]
        size = level - before
        if size == 0.0:
            continue
        past = (q[k:end] - level) * np.sign(size)
        worst = max(worst, float(past.max()) / abs(size) * 100.0)
    return worst


# --------------------------------------------------------------------------------------------------
# Closed-loop metrics
# --------------------------------------------------------------------------------------------------

class Metric(NamedTuple):
    """One closed-loop metric as tables and docs show it.

    Attributes
    ----------
    name : str
        The key in the dict :func:`closed_loop_metrics` returns.
    unit : str
        Its unit; ``x`` stands for the unit of the setpoint and state, ``u`` for
        the unit of the controller's command, ``-`` for a pure number.
    description : str
        One line saying what it measures.
    lower_is_better : bool or None
        True when a smaller value is the better response; None when neither is
        (a count).
    """

    name: str
    unit: str
    description: str
    lower_is_better: bool | None


METRICS: tuple[Metric, ...] = (
    Metric("overshoot_pct", "%", "worst overshoot past a step's target, % of the step size", True),
    Metric("rise_time_s", "s", "mean over the steps of the 10-90 % rise time "
           "(undefined if any step's is: not reached, or not resolved by the ticks)", True),
    Metric("settling_time_s", "s",
           "mean over the steps of the time to stay within ±2 % of the step size of the target "
           "(undefined if any step does not settle within its hold)", True),
    Metric("n_steps", "-", "number of steps found in the setpoint, the same for every run "
           "(0: step metrics are undefined)", None),
    Metric("istae", "x·s^1.5", "ISTAE, paper eq. (24): ∫ √t |e| dt, t from the first tick, trapezoid", True),
    Metric("iae", "x·s", "IAE: ∫ |e| dt, trapezoid", True),
    Metric("mse", "x²", "mean square error over the ticks (the paper's Table III)", True),
    Metric("cumulative_error", "x", "Σ |e| over the ticks, no dt (the paper's Sec. IV)", True),
    Metric("effort_rms", "u", "RMS of the controller's command", True),
    Metric("effort_tv", "u", "total variation of the command: Σ |u[k+1] - u[k]|", True),
    Metric("saturation_s", "s", "time with the command at a limit or the simulation flagging saturation",
           True),
    Metric("diverged", "-", "1 if the state went non-finite or past the model's physical bounds, else 0",
           True),
)
"""Every key of :func:`closed_loop_metrics`'s dict, in table order, with unit and meaning.

The error is ``e = setpoint - response`` at each tick.
"""


def _as_1d(name: str, a: np.ndarray, n: int | None = None) -> np.ndarray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim != 1:
        raise McsReplayError(f"{name} must be a 1-D array, got shape {arr.shape}", where="metrics")
    if n is not None and arr.size != n:
        raise McsReplayError(f"{name} has {arr.size} samples, the time axis {n}", where="metrics")
    return arr


def _check_time(t_s: np.ndarray) -> np.ndarray:
    t = _as_1d("t_s", t_s)
    if t.size == 0:
        raise McsReplayError("no ticks to measure", where="metrics")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0.0):
        raise McsReplayError("t_s must be finite and strictly increasing", where="metrics")
    return t


def _check_pair(name: str, pair: tuple[float, float]) -> tuple[float, float]:
    lo, hi = (float(v) for v in pair)
    if not lo < hi:
        raise McsReplayError(f"{name} must be (low, high) with low < high, got ({lo}, {hi})",
                             where="metrics")
    return lo, hi


@dataclass(frozen=True)
class StepDetection:
    """The thresholds that decide what is a step of a setpoint (:func:`detect_steps`).

    A step is a change of the setpoint from one held level to another, of at
    least the amplitude, completed within the rise window. A sampled setpoint
    (a 20 Hz PX4 attitude setpoint on a 250 Hz tick grid) is a staircase: every
    new sample is a small jump held for one sample period. The hold time makes
    such increments of a ramp or a sine no steps; the rise window lets a fast
    move that spans a few samples count as one step.
    """

    min_amplitude: float = 0.1
    """The smallest step, as a fraction of the setpoint's range (its largest minus its smallest value over
    the ticks, with the level before tick 0 when one is given). Relative, so the same default fits
    radians, metres and the helicopter's readings. Default 0.1 (the old one-tick threshold)."""
    min_amplitude_abs: float = 1e-6
    """The smallest step in the setpoint's unit, a floor under ``min_amplitude``: a setpoint whose whole
    range is below it has no step. Default 1e-6 (1 µrad, 1 µm in SI units): above the rounding of logged
    float32 values (a constant PX4 ``q_d`` gives a roll that wanders by ~1e-8 rad), below any commanded
    step."""
    max_rise_s: float = 0.2
    """The setpoint must get from the old level to the new one within this time, s. Default 0.2 s: four
    samples of a 20 Hz stream, so a stick snapped over a few samples is one step, while a ramp that takes
    longer is not."""
    min_hold_s: float = 0.5
    """Both levels must be held this long, s, within the hold band: the new one from the tick it is reached,
    the old one before the change starts (or since the first tick, when the log starts sooner). Default
    0.5 s: ten samples of a 20 Hz stream (a staircase's increment is held one), and longer than the rise
    of the loops measured here (0.1-0.3 s), so the response's rise, overshoot and settling are seen
    within the hold."""
    hold_band: float = 0.02
    """A level is held while the setpoint stays within ``level ± hold_band · |step|``, as a fraction of the
    step's size. Default 0.02, the settling band (:data:`SETTLE_BAND`): a setpoint that moves more than
    that within its hold would keep a perfect response out of the band the settling time is measured in."""

    def __post_init__(self) -> None:
        checks = (("min_amplitude", 0.0 < self.min_amplitude <= 1.0, "in (0, 1]"),
                  ("min_amplitude_abs", self.min_amplitude_abs >= 0.0, ">= 0"),
                  ("max_rise_s", self.max_rise_s >= 0.0, ">= 0"),
                  ("min_hold_s", self.min_hold_s > 0.0, "> 0"),
                  ("hold_band", 0.0 < self.hold_band < 0.5, "in (0, 0.5)"))
        for name, ok, rule in checks:
            value = getattr(self, name)
            if not (ok and math.isfinite(value)):
                raise SpecError(f"{name} must be {rule}, got {value!r}", where="step detection")

    def describe(self) -> str:
        """The thresholds in one line, as outputs state them.

        Returns
        -------
        str
            E.g. ``steps: >= 10 % of the range (>= 1e-06), done within 0.2 s, levels held 0.5 s within ±2 %``.
        """
        return (f"steps: >= {self.min_amplitude * 100:g} % of the range (>= {self.min_amplitude_abs:g}), "
                f"done within {self.max_rise_s:g} s, levels held {self.min_hold_s:g} s "
                f"within ±{self.hold_band * 100:g} %")


DEFAULT_DETECTION = StepDetection()
"""The default thresholds (:class:`StepDetection`'s defaults)."""


def parse_step_detection(text: str | None) -> StepDetection:
    """Parse ``key=value,...`` (any of :class:`StepDetection`'s fields) over the defaults.

    For a command-line option such as ``--steps min_hold_s=0.3,hold_band=0.1``;
    parsing evaluates nothing (each value is a float literal).

    Parameters
    ----------
    text : str or None
        E.g. ``min_amplitude=0.05,max_rise_s=0.3``; None or empty gives the defaults.

    Returns
    -------
    StepDetection
        The thresholds.

    Raises
    ------
    SpecError
        On an unknown key, a value that is not a number or out of its range, or a key given twice.
    """
    fields = [f.name for f in dataclasses.fields(StepDetection)]
    values: dict[str, float] = {}
    for part in (text or "").split(","):
        part = part.strip()
        if not part:
            continue
        key, eq, value = (p.strip() for p in part.partition("="))
        if not eq or key not in fields:
            raise SpecError(f"{part!r} is not KEY=VALUE with KEY one of {', '.join(fields)}",
                            where="step detection")
        if key in values:
            raise SpecError(f"{key} is given twice", where="step detection")
        try:
            values[key] = float(value)
        except ValueError:
            raise SpecError(f"{key} must be a number, got {value!r}", where="step detection") from None
    return StepDetection(**values)


@dataclass(frozen=True)
class Step:
    """One step of a setpoint, on its tick grid."""

    tick: int
    """The step's first tick: where the setpoint leaves the old level (0 for a step from the level before
    tick 0)."""
    level_tick: int
    """The tick where the setpoint reaches the new level (``tick`` for a jump within one tick; later for a
    move over a few samples)."""
    end_tick: int
    """The last tick of the hold: the setpoint stays within the hold band of the new level from
    ``level_tick`` to here (inclusive)."""
    start: float
    """The old level, unit x."""
    to: float
    """The new level, unit x (the setpoint at ``level_tick``)."""


@dataclass(frozen=True)
class Steps:
    """The steps :func:`detect_steps` found in one setpoint, to measure every response on."""

    steps: tuple[Step, ...]
    """In time order; their windows (``tick`` to ``end_tick``) do not overlap."""
    n_ticks: int
    """The length of the tick grid they were found on."""
    reason: str
    """Why there is no step (empty when there are steps)."""
    detection: StepDetection
    """The thresholds used."""

    def __len__(self) -> int:
        return len(self.steps)

    def __iter__(self) -> Iterator[Step]:
        return iter(self.steps)

    def ticks(self) -> list[int]:
        """The first tick of each step.

        Returns
        -------
        list of int
            :attr:`Step.tick` of each step, in time order.
        """
        return [s.tick for s in self.steps]


def _run_end(x: np.ndarray, j: int, level: float, tol: float) -> int:
    """The last tick ``e >= j`` with ``|x[j..e] - level| <= tol`` throughout (``j - 1`` if none)."""
    n = x.size
    pos, chunk = j, 256
    while pos < n:
        seg = x[pos:pos + chunk]
        bad = np.flatnonzero(~(np.abs(seg - level) <= tol))
        if bad.size:
            return pos + int(bad[0]) - 1
        pos += chunk
        chunk *= 2
    return n - 1


def _step_to(t: np.ndarray, x: np.ndarray, k: int, j: int, frm: float, det: StepDetection,
             period: float, hold_need: float) -> tuple[int, Step | None]:
    """The step from level ``frm`` at tick ``k`` to level ``x[j]``, if the rules of :func:`detect_steps` hold.

    Returns how far it got (1 the way leaves the band or the new level is not held, 2 the new level
    held but not the old one, 3 a step) and the step (None below 3). The amplitude is checked by the caller.
    """
    to = float(x[j])
    size = abs(to - frm)
    tol = det.hold_band * size
    way = x[k:j + 1]
    if np.any(way < min(frm, to) - tol) or np.any(way > max(frm, to) + tol):
        return 1, None
    e = _run_end(x, j, to, tol)
    if t[e] - t[j] + period < hold_need:
        return 1, None
    if k > 0:
        first = int(np.searchsorted(t, t[k] - det.min_hold_s, side="left"))
        if not np.all(np.abs(x[first:k] - frm) <= tol):
            return 2, None
    # the step starts where the setpoint leaves the old level's band (small moves before are the hold)
    start = k + int(np.argmax(np.abs(x[k:j + 1] - frm) > tol))
    return 3, Step(int(start), int(j), int(e), frm, to)


def _first_step(t: np.ndarray, x: np.ndarray, k: int, js: Iterable[int], frm: float, det: StepDetection,
                period: float, hold_need: float, counted: int) -> tuple[int, Step | None]:
    """The first of the levels ``js`` that makes a step from tick ``k`` (:func:`_step_to`).

    Returns the furthest stage reached, counting only stages >= ``counted``, and the step (or None).
    """
    best = 0
    for j in js:
        got, step = _step_to(t, x, k, j, frm, det, period, hold_need)
        if got >= counted:
            best = max(best, got)
        if step is not None:
            return best, step
    return best, None


def _find_steps_reference(t: np.ndarray, x: np.ndarray, initial: float | None, amp_min: float,
                          det: StepDetection) -> tuple[list[Step], int]:
    """:func:`detect_steps`'s search tick by tick, as its docstring says (:func:`_find_steps`'s reference).

    Returns the steps and how far the best candidate got (0 none, 1 the amplitude within the rise
    window, 2 the new level held, 3 the old level held too).
    """
    n = t.size
    period = float(np.median(np.diff(t))) if n > 1 else 0.0
    hold_need = det.min_hold_s * (1.0 - 1e-9)
    rise_max = det.max_rise_s * (1.0 + 1e-9) + 1e-12
    # A change smaller than the tightest hold band neither starts a step nor breaks a hold.
    changes = np.flatnonzero(np.abs(np.diff(x)) > det.hold_band * amp_min) + 1
    starts = changes.tolist()
    if initial is not None and abs(x[0] - initial) >= amp_min:
        starts = [0, *starts]
    stage = 0           # how far the best candidate got: 1 amplitude, 2 new level held, 3 old level held
    found: list[Step] = []
    after = 0           # the next step starts at or after this tick
    ci = 0
    for k in starts:
        if k < after:
            continue
        frm = float(initial) if k == 0 else float(x[k - 1])
        # the levels reached within the rise window: k and the changes after it
        while ci < changes.size and changes[ci] <= k:
            ci += 1
        js = [k]
        cj = ci
        while cj < changes.size and t[changes[cj]] <= t[k] + rise_max:
            js.append(int(changes[cj]))
            cj += 1
        got, step = _first_step(t, x, k, [j for j in js if abs(float(x[j]) - frm) >= amp_min], frm, det,
                                period, hold_need, 1)
        stage = max(stage, got)
        if step is not None:
            found.append(step)
            after = step.end_tick + 1
    return found, stage


def _forward_extremes(x: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
    """max and min of ``x[i : i + m]`` for every ``i <= n - m`` (shape (n - m + 1,) each).

    By blocks of ``m`` (van Herk, Gil & Werman): the window from ``i`` is the suffix of its block and the
    prefix of the next, so two running extremes per block give every window's in O(n) -- the same
    numbers as a window-by-window search, without importing scipy.ndimage at start-up.
    """
    n = x.size
    k = -(-n // m)
    out = []
    for op, pad in ((np.maximum, -np.inf), (np.minimum, np.inf)):
        blocks = np.full(k * m, pad)
        blocks[:n] = x
        blocks = blocks.reshape(k, m)
        prefix = op.accumulate(blocks, axis=1).ravel()
        suffix = op.accumulate(blocks[:, ::-1], axis=1)[:, ::-1].ravel()
        out.append(op(suffix[: n - m + 1], prefix[m - 1: n]))
    return out[0], out[1]


def _find_steps(t: np.ndarray, x: np.ndarray, initial: float | None, amp_min: float,
                det: StepDetection) -> tuple[list[Step], int]:
    """:func:`_find_steps_reference`'s steps, looking only where a level can be held.

    A new level ``x[j]`` can be held only if ``x`` stays within ``hold_band · range`` of it over the
    ``m`` ticks that a hold of ``min_hold_s`` spans at least (the band of any step is narrower): a
    necessary condition found for every tick at once with running extremes, so a sine or a ramp
    sampled at 250 Hz costs O(n), not O(n × ticks in the rise window). The stage (for the reason
    when there is no step) is the reference's with "the amplitude within the rise window" taken over
    every tick of the window.
    """
    n = t.size
    period = float(np.median(np.diff(t))) if n > 1 else 0.0
    longest = float(np.max(np.diff(t))) if n > 1 else 0.0
    rise_max = det.max_rise_s * (1.0 + 1e-9) + 1e-12
    hold_need = det.min_hold_s * (1.0 - 1e-9)
    changes = np.flatnonzero(np.abs(np.diff(x)) > det.hold_band * amp_min) + 1
    starts = changes
    if initial is not None and abs(x[0] - initial) >= amp_min:
        starts = np.concatenate(([0], changes))
    if starts.size == 0 or n < 2:
        return [], 0
    span = float(np.max(x) - np.min(x)) if initial is None else \
        float(max(np.max(x), initial) - min(np.min(x), initial))
    # stage 1: some change of at least amp_min is done within the rise window
    r = max(1, int(np.searchsorted(t, t[0] + rise_max, side="right")))   # ticks in a rise window, about
    r = min(n, r + 1)
    hi_r, lo_r = _forward_extremes(np.concatenate((x, np.full(r, x[-1]))), r + 1)
    base = np.where(starts == 0, initial if initial is not None else x[0], x[np.maximum(starts - 1, 0)])
    stage = int(np.any((hi_r[starts] - base >= amp_min) | (base - lo_r[starts] >= amp_min)))
    # ticks where a level can be held
    # a hold of min_hold_s spans at least m ticks (see the reference's test: t[e] - t[j] + period)
    m = n + 1 if longest <= 0 else max(1, int(np.floor((hold_need - period) / longest + 1.0 - 1e-6)))
    if m > n:
        return [], stage
    hi, lo = _forward_extremes(x, m)
    reach = det.hold_band * span
    holdable = np.zeros(n, dtype=bool)
    holdable[: n - m + 1] = (hi - x[: n - m + 1] <= reach) & (x[: n - m + 1] - lo <= reach)
    cand = np.union1d(starts, changes)
    cand = cand[holdable[cand]]
    if cand.size == 0:
        return [], stage
    t_cand = t[cand]
    # a start k is worth looking at only if a holdable level comes within its rise window
    nxt = np.searchsorted(cand, starts, side="left")
    ok = nxt < cand.size
    ok[ok] &= t_cand[nxt[ok]] <= t[starts[ok]] + rise_max
    found: list[Step] = []
    after = 0
    for k in starts[ok].tolist():
        if k < after:
            continue
        frm = float(initial) if k == 0 else float(x[k - 1])
        lo_i = int(np.searchsorted(cand, k, side="left"))
        hi_i = int(np.searchsorted(t_cand, t[k] + rise_max, side="right"))
        if hi_i <= lo_i:
            continue
        js = cand[lo_i:hi_i]
        js = js[np.abs(x[js] - frm) >= amp_min]
        # (stage 1 is the rise window's, found above)
        got, step = _first_step(t, x, k, js.tolist(), frm, det, period, hold_need, 2)
        stage = max(stage, got)
        if step is not None:
            found.append(step)
            after = step.end_tick + 1
    return found, stage


def detect_steps(t_s: np.ndarray, setpoint: np.ndarray, detection: StepDetection | None = None, *,
                 initial: float | None = None) -> Steps:
    """The steps of a setpoint, from the setpoint alone (see :class:`StepDetection`).

    A step at tick ``k`` goes from the level ``x[k-1]`` to the level ``x[j]``
    reached at a tick ``j >= k`` with ``t[j] - t[k] <= max_rise_s``, where:

    - ``|x[j] - x[k-1]| >= max(min_amplitude · range, min_amplitude_abs)``;
    - on the way (ticks ``k..j``) the setpoint stays between the two levels,
      widened by the hold band;
    - the new level is held: ``x`` stays within ``x[j] ± hold_band·|step|``
      from ``j`` for at least ``min_hold_s`` (counted in ticks × the tick
      period); the hold ends at the last tick before it leaves the band;
    - the old level was held too: ``x`` is within ``x[k-1] ± hold_band·|step|``
      over the ``min_hold_s`` before tick ``k`` (or since tick 0).

    For each ``k`` the first such ``j`` is taken, and the step's first tick is
    the first of ``k..j`` outside the old level's band (changes within it
    belong to the old level's hold); the search then goes on after the hold,
    so the steps' windows do not overlap. With ``initial`` given,
    tick 0 is a step from ``initial`` when the above holds with ``x[-1] =
    initial`` (held before the log started): a plant that starts away from its
    first setpoint (the paper's step experiments). Without it, the setpoint
    alone decides and tick 0 is never a step.

    Parameters
    ----------
    t_s : numpy.ndarray
        Shape (n,), s: the tick times, strictly increasing (any origin).
    setpoint : numpy.ndarray
        Shape (n,), unit x: the setpoint at each tick.
    detection : StepDetection, optional
        The thresholds (default :data:`DEFAULT_DETECTION`).
    initial : float, optional
        Unit x: the level before tick 0.

    Returns
    -------
    Steps
        The steps, with the reason when there is none.

    Raises
    ------
    McsReplayError
        When the arrays are not 1-D of one length or ``t_s`` is not strictly increasing.
    """
    t = _check_time(t_s)
    n = t.size
    x = _as_1d("setpoint", setpoint, n)
    det = detection or DEFAULT_DETECTION

    def none(reason: str) -> Steps:
        return Steps((), n, reason, det)

    bad = int(np.count_nonzero(~np.isfinite(x)))
    if bad:
        return none(f"the setpoint is not finite at {bad} of {n} ticks")
    if initial is not None and not math.isfinite(initial):
        initial = None
    lo, hi = float(np.min(x)), float(np.max(x))
    if initial is not None:
        lo, hi = min(lo, initial), max(hi, initial)
    span = hi - lo
    amp_min = max(det.min_amplitude * span, det.min_amplitude_abs)
    if span < amp_min or span == 0.0:
        return none(f"the setpoint is constant (its range, {span:.3g}, is below the smallest step, "
                    f"{det.min_amplitude_abs:g})")
    found, stage = _find_steps(t, x, initial, amp_min, det)
    if found:
        return Steps(tuple(found), n, "", det)
    pct = f"{det.min_amplitude * 100:g} % of the setpoint's range {span:.3g}"
    if stage == 0:
        return none(f"no change of at least {amp_min:.3g} ({pct}) is completed within {det.max_rise_s:g} s: "
                    "the setpoint moves smoothly or in small increments (a ramp, a sine, a staircase)")
    if stage == 1:
        return none(f"no change of at least {amp_min:.3g} ({pct}) is then held for {det.min_hold_s:g} s "
                    f"within ±{det.hold_band * 100:g} % of its size: the setpoint keeps moving")
    return none(f"no change of at least {amp_min:.3g} ({pct}) starts from a level held for "
                f"{det.min_hold_s:g} s within ±{det.hold_band * 100:g} % of its size")


def _first_crossing(t: np.ndarray, g: np.ndarray, level: float) -> tuple[float, int]:
    """First time ``g`` reaches ``level``, linearly interpolated, and the first tick at or past it.

    ``(t[0], 0)`` if it starts there, ``(NaN, -1)`` if it never gets there.
    """
    hit = g >= level
    if not hit.any():
        return float("nan"), -1
    k = int(np.argmax(hit))
    if k == 0:
        return float(t[0]), 0
    g0, g1 = g[k - 1], g[k]
    return float(t[k - 1] + (t[k] - t[k - 1]) * (level - g0) / (g1 - g0)), k


def _one_step(t: np.ndarray, y: np.ndarray, frm: float, to: float,
              band: float) -> tuple[dict[str, float], dict[str, str]]:
    """Overshoot, rise and settling of ``y`` over one step's window (see :func:`step_metrics`)."""
    nan = float("nan")
    size = to - frm
    sign = 1.0 if size > 0 else -1.0
    mag = abs(size)
    rel = t - t[0]
    hold = f"{rel[-1]:.3g} s after the step's start" if rel.size > 1 else "on the step's one tick"
    bad = int(np.count_nonzero(~np.isfinite(y)))
    if bad:
        why = (f"the response is not finite at {bad} of the step's {y.size} ticks "
               "(a gap in the record, or it diverged)")
        return ({"overshoot_pct": nan, "rise_time_s": nan, "settling_time_s": nan, "t10_s": nan,
                 "t90_s": nan}, {"overshoot_pct": why, "rise_time_s": why, "settling_time_s": why})
    undefined: dict[str, str] = {}
    # Progress along the step, in the step's unit: 0 at `from`, `mag` at the target.
    g = (y - frm) * sign
    overshoot = max(0.0, float(np.max(g - mag)) / mag * 100.0)
    t10, k10 = _first_crossing(rel, g, RISE_LOW * mag)
    t90, k90 = _first_crossing(rel, g, RISE_HIGH * mag)
    rise = t90 - t10
    if k90 < 0:
        rise = nan
        undefined["rise_time_s"] = ("the response does not reach 90 % of the step before the setpoint's "
                                    f"hold ends ({hold})")
    elif k90 == 0:
        rise = nan
        undefined["rise_time_s"] = ("the response is past 90 % of the step at the step's first tick: "
                                    "it rose within a tick, or moved before the setpoint")
    elif k10 == 0:
        rise = nan
        undefined["rise_time_s"] = ("the response is past 10 % of the step at the step's first tick "
                                    "(it moved before the setpoint): the start of its rise is not seen")
    elif k10 == k90:
        rise = nan
        undefined["rise_time_s"] = ("the response crosses 10 % and 90 % of the step between two ticks "
                                    "(a jump, or a held sample of a slower record): its rise is not resolved")
    tol = band * mag
    dist = np.abs(y - to) - tol
    outside = ~(dist <= 0.0)
    if not outside.any():
        settling = 0.0
    else:
        j = int(np.flatnonzero(outside)[-1])
        if j == y.size - 1:
            settling = nan
            undefined["settling_time_s"] = (f"the response is not within ±{band * 100:g} % of the step "
                                            f"when the setpoint's hold ends ({hold})")
        else:
            d0, d1 = dist[j], dist[j + 1]
            settling = float(rel[j] + (rel[j + 1] - rel[j]) * d0 / (d0 - d1))
    return ({"overshoot_pct": overshoot, "rise_time_s": rise, "settling_time_s": settling,
             "t10_s": t10, "t90_s": t90}, undefined)


def _resolve_steps(t: np.ndarray, x: np.ndarray, y: np.ndarray, steps: Steps | None,
                   detection: StepDetection | None, initial: float | None) -> Steps:
    if steps is not None:
        if steps.n_ticks != t.size:
            raise McsReplayError(f"the steps were found on {steps.n_ticks} ticks, the time axis has {t.size}",
                                 where="metrics")
        return steps
    if initial is None and y.size:
        initial = float(y[0])
    return detect_steps(t, x, detection, initial=initial)


def step_metrics(t_s: np.ndarray, setpoint: np.ndarray, response: np.ndarray, *,
                 steps: Steps | None = None, detection: StepDetection | None = None,
                 initial: float | None = None, settle_band: float = SETTLE_BAND) -> list[dict[str, Any]]:
    """Overshoot, rise time and settling time of the response at each step of the setpoint.

    **Steps** are ``steps`` when given -- found once per setpoint by
    :func:`detect_steps`, so every run and the recorded response of one setpoint
    are measured on the same steps -- else found here in ``setpoint`` with
    ``detection``, the level before tick 0 being ``initial`` (default
    ``response[0]``, the plant's initial state: a plant that starts away from
    its first setpoint makes a step at tick 0). A step goes ``from`` the old
    level ``to`` the new one (the setpoint's levels, not the response's); its
    *window* runs from its first tick (where the setpoint leaves the old level)
    to the end of its hold (the last tick the setpoint is within the hold band
    of the new level). Every time below is measured from the step's first tick,
    and only the window's ticks are looked at.

    **Overshoot**: how far the response goes past ``to`` in the step's
    direction, at its worst over the window, in % of ``|to - from|``; 0 when it
    never passes ``to``.

    **Rise time** (10-90 %): ``t90 - t10``, where ``t10`` and ``t90`` are the
    first times, from the step's start, at which the response has covered 10 %
    and 90 % of the way from ``from`` to ``to``, linearly interpolated between
    ticks (0 when the first tick is already past the level). **Undefined** (NaN,
    with the reason) when the response does not reach 90 % within the window;
    when it is past 10 % at the window's first tick (it moved before the
    setpoint, or rose within the tick); and when it crosses 10 % and 90 %
    between the same two ticks -- a jump, or a held sample of a slower record
    (a 20 Hz attitude on a 250 Hz grid): the ticks do not resolve its rise, and
    a number there would be an artefact of the grid (the old "rise time 0").

    **Settling time** (2 %): the time at which the response enters, for the
    last time within the window, the band ``to ± settle_band·|to - from|`` --
    the end of its last excursion outside the band, linearly interpolated
    between the last tick outside and the next tick. 0 when it never leaves
    the band. The band is around the step's target (the setpoint), not the
    response's final value, so a steady-state offset larger than the band means
    the step never settles. **Undefined** when the response is outside the band
    at the window's last tick: it did not settle within the hold. The metric
    cannot see past the window: a response that enters the band only on the
    window's last ticks counts as settled there.

    A response that is not finite anywhere in a step's window (a gap in a
    record, a diverged run) makes that step's three metrics undefined.

    Parameters
    ----------
    t_s : numpy.ndarray
        Shape (n,), s: the tick times, strictly increasing (any origin).
    setpoint : numpy.ndarray
        Shape (n,), unit x: the setpoint the controller was given at each tick.
    response : numpy.ndarray
        Shape (n,), unit x: the state at each tick.
    steps : Steps, optional
        The steps to measure on (:func:`detect_steps` on this ``t_s`` and ``setpoint``).
    detection : StepDetection, optional
        The thresholds used when ``steps`` is not given (default :data:`DEFAULT_DETECTION`).
    initial : float, optional
        Unit x: the level before tick 0 when ``steps`` is not given (default ``response[0]``).
    settle_band : float
        The half-width of the settling band, as a fraction of the step size.

    Returns
    -------
    list of dict
        One dict per step, in time order, with keys ``tick`` (int: the step's
        first tick), ``start_s`` (s from the first tick of ``t_s``), ``end_s``
        (the window's last tick, s from the first tick of ``t_s``), ``from``,
        ``to`` (unit x), ``overshoot_pct`` (%), ``rise_time_s``,
        ``settling_time_s``, ``t10_s``, ``t90_s`` (s from the step's start;
        NaN where undefined) and ``undefined`` (dict: metric name -> why it is
        NaN; empty when all are defined). Empty when the setpoint has no step.

    Raises
    ------
    McsReplayError
        When the arrays are not 1-D of one length, ``t_s`` is not strictly
        increasing, ``steps`` were found on another number of ticks or
        ``settle_band`` is not positive.
    """
    t = _check_time(t_s)
    n = t.size
    x = _as_1d("setpoint", setpoint, n)
    y = _as_1d("response", response, n)
    if not settle_band > 0.0:
        raise McsReplayError(f"settle_band must be > 0, got {settle_band}", where="metrics")
    found = _resolve_steps(t, x, y, steps, detection, initial)
    out: list[dict[str, Any]] = []
    for s in found:
        a, b = s.tick, s.end_tick + 1
        values, undefined = _one_step(t[a:b], y[a:b], s.start, s.to, settle_band)
        out.append({"tick": s.tick, "start_s": float(t[a] - t[0]), "end_s": float(t[b - 1] - t[0]),
                    "from": s.start, "to": s.to, **values, "undefined": undefined})
    return out


class Scores(dict[str, float]):
    """What :func:`closed_loop_metrics` returns: metric name -> float, in :data:`METRICS` order.

    A plain dict of floats (so ``{**scores}`` and ``scores["iae"]`` work as they
    always did) that also says why each NaN is one.

    Attributes
    ----------
    undefined : dict
        Metric name -> why it is NaN, for every NaN value.
    not_applicable : frozenset of str
        The names in ``undefined`` whose reason is the setpoint or an input not
        given (no step in the setpoint, no command): the same for every run of
        the setpoint, so a ranking skips them instead of counting them as the
        worst value. The other NaNs (a step that did not settle, a run that
        diverged) are the response's fault.
    steps : list of dict
        The per-step metrics (:func:`step_metrics`) the step metrics summarise.
    """

    undefined: dict[str, str]
    not_applicable: frozenset[str]
    steps: list[dict[str, Any]]

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.undefined = {}
        self.not_applicable = frozenset()
        self.steps = []


_STEP_KEYS = ("overshoot_pct", "rise_time_s", "settling_time_s")


def _summarise_steps(found: Steps, per_step: list[dict[str, Any]]) -> tuple[dict[str, float], dict[str, str]]:
    """The step metrics of :data:`METRICS` over the steps, and why each NaN is one."""
    nan = float("nan")
    if not per_step:
        why = f"no step in the setpoint: {found.reason}"
        return ({"overshoot_pct": nan, "rise_time_s": nan, "settling_time_s": nan, "n_steps": 0.0},
                {k: why for k in _STEP_KEYS})
    out: dict[str, float] = {}
    undefined: dict[str, str] = {}
    total = len(per_step)
    for key, agg in (("overshoot_pct", np.max), ("rise_time_s", np.mean), ("settling_time_s", np.mean)):
        values = [s[key] for s in per_step]
        out[key] = float(agg(values))
        failing = [(i, s) for i, s in enumerate(per_step) if key in s["undefined"]]
        if failing:
            i, s = failing[0]
            more = f" (and {len(failing) - 1} more)" if len(failing) > 1 else ""
            undefined[key] = f"step {i + 1} of {total} (at {s['start_s']:.3f} s){more}: {s['undefined'][key]}"
    out["n_steps"] = float(total)
    return out, undefined


def _trapezoid(f: np.ndarray, t: np.ndarray) -> float:
    return float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(t))) if t.size > 1 else 0.0


def _other_metrics(t: np.ndarray, x: np.ndarray, y: np.ndarray, command: np.ndarray | None,
                   command_limits: tuple[float, float] | None, saturated: np.ndarray | None,
                   bounds: tuple[float, float] | None) -> tuple[dict[str, float], dict[str, str], set[str]]:
    """Every metric of :data:`METRICS` but the step metrics; why each NaN is one; the not-applicable ones."""
    n = t.size
    nan = float("nan")
    undefined: dict[str, str] = {}
    not_applicable: set[str] = set()
    tr = t - t[0]
    abs_e = np.abs(x - y)
    istae = _trapezoid(np.sqrt(tr) * abs_e, tr)
    iae = _trapezoid(abs_e, tr)
    mse = float(np.mean(abs_e * abs_e))
    cumulative = float(np.sum(abs_e))
    bad_e = int(np.count_nonzero(~np.isfinite(abs_e)))
    if bad_e:
        why = f"the error is not finite at {bad_e} of {n} ticks (the response diverged, or the setpoint)"
        undefined.update({k: why for k in ("istae", "iae", "mse", "cumulative_error")})

    u = None if command is None else _as_1d("command", command, n)
    effort_rms = nan if u is None else rms(u)
    effort_tv = nan if u is None else float(np.sum(np.abs(np.diff(u))))
    if u is None:
        undefined.update({k: "no command given" for k in ("effort_rms", "effort_tv")})
        not_applicable.update(("effort_rms", "effort_tv"))
    elif not np.all(np.isfinite(u)):
        why = f"the command is not finite at {int(np.count_nonzero(~np.isfinite(u)))} of {n} ticks"
        undefined.update({k: why for k in ("effort_rms", "effort_tv")})

    flags = None
    if command_limits is not None:
        if u is None:
            raise McsReplayError("command_limits needs the command", where="metrics")
        lo, hi = _check_pair("command_limits", command_limits)
        eps = 1e-9 * (hi - lo)
        flags = (u <= lo + eps) | (u >= hi - eps)
    if saturated is not None:
        given = _as_1d("saturated", saturated, n) != 0.0
        flags = given if flags is None else flags | given
    saturation = nan if flags is None else float(np.sum(np.diff(t)[flags[:-1]]))
    if flags is None:
        undefined["saturation_s"] = "neither command limits nor saturation flags given"
        not_applicable.add("saturation_s")

    diverged = not bool(np.all(np.isfinite(y)))
    if bounds is not None:
        blo, bhi = _check_pair("bounds", bounds)
        diverged = diverged or bool(np.any((y < blo) | (y > bhi)))
    return ({"istae": istae, "iae": iae, "mse": mse, "cumulative_error": cumulative,
             "effort_rms": effort_rms, "effort_tv": effort_tv, "saturation_s": saturation,
             "diverged": 1.0 if diverged else 0.0}, undefined, not_applicable)


def _scores(steps_part: tuple[dict[str, float], dict[str, str]], per_step: list[dict[str, Any]],
            other: tuple[dict[str, float], dict[str, str], set[str]]) -> Scores:
    """The step part and the rest in one :class:`Scores`, each NaN with its reason."""
    values = {**steps_part[0], **other[0]}
    out = Scores((m.name, values[m.name]) for m in METRICS)
    reasons = {**steps_part[1], **other[1]}
    out.undefined = {m.name: reasons[m.name] for m in METRICS
                     if m.name in reasons and math.isnan(out[m.name])}
    na = set(other[2])
    if not per_step:
        na.update(_STEP_KEYS)
    out.not_applicable = frozenset(na & set(out.undefined))
    out.steps = per_step
    return out


def closed_loop_metrics(t_s: np.ndarray, setpoint: np.ndarray, response: np.ndarray, *,
                        command: np.ndarray | None = None,
                        command_limits: tuple[float, float] | None = None,
                        saturated: np.ndarray | None = None,
                        bounds: tuple[float, float] | None = None,
                        steps: Steps | None = None,
                        detection: StepDetection | None = None,
                        initial: float | None = None,
                        settle_band: float = SETTLE_BAND) -> Scores:
    """Every closed-loop metric of one run (see :data:`METRICS` for keys and units).

    The error is ``e[k] = setpoint[k] - response[k]``.

    **Integrals** (``istae``, ``iae``) use the trapezoid rule over the ticks,
    from the first to the last: the response is a continuous physical state
    sampled at the ticks, so the trapezoid is second-order accurate where the
    error is smooth, where a rectangle rule (``h·Σ|e|``) is biased by O(h)
    everywhere. A step of the setpoint between two ticks is smeared over one
    tick either way (at most h·|step|/2 of IAE per step), and a response equal
    to its setpoint gives exactly 0. ISTAE is the paper's eq. (24),
    ``∫ √t |e(t)| dt`` with t measured from the first tick, cut at the last
    tick. On a uniform grid of period h, ``iae = h·(cumulative_error - (|e[0]| +
    |e[-1]|)/2)``.

    **Sums over the ticks**: ``mse`` = mean of e² (the paper's Table III),
    ``cumulative_error`` = Σ|e| with no dt (the paper's Sec. IV, e.g. 105.49
    over 12.25 s at 200 Hz), ``effort_rms`` = RMS of the command,
    ``effort_tv`` = Σ|u[k+1] - u[k]|.

    **Saturation**: tick k counts as saturated when ``saturated[k]`` is set, or
    when ``command[k]`` is at or beyond a limit of ``command_limits`` (within
    1e-9 of the limits' span); either or both may be given. The command is held
    from one tick to the next, so ``saturation_s`` = Σ over saturated ticks
    k < n-1 of ``t[k+1] - t[k]`` (the last tick's interval lies past the run).
    NaN when neither is given.

    **Divergence**: ``diverged`` is 1.0 when any response is non-finite or, with
    ``bounds``, strictly outside them; else 0.0. The other metrics are computed
    as they are: a response that went NaN makes the integrals and sums NaN.

    **Step metrics** (``overshoot_pct``, ``rise_time_s``, ``settling_time_s``)
    come from :func:`step_metrics` on ``steps`` (or the steps found with
    ``detection`` and ``initial``, as there): the worst (largest) overshoot and
    the mean rise and settling times over the steps, NaN if any step's is
    undefined (e.g. one did not settle within its hold); ``n_steps`` counts the
    steps. For a setpoint without steps (a sine, a ramp, a sampled staircase of
    small increments) they are NaN and ``n_steps`` is 0: only the integral
    metrics are meaningful.

    **Undefined values.** Every NaN comes with its reason in the result's
    :attr:`Scores.undefined` (``"no step in the setpoint: ..."``, ``"step 2 of
    5 (at 3.100 s): the response is not within ±2 % of the step when the
    setpoint's hold ends (0.6 s after the step's start)"``, ``"no command
    given"``); :attr:`Scores.not_applicable`
    names those that are the setpoint's or the caller's, not the response's.

    Parameters
    ----------
    t_s : numpy.ndarray
        Shape (n,), s: the tick times, strictly increasing; eq. (24)'s t is
        ``t_s - t_s[0]``.
    setpoint : numpy.ndarray
        Shape (n,), unit x: the value the controller was commanded at each tick.
    response : numpy.ndarray
        Shape (n,), unit x: the state at each tick (simulated or measured).
    command : numpy.ndarray, optional
        Shape (n,), unit u: the controller's output at each tick.
    command_limits : tuple of float, optional
        (low, high), unit u: the limits the command is clipped to. Needs ``command``.
    saturated : numpy.ndarray, optional
        Shape (n,), bool or 0/1: saturation flags given by the simulation
        (e.g. a rotor at its speed limit).
    bounds : tuple of float, optional
        (low, high), unit x: the physical bounds of the state.
    steps : Steps, optional
        The setpoint's steps (:func:`detect_steps` on this ``t_s`` and ``setpoint``).
    detection : StepDetection, optional
        The thresholds used when ``steps`` is not given (see :func:`step_metrics`).
    initial : float, optional
        Unit x: the level before tick 0 when ``steps`` is not given (default ``response[0]``).
    settle_band : float
        The settling band's half-width, as a fraction of the step size.

    Returns
    -------
    Scores
        Name -> float for every entry of :data:`METRICS`, in that order, with
        the reasons of its NaNs and the per-step metrics.

    Raises
    ------
    McsReplayError
        When the arrays are not 1-D of one length, ``t_s`` is not strictly
        increasing, a (low, high) pair has low >= high, ``command_limits`` is
        given without ``command``, ``steps`` were found on another grid or
        ``settle_band`` is out of range.
    """
    t = _check_time(t_s)
    n = t.size
    x = _as_1d("setpoint", setpoint, n)
    y = _as_1d("response", response, n)
    found = _resolve_steps(t, x, y, steps, detection, initial)
    per_step = step_metrics(t, x, y, steps=found, settle_band=settle_band)
    return _scores(_summarise_steps(found, per_step), per_step,
                   _other_metrics(t, x, y, command, command_limits, saturated, bounds))


def open_loop_summary(t_s: np.ndarray, x: np.ndarray, q: np.ndarray, qd: np.ndarray,
                      h0: float, *, detection: StepDetection | None = None) -> dict[str, Any]:
    """The three numbers ``filter`` and ``demo`` print per generator.

    Parameters
    ----------
    t_s : numpy.ndarray
        Shape (n,), s: the ticks.
    x : numpy.ndarray
        Shape (n,): the setpoint held at each tick.
    q : numpy.ndarray
        Shape (n,): the generator's position, same unit; ``q[0]`` is where it started.
    qd : numpy.ndarray
        Shape (n,): its velocity, unit/s.
    h0 : float
        The tick period, s.
    detection : StepDetection, optional
        What counts as a step (default :data:`DEFAULT_DETECTION`).

    Returns
    -------
    dict
        ``lag_s`` (:func:`best_lag`), ``overshoot_pct`` (the worst over the setpoint's
        steps, :func:`step_metrics` with ``q[0]`` as the level before tick 0; NaN when
        it has none), ``n_steps``, ``rms_qd`` (unit/s), all floats, and ``undefined``
        (dict: metric name -> why it is NaN, e.g. ``overshoot_pct`` when there is no step).
    """
    found = detect_steps(t_s, x, detection, initial=float(q[0]) if len(q) else None)
    steps = step_metrics(t_s, x, q, steps=found)
    over = float(np.max([s["overshoot_pct"] for s in steps])) if steps else float("nan")
    undefined = {}
    if not steps:
        undefined["overshoot_pct"] = f"no step in the setpoint: {found.reason}"
    elif math.isnan(over):
        undefined["overshoot_pct"] = next(s["undefined"]["overshoot_pct"] for s in steps
                                          if "overshoot_pct" in s["undefined"])
    return {"lag_s": best_lag(x, q, h0), "overshoot_pct": over, "n_steps": float(len(steps)),
            "rms_qd": rms(qd), "undefined": undefined}


def score_batch(batch: SimBatch, plant: Any, setpoints: dict[str, np.ndarray],
                measured: dict[str, np.ndarray], t_s: np.ndarray, *,
                detection: StepDetection | None = None,
                settle_band: float = SETTLE_BAND) -> list[dict[str, Any]]:
    """Score every run of a batch per axis, and the recorded response where there is one.

    The steps of each setpoint are found ONCE, from the setpoint alone
    (:func:`detect_steps`, no level before tick 0: a plant that starts away
    from the first setpoint makes a transient, not a step), and every run and
    the recorded response of that setpoint are measured on those steps. The
    recorded response's integral metrics are taken over the ticks where it has
    a value; its step metrics on the whole grid, so a step falling in a gap of
    the record is undefined (with the reason) rather than a different step.

    Parameters
    ----------
    batch : SimBatch
        The simulated runs.
    plant : PlantDef
        Their plant (which signal is each axis's response and command).
    setpoints : dict
        Axis -> shape (n,): the setpoint held at each tick.
    measured : dict
        Axis -> shape (n,): the recorded state held at each tick (NaN before its first sample).
    t_s : numpy.ndarray
        Shape (n,), s: the ticks from the first.
    detection : StepDetection, optional
        What counts as a step (default :data:`DEFAULT_DETECTION`).
    settle_band : float
        The settling band's half-width, as a fraction of the step size.

    Returns
    -------
    list of dict
        One row per run (or ``recorded``) and axis with the metrics of
        :func:`mcs_replay.metrics.closed_loop_metrics`, ``undefined`` (metric ->
        why it is NaN, :attr:`Scores.undefined`) and ``steps`` (:func:`step_metrics`).
    """
    t = _check_time(t_s)
    found = {axis: detect_steps(t, x, detection) for axis, x in setpoints.items()}
    rows = []
    for b, run in enumerate(batch.runs):
        sig = batch.run(b)
        for axis, x in setpoints.items():
            y = sig[plant.response(axis)]
            m = closed_loop_metrics(t, x, y, command=sig.get(plant.command(axis)),
                                    command_limits=plant.command_limits, saturated=sig.get("saturated"),
                                    steps=found[axis], settle_band=settle_band)
            rows.append({"run": run.label, "axis": axis, "mode": batch.mode.value, "source": "simulated",
                         "filter": run.filter.text or run.filter.name,
                         "gains": plant.gains(run), **m, **_row_notes(m),
                         "r2_recorded": r2_against(measured.get(axis), y)})
    for axis, y in measured.items():
        y = _as_1d("measured", y, t.size)
        ok = np.isfinite(y)
        if ok.sum() >= 2:
            x = _as_1d("setpoint", setpoints[axis], t.size)
            per_step = step_metrics(t, x, y, steps=found[axis], settle_band=settle_band)
            other = _other_metrics(t[ok], x[ok], y[ok], None, None, None, None)
            m = _scores(_summarise_steps(found[axis], per_step), per_step, other)
            rows.append({"run": "recorded", "axis": axis, "mode": "", "source": "recorded", "filter": "",
                         "gains": {}, **m, **_row_notes(m)})
    return rows


def r2_against(recorded: np.ndarray | None, response: np.ndarray) -> float:
    """R² of a simulated response against the recorded one, over the ticks where both are finite.

    ``1 - Σ (y - y_rec)² / Σ (y_rec - mean y_rec)²``: 1 when the run is the flight, 0 when it explains no more
    than the recorded mean, negative when less. What says whether a replay (a twin's ``px4`` run) reproduces
    the flight. NaN without a record, with fewer than two common ticks, or a constant record.

    Parameters
    ----------
    recorded : numpy.ndarray or None
        Shape (n,): the recorded state held at each tick (NaN before its first sample).
    response : numpy.ndarray
        Shape (n,): the run's response.
    """
    if recorded is None:
        return float("nan")
    r = np.asarray(recorded, dtype=np.float64)
    y = np.asarray(response, dtype=np.float64)
    ok = np.isfinite(r) & np.isfinite(y)
    if ok.sum() < 2:
        return float("nan")
    sst = float(np.sum((r[ok] - r[ok].mean()) ** 2))
    if sst == 0.0:
        return float("nan")
    return 1.0 - float(np.sum((y[ok] - r[ok]) ** 2)) / sst


def _row_notes(m: Scores) -> dict[str, Any]:
    return {"undefined": dict(m.undefined), "steps": m.steps}


def undefined_notes(rows: Sequence[dict[str, Any]], names: Sequence[str] | None = None) -> list[str]:
    """One line per undefined metric of some rows, saying why: what a table prints under itself.

    Rows that share a reason for a metric are listed together, so a setpoint
    without steps gives one line per step metric, not one per run.

    Parameters
    ----------
    rows : sequence of dict
        Rows of :func:`score_batch` (a ``run`` label and an ``undefined`` dict each).
    names : sequence of str, optional
        The metrics to report, in this order (default: :data:`METRICS`).

    Returns
    -------
    list of str
        E.g. ``rise_time_s undefined for conventional, mcs, recorded: no step in the setpoint: ...``.
    """
    order = [m.name for m in METRICS] if names is None else list(names)
    lines = []
    for name in order:
        by_reason: dict[str, list[str]] = {}
        for r in rows:
            why = (r.get("undefined") or {}).get(name)
            if why:
                by_reason.setdefault(why, []).append(str(r.get("run", "?")))
        for why, runs in by_reason.items():
            lines.append(f"{name} undefined for {', '.join(runs)}: {why}")
    return lines


def scored_signals(plant: Any, axes: Sequence[str]) -> set[str]:
    """The signals a closed-loop score reads: each axis's response and command, and ``saturated``.

    Parameters
    ----------
    plant : PlantDef
        The plant.
    axes : sequence of str
        The setpoint axes.

    Returns
    -------
    set of str
        What to ask ``plant.simulate(..., signals=...)`` to keep (the rest is not stored: a batch of
        100 quadrotor runs then writes 3 signals per tick instead of 45).
    """
    return {plant.response(a) for a in axes} | {plant.command(a) for a in axes} | {"saturated"}
