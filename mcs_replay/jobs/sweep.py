"""The ``sweep`` job: grids of generator settings over many logs, scored, aggregated and ranked.

Application layer (like :mod:`mcs_replay.jobs.replay`). For every log the
setpoints are sampled causally on the tick grid; then

- **without a plant**, every setting's generator runs over each setpoint
  open loop (the linear ones as batches, :mod:`mcs_replay.filters.batch`; the
  others one by one) and is scored against the sampled setpoint
  (:data:`OPEN_LOOP_METRICS`);
- **with a plant**, every setting is a closed-loop run (the generator plus the
  controller's gains), all the settings of one log go through the plant as ONE
  batch, and each run is scored with :func:`mcs_replay.metrics.closed_loop_metrics`
  exactly as ``replay`` scores it.

Logs run in parallel over ``jobs`` worker processes, or on a Dask cluster
(``cluster``: the settings of a log are then also split across the workers,
and the client ships each log's selected signals, so the workers need not see
the files); :mod:`mcs_replay.jobs.executor` is the one place that knows how. Either
way the results are those of a run in this process. The result has one row
per log × setting × axis, the mean, median and worst over the logs per setting
and axis, and the best setting per metric.

**Steps.** The steps of each setpoint are found once per log
(:func:`mcs_replay.metrics.detect_steps` with the job's ``step_detection``, from
the setpoint alone) and every setting's run is measured on them, as ``replay``
measures its runs: a sweep and a replay of one log give the same numbers.

**Aggregates and NaN.** Every metric here is better lower (except
``n_steps``, which is not ranked). A NaN value that is the run's -- a step that
did not settle, a run that diverged -- counts as the worst possible value,
+inf, in the mean, median and worst of a setting. A NaN that is not
applicable on a log (the row's ``not_applicable``: the step metrics of a
setpoint without steps, the effort of a plant without a command) is left out
of the aggregate instead; when a metric is left out or NaN on every log, the
mean, median and worst are NaN, with the reason in the aggregate's
``undefined``. A setting with an infinite or NaN mean is never the best.
"""

from __future__ import annotations

import functools
import itertools
import json
import math
import os
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from ..exceptions import InputError, McsReplayError, McsReplayWarning, OutputError, SpecError
from ..frames import Frame, resolve_frame, to_model
from ..metrics import DEFAULT_DETECTION, METRICS, Metric, StepDetection, scored_signals
from ..signals import SignalSpec
from ..sim import CompareMode, Noise, Run
from .progress import NullProgress, Progress
from .sampling import SampledLog, Sampling, sample_log
from .sweep_grid import (
    GridSpec,
    Setting,
    check_settings,
    expand_grids,
    parse_gains,
    parse_grid_spec,
    parse_run_grid_spec,
)

__all__ = [
    "DEFAULT_METRIC",
    "DEFAULT_PARETO",
    "OPEN_LOOP_METRICS",
    "PAPER_DEFAULT_OPEN_LOOP",
    "SweepJob",
    "SweepProgress",
    "SweepReport",
    "aggregate_rows",
    "metric_table",
    "parse_pareto",
    "rms_d2q",
    "run_sweep_job",
    "sweep_log",
]

OPEN_LOOP_METRICS: tuple[Metric, ...] = (
    Metric("lag_s", "s", "the delay that best aligns q with the setpoint (metrics.best_lag)", True),
    Metric("rms_error", "x", "tracking error: RMS over the ticks of q - x", True),
    Metric("rms_qd", "x/s", "RMS of q̇", True),
    Metric("peak_qd", "x/s", "largest |q̇|", True),
    Metric("rms_qdd", "x/s²", "RMS of q̈", True),
    Metric("peak_qdd", "x/s²", "largest |q̈|", True),
    Metric("rms_jerk", "x/s³", "smoothness: RMS of (q̈[k] - q̈[k-1]) / h0", True),
    Metric("rms_d2q", "x/s²", "roughness of q itself: RMS over ticks 2..n-1 of "
           "(q[k] - 2 q[k-1] + q[k-2]) / h0² (from q alone: what the generator's own q̈ says does not "
           "enter)", True),
    Metric("noise_gain_q", "-", "std of q per std of white noise added to the setpoint (independent per "
           "tick); closed form for linear generators, NaN for the others", True),
    Metric("noise_gain_qd", "1/s", "std of q̇ (x/s) per std (x) of white noise on the setpoint", True),
    Metric("noise_gain_qdd", "1/s²", "std of q̈ (x/s²) per std (x) of white noise on the setpoint", True),
)
"""The open-loop metrics of a setting against the sampled setpoint x, in table order.

``x`` stands for the setpoint's unit. The noise gains are the H2 norms of the
generator's impulse responses (:func:`mcs_replay.filters.batch.noise_gains`):
output standard deviation per unit input standard deviation, one independent
noise sample per tick; they depend on the setting and the tick rate only.

The q̇ and q̈ metrics measure the generator's own derivative outputs; for some
settings one of them is constant by construction (MCS's q̈ at h0/h = 0.5) and the
ranking and the front leave it out (:mod:`mcs_replay.pareto`). ``rms_d2q`` measures
the same roughness from q alone, so it means the same for every generator.
"""

DEFAULT_METRIC = {"open": "rms_error", "closed": "istae"}
"""The metric that ranks the settings when ``--metric`` is not given (and picks the overlays)."""

DEFAULT_PARETO = {"open": ("lag_s", "rms_d2q"), "closed": ("iae", "effort_tv")}
"""The two metrics of the Pareto front when ``--pareto`` is not given: lag against roughness.

Open loop: ``lag_s``, the delay that best aligns q with the setpoint (seconds behind
it), against ``rms_d2q``, the RMS second difference of q (how rough the reference
is, measured on q itself, so no generator's formula for q̈ can fake it). Closed
loop: ``iae`` (∫|e| dt: what the response's lag behind the setpoint costs; defined for
every setpoint, where ``rise_time_s`` needs steps, which a real flight's setpoint
often has none of) against ``effort_tv`` (the total variation of the controller's
command: how rough what the actuators are asked is)."""

PAPER_DEFAULT_OPEN_LOOP = "mcs:ratio=0.06"
"""The paper's MCS setting (its quadrotor's inner loop), overlaid in open-loop recordings."""

_CHUNK_BYTES = 256 * 2**20
"""The most memory the q of one batch of settings may take (the settings are chunked to fit)."""


class SweepProgress(Progress, Protocol):
    """A :class:`~mcs_replay.jobs.progress.Progress` that can also show a bar of settings evaluated."""

    def start(self, total: int) -> None:
        """The evaluation starts.

        Parameters
        ----------
        total : int
            Log × setting evaluations to come.
        """

    def advance(self, n: int) -> None:
        """``n`` more evaluations are done.

        Parameters
        ----------
        n : int
            Log × setting evaluations done since the last call.
        """


@dataclass(frozen=True)
class SweepJob(Sampling):
    """Everything ``mcs-replay sweep`` is asked to do (``read``, ``window``: :class:`~.sampling.Sampling`)."""

    logs: list[Path]
    """The input logs."""
    setpoints: list[SignalSpec]
    """The ``-s`` arguments (with a plant, named by its axes)."""
    grids: list[str]
    """The ``-f`` grid specs (:mod:`mcs_replay.jobs.sweep_grid`)."""
    measured: list[SignalSpec] = field(default_factory=list)
    """The ``-m`` arguments, named as the setpoints they follow."""
    plant: str | None = None
    """``--plant``; None: open-loop metrics."""
    setpoint_mode: str | None = None
    """``--mode``: the plant's setpoint mode (quadrotor: position, attitude or rate)."""
    frame: Frame | None = None
    """``--frame``: the logs' frame (:mod:`mcs_replay.frames`), converted into the model's at the edge;
    None: each log's own default (a ULog or PX4 topics: NED, else ENU)."""
    kinematics: str | None = None
    """``--kinematics``: the quadrotor's ``paper`` or ``exact``; None: the parameter file's or ``exact``."""
    gains: str | None = None
    """``--gains kp=...,ki=...``: gains of every setting whose grid does not set them."""
    compare: CompareMode = CompareMode.FAIR
    """How the controllers obtain derivatives (``--mode-compare``)."""
    noise: Noise = field(default_factory=Noise)
    """Sensor and process noise of the closed loops."""
    plant_params: Path | None = None
    """A TOML file of plant parameters."""
    metric: str | None = None
    """``--metric``: the ranking metric; None: :data:`DEFAULT_METRIC`."""
    pareto: tuple[str, str] | None = None
    """``--pareto X,Y``: the lag-like and the roughness-like metric of the front; None:
    :data:`DEFAULT_PARETO`."""
    jobs: int | None = 1
    """Worker processes; None: one per CPU, at most one per log; 1: in this process."""
    cluster: str | None = None
    """A Dask scheduler's address (``tcp://HOST:PORT``): run on its workers instead (``jobs`` is ignored)."""
    keep_going: bool = False
    """``--keep-going``: a log that fails with an error of the input is skipped and listed in
    :attr:`SweepReport.skipped` (the run fails only if every log does); False: its error ends the run."""
    table: Path | None = None
    """``--table``: the per-log table (.csv or .parquet)."""
    summary: Path | None = None
    """``--summary``: the per-setting aggregates (.csv or .parquet)."""
    rrd: Path | None = None
    """``--rrd``: the Rerun recording."""
    plot: Path | None = None
    """``--plot``: a PNG of the Pareto front (matplotlib)."""
    overlays: int = 3
    """How many of the best settings the recording overlays (besides the paper's default)."""
    overlay_logs: int = 4
    """On how many logs (the first ones) the recording overlays responses."""
    step_detection: StepDetection = DEFAULT_DETECTION
    """What counts as a step of a setpoint (``--steps``), for the step metrics."""


@dataclass(frozen=True, eq=False)
class SweepReport:
    """What a sweep found."""

    settings: tuple[Setting, ...]
    """Every setting, in grid order."""
    metrics: tuple[Metric, ...]
    """The metrics of the rows (:data:`OPEN_LOOP_METRICS` or :data:`mcs_replay.metrics.METRICS`)."""
    closed_loop: bool
    """Whether the settings drove a plant."""
    rows: list[dict[str, Any]]
    """One per log × setting × axis: ``log``, ``setting``, ``filter``, ``axis``, every parameter as its own
    column, ``rate_hz``, ``n_ticks``, closed loop also ``mode``, ``setpoint_mode``, ``kinematics``,
    ``frame`` (the log's, :mod:`mcs_replay.frames`), ``gains`` (every gain used, JSON) and
    ``gains_given`` (the keys set by the grid or ``--gains``; the others are the paper's for the filter),
    then the metrics, then (closed loop) ``undefined`` (JSON: metric -> why it is NaN) and
    ``not_applicable`` (the NaN metrics that are the setpoint's or the plant's, not the run's: comma-
    separated), (open loop) ``not_meaningful`` (JSON: metric -> why it does not rank this setting,
    :func:`mcs_replay.pareto.not_meaningful`; the value is kept), and ``pareto`` (bool: the setting is
    on this log's and axis's Pareto front of :attr:`pareto_metrics`, by the row's own values)."""
    aggregates: list[dict[str, Any]]
    """One per setting × axis: ``setting``, ``filter``, ``axis``, parameters, ``gains``, ``n_logs``,
    ``<metric>_mean``, ``_median``, ``_worst`` per metric (module docstring), ``undefined`` (JSON:
    metric -> why its mean is NaN), ``not_meaningful`` (JSON: metric -> why it does not rank the setting,
    on any log) and ``pareto`` (bool: on the axis's front of the means)."""
    best: list[dict[str, Any]]
    """One per axis × ranked metric: ``axis``, ``metric``, ``unit``, ``setting`` (None if no setting has a
    finite mean among those it is meaningful for), ``mean``, ``median``, ``worst``, ``gains``,
    ``undefined`` (why the mean is NaN, ``""`` if it is not), ``n_excluded`` (the settings the metric
    does not rank: :attr:`excluded`), ``on_front`` (the setting is on the Pareto front) and ``edge``
    (``""``, or which swept values of the setting are the ends of their grid: the grid may need
    extending)."""
    ranked_by: str
    """The ranking metric."""
    ranking: list[dict[str, Any]]
    """Per axis, every setting the ranking metric is meaningful for, by it (mean, then worst): ``rank``,
    ``axis``, ``setting``, ``mean``, ``median``, ``worst``, ``gains``, ``on_front``."""
    excluded: list[dict[str, Any]]
    """The settings a metric does not rank: ``axis``, ``setting``, ``metrics`` (the names, in table order)
    and ``reason`` (:func:`mcs_replay.pareto.not_meaningful`), one per axis, setting and reason."""
    pareto_metrics: tuple[str, str]
    """The front's two metrics: the lag-like one (x), the roughness-like one (y); both lower is better."""
    pareto: list[dict[str, Any]]
    """The Pareto front of the means, per axis sorted by x: ``axis``, ``setting``, ``x``, ``y`` (the two
    means), ``gains``, ``edge`` (as in :attr:`best`)."""
    pareto_notes: list[dict[str, Any]]
    """Per axis: ``axis``, ``n_settings``, ``n_front``, ``left_out`` (settings never on the front: a mean
    NaN or infinite, or a metric not meaningful for them) and ``why`` (one line, ``""`` if none)."""
    logs: list[dict[str, Any]]
    """Per log: ``log``, ``rate_hz``, ``rate_reason``, ``n_ticks``, ``frame`` and ``frame_reason`` (closed
    loop; ``""`` open loop or for a plant without a frame)."""
    written: list[Path]
    """The files written."""
    skipped: list[tuple[str, str]] = field(default_factory=list)
    """With ``keep_going``: each log skipped and why (its error), in the logs' order."""


# --------------------------------------------------------------------------------------------------
# One log
# --------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Task:
    """What a worker needs for one log and some of its settings (all picklable: the plant travels by name)."""

    index: int
    log: Path
    job: SweepJob
    settings: tuple[Setting, ...]
    gains: dict[str, float]
    plant_params: Any
    checked: bool  # the settings were already checked at this log's tick period


def _plant_axes(plant: Any, setpoint_mode: str) -> tuple[str, ...]:
    return plant.resolve_mode(setpoint_mode)[1]


def _read(job: SweepJob, log: Path) -> Any:
    from ..io.readers import read_signals

    return read_signals(log, [*job.setpoints, *job.measured], job.read)


def _sample(job: SweepJob, log: Path, plant: Any, data: Any = None, *, params: Any = None,
            to_model_frame: bool = True) -> tuple[SampledLog, Frame | None, str]:
    """The log held on its grid, with a plant in the model's frame (``to_model_frame``), its frame and why."""
    sampled = sample_log(log, job.setpoints, job.measured, read=job.read, window=job.window, plant=plant,
                         setpoint_mode=job.setpoint_mode, signals=data, params=params)
    for note in sampled.log.notes:
        warnings.warn(McsReplayWarning(f"{log}: {note}"), stacklevel=2)
    if plant is None:
        return sampled, None, ""
    frame, reason = resolve_frame(job.frame, plant.frame_axes(job.setpoint_mode), sampled.log.format.value,
                                  [s.selector for s in (*job.setpoints, *job.measured)], plant.name)
    if frame is not None and to_model_frame:
        sampled = replace(sampled, setpoints=to_model(sampled.setpoints, frame),
                          measured=to_model(sampled.measured, frame))
    return sampled, frame, reason


def _open_loop_metrics(settings: Sequence[Setting], x: np.ndarray, q0: float,
                       h0: float) -> list[dict[str, float]]:
    """The open-loop metrics of every setting over one setpoint: linear forms batched, the rest one by one."""
    from ..filters import get_filter
    from ..filters.batch import LANES, MAX_BATCH_ORDER, batch_stats, noise_gains, output_stats, ramp_lag
    from ..metrics import best_lag

    n = x.shape[0]
    out: list[dict[str, float] | None] = [None] * len(settings)
    forms: dict[int, Any] = {}
    for i, s in enumerate(settings):
        fdef = get_filter(s.filter.name)
        if fdef.linear is not None:
            forms[i] = fdef.linear_form(h0, q0, s.filter.params)

    def lag_window(i: int) -> float:
        lag = ramp_lag(forms[i]) * h0 if i in forms else 0.0
        return max(1.0, 4.0 * lag) if math.isfinite(lag) else 1.0

    def gains(i: int) -> np.ndarray:
        return noise_gains(forms[i]) if i in forms else np.full(3, np.nan)

    batched = [i for i in forms if forms[i].order <= MAX_BATCH_ORDER]
    chunk = max(LANES, (_CHUNK_BYTES // (8 * n)) // LANES * LANES)
    for group in ([i for i in batched if forms[i].order <= 2], [i for i in batched if forms[i].order > 2]):
        for c0 in range(0, len(group), chunk):
            idx = group[c0:c0 + chunk]
            st = batch_stats(x, h0, [forms[i] for i in idx], keep_q=True)
            assert st.q is not None
            for j, i in enumerate(idx):
                g = gains(i)
                out[i] = {"lag_s": best_lag(x, st.q[j], h0, lag_window(i)),
                          "rms_error": float(st.rms_error[j]),
                          "rms_qd": float(st.rms_qd[j]), "peak_qd": float(st.peak_qd[j]),
                          "rms_qdd": float(st.rms_qdd[j]), "peak_qdd": float(st.peak_qdd[j]),
                          "rms_jerk": float(st.rms_jerk[j]), "rms_d2q": rms_d2q(st.q[j], h0),
                          "noise_gain_q": float(g[0]),
                          "noise_gain_qd": float(g[1]), "noise_gain_qdd": float(g[2])}
    for i, s in enumerate(settings):
        if out[i] is not None:
            continue
        res = get_filter(s.filter.name)(x, h0, q0=q0, **s.filter.params)
        g = gains(i)
        out[i] = {"lag_s": best_lag(x, res.q, h0, lag_window(i)), **output_stats(x, h0, res),
                  "rms_d2q": rms_d2q(res.q, h0), "noise_gain_q": float(g[0]), "noise_gain_qd": float(g[1]),
                  "noise_gain_qdd": float(g[2])}
    return [o for o in out if o is not None]


def rms_d2q(q: np.ndarray, h0: float) -> float:
    """The roughness of a reference: RMS of its second difference over the tick period squared.

    Parameters
    ----------
    q : numpy.ndarray
        Shape (n,): the reference at each tick, unit x.
    h0 : float
        The tick period, s.

    Returns
    -------
    float
        RMS over k = 2 .. n-1 of ``(q[k] - 2 q[k-1] + q[k-2]) / h0²``, x/s²; NaN for fewer than 3 ticks.
    """
    q = np.asarray(q, dtype=np.float64)
    if q.shape[0] < 3:
        return math.nan
    d = (q[2:] - 2.0 * q[1:-1] + q[:-2]) / (h0 * h0)
    return float(np.sqrt(np.mean(d * d)))


def _runs(plant: Any, settings: Sequence[Setting], gains: dict[str, float]) -> list[Run]:
    """The closed-loop runs of the settings (a grid without filter parameters: the paper's for the plant)."""
    runs = []
    for s in settings:
        f = s.filter
        if not f.params:
            f = replace(f, params=dict(plant.paper_filter(f.name).params))
        runs.append(Run(label=s.label, filter=f, gains={**gains, **s.gains}, outer_filter=s.outer))
    return runs


def _param_columns(s: Setting, run: Run | None) -> dict[str, Any]:
    cols: dict[str, Any] = {}
    if run is not None:
        cols.update(run.filter.params)
    cols.update(s.values)
    return {k: (float(v) if isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)
                else str(v)) for k, v in cols.items()}


def _gains_text(given: dict[str, float], filter_name: str, defaults: str = "paper's") -> str:
    if not given:
        return f"{defaults} ({filter_name})"
    return ", ".join(f"{k}={v:g}" for k, v in given.items()) + f" + {defaults}"


def sweep_log(task: _Task, signals: Any = None) -> tuple[list[dict[str, Any]], dict[str, Any], list[str]]:
    """Evaluate settings on one log (runs in a worker; top level so that it pickles).

    Parameters
    ----------
    task : _Task
        The log, the job, the settings and the gains.
    signals : LogSignals, optional
        The log's selected signals (read by the client); None: read them from ``task.log`` here.

    Returns
    -------
    rows : list of dict
        The log's rows (see :attr:`SweepReport.rows`).
    info : dict
        ``log``, ``rate_hz``, ``rate_reason``, ``n_ticks``.
    notes : list of str
        The warnings raised on the way (re-issued by the caller, so that they reach the user once).
    """
    from ..sim.registry import get_plant

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", McsReplayWarning)
        job = task.job
        plant = get_plant(job.plant) if job.plant else None
        sampled, frame, frame_reason = _sample(job, task.log, plant, signals, params=task.plant_params)
        h0 = sampled.grid.h0
        if not task.checked:
            check_settings(task.settings, h0, [parse_grid_spec(t) if plant is None else
                                               parse_run_grid_spec(t, plant.gain_docs) for t in job.grids])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", McsReplayWarning)  # check_settings told of the filters' warnings
            rows = (_closed_loop_rows(task, plant, sampled, frame) if plant is not None
                    else _open_loop_rows(task, sampled))
    notes = [str(w.message) for w in caught if issubclass(w.category, McsReplayWarning)]
    info = {"log": str(task.log), "rate_hz": sampled.rate.rate_hz, "rate_reason": sampled.rate.reason,
            "n_ticks": len(sampled.grid), "frame": frame.value if frame is not None else "",
            "frame_reason": frame_reason}
    return rows, info, notes


def _initial(sampled: SampledLog, axis: str) -> float:
    x = sampled.setpoints[axis]
    m = sampled.measured.get(axis)
    return float(m[0]) if m is not None and math.isfinite(m[0]) else float(x[0])


def _open_loop_rows(task: _Task, sampled: SampledLog) -> list[dict[str, Any]]:
    from ..filters import get_filter
    from ..pareto import not_meaningful
    from ..ticks import window_columns

    h0 = sampled.grid.h0
    window = window_columns(sampled.grid)
    rows = []
    per_axis = {a: _open_loop_metrics(task.settings, x, _initial(sampled, a), h0)
                for a, x in sampled.setpoints.items()}
    names = [m.name for m in OPEN_LOOP_METRICS]
    for i, s in enumerate(task.settings):
        excluded = json.dumps(not_meaningful(get_filter(s.filter.name), s.filter.params, h0, names),
                              sort_keys=True, ensure_ascii=False)
        for axis, metrics in per_axis.items():
            rows.append({"log": str(task.log), "setting": s.label, "filter": s.filter.name, "axis": axis,
                         **_param_columns(s, None), "rate_hz": sampled.rate.rate_hz,
                         "n_ticks": len(sampled.grid), **window,
                         **metrics[i], "not_meaningful": excluded})
    return rows




def _closed_loop_rows(task: _Task, plant: Any, sampled: SampledLog,
                      frame: Frame | None) -> list[dict[str, Any]]:
    from ..frames import model_fields
    from ..metrics import closed_loop_metrics, detect_steps
    from ..ticks import window_columns

    job = task.job
    grid = sampled.grid
    runs = _runs(plant, task.settings, task.gains)
    try:
        batch = plant.simulate(sampled.setpoints, grid.h0, runs, mode=job.compare,
                               setpoint_mode=job.setpoint_mode or plant.modes[0], params=task.plant_params,
                               noise=job.noise, t_ns=grid.t_ns,
                               signals=scored_signals(plant, list(sampled.setpoints)))
    except InputError as e:
        raise e.at(source=str(task.log)) from None
    t_s = (grid.t_ns - grid.t_ns[0]) / 1e9
    names = [m.name for m in METRICS]
    model = model_fields(batch, job.setpoint_mode or plant.modes[0], frame)
    rows = []
    # scored as replay.score_batch scores a run (the same closed_loop_metrics on the same steps, found
    # once per setpoint from the setpoint alone), without its step table
    steps = {a: detect_steps(t_s, x, job.step_detection) for a, x in sampled.setpoints.items()}
    window = window_columns(grid)
    resolved: dict[tuple[Any, ...], str] = {}  # the resolved gains depend on these only; most runs share them
    for b, (s, run) in enumerate(zip(task.settings, runs, strict=True)):
        sig = batch.run(b)
        key = (run.filter.name, tuple(run.gains.items()))
        gains = resolved.get(key)
        if gains is None:
            gains = resolved[key] = json.dumps(plant.gains(run), sort_keys=True)
        for axis, x in sampled.setpoints.items():
            m = closed_loop_metrics(t_s, x, sig[plant.response(axis)], command=sig.get(plant.command(axis)),
                                    command_limits=plant.command_limits, saturated=sig.get("saturated"),
                                    steps=steps[axis])
            rows.append({"log": str(task.log), "setting": s.label, "filter": s.filter.name, "axis": axis,
                         **_param_columns(s, run), "rate_hz": sampled.rate.rate_hz, "n_ticks": len(grid),
                         **window, "mode": batch.mode.value, **model, "gains": gains,
                         "gains_given": ",".join(run.gains),
                         **{k: m[k] for k in names},
                         "undefined": json.dumps(m.undefined, sort_keys=True),
                         "not_applicable": ",".join(sorted(m.not_applicable))})
    return rows


# --------------------------------------------------------------------------------------------------
# Aggregates and ranking
# --------------------------------------------------------------------------------------------------

def _summaries(values: np.ndarray,
               skip: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per row, the mean, median and worst of one metric over the logs (the columns), NaN counting as +inf.

    Entries where ``skip`` is set (a NaN not applicable on that log) are left out. A row NaN or
    left out on every log gives NaN (module docstring).
    """
    v = np.asarray(values, dtype=np.float64)
    left_out = np.zeros(v.shape, dtype=bool) if skip is None else np.asarray(skip, dtype=bool) & np.isnan(v)
    none = np.all(np.isnan(v), axis=1) | np.all(left_out, axis=1)
    v = np.where(left_out, np.nan, np.where(np.isnan(v), np.inf, v))
    v[none] = 0.0  # filled below with NaN; keeps the nan-reductions quiet
    with np.errstate(invalid="ignore"):  # inf - inf in a median of infinities
        mean, median, worst = np.nanmean(v, axis=1), np.nanmedian(v, axis=1), np.nanmax(v, axis=1)
    for a in (mean, median, worst):
        a[none] = np.nan
    return mean, median, worst


def _not_applicable(row: dict[str, Any]) -> set[str]:
    text = row.get("not_applicable") or ""
    return set(text.split(",")) if isinstance(text, str) and text else set()


def _reasons(row: dict[str, Any]) -> dict[str, str]:
    text = row.get("undefined") or "{}"
    return json.loads(text) if isinstance(text, str) else dict(text)


def aggregate_rows(rows: Sequence[dict[str, Any]], metrics: Sequence[Metric]) -> list[dict[str, Any]]:
    """Per setting and axis, the mean, median and worst of every metric over the logs.

    Parameters
    ----------
    rows : sequence of dict
        Per-log rows with ``setting``, ``axis`` and the metrics' keys (:attr:`SweepReport.rows`).
    metrics : sequence of Metric
        The metrics to aggregate.

    Returns
    -------
    list of dict
        One per setting × axis in the order the rows first name them: the row's
        identifying columns (everything but ``log``, the metrics and the per-log
        ``n_ticks`` and ``rate_hz``), ``n_logs``, and ``<name>_mean``, ``<name>_median``,
        ``<name>_worst`` (worst = largest, a NaN counting as +inf; NaN when the
        metric is NaN on every log).
    """
    names = {m.name for m in metrics}
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["setting"], r["axis"]), []).append(r)
    out = []
    for mine in groups.values():
        first = mine[0]
        agg = {k: v for k, v in first.items() if k not in names
               and k not in ("log", "n_ticks", "rate_hz", "undefined", "not_applicable", "not_meaningful",
                             "pareto")
               and k not in _WINDOW_COLUMNS}
        agg["n_logs"] = len(mine)
        out.append(agg)
    # the groups of one size at once: a (groups, logs) array per metric, reduced along the logs
    by_size: dict[int, list[int]] = {}
    for g, mine in enumerate(groups.values()):
        by_size.setdefault(len(mine), []).append(g)
    members = list(groups.values())
    for idx in by_size.values():
        na = [[_not_applicable(r) for r in members[g]] for g in idx]
        for m in metrics:
            v = np.array([[r[m.name] for r in members[g]] for g in idx], dtype=np.float64)
            skip = np.array([[m.name in s for s in row] for row in na], dtype=bool)
            mean, median, worst = _summaries(v, skip)
            for j, g in enumerate(idx):
                out[g][f"{m.name}_mean"] = float(mean[j])
                out[g][f"{m.name}_median"] = float(median[j])
                out[g][f"{m.name}_worst"] = float(worst[j])
    for agg, mine in zip(out, members, strict=True):
        why: dict[str, str] = {}
        for m in metrics:
            if math.isnan(agg[f"{m.name}_mean"]):
                reason = next((_reasons(r).get(m.name) for r in mine if _reasons(r).get(m.name)), None)
                if reason:
                    why[m.name] = reason if len(mine) == 1 else f"on every log; e.g. {reason}"
        agg["undefined"] = json.dumps(why, sort_keys=True)
        excluded: dict[str, str] = {}
        for r in mine:
            for k, v in _excluded(r).items():
                excluded.setdefault(k, v)
        if any("not_meaningful" in r for r in mine):
            agg["not_meaningful"] = json.dumps(excluded, sort_keys=True, ensure_ascii=False)
    return out


def _excluded(row: dict[str, Any]) -> dict[str, str]:
    """A row's or an aggregate's ``not_meaningful``: metric -> why it ranks not the setting (read-only)."""
    text = row.get("not_meaningful") or "{}"
    return _parse_excluded(text) if isinstance(text, str) else dict(text)


@functools.lru_cache(maxsize=1024)
def _parse_excluded(text: str) -> dict[str, str]:
    # most settings share "{}" or one of a few reasons: parsed once each
    return json.loads(text)


def _rank_key(a: dict[str, Any], name: str) -> tuple[float, float]:
    def key(v: float) -> float:
        return math.inf if v != v else v

    return (key(a[f"{name}_mean"]), key(a[f"{name}_worst"]))


def _gains_cell(a: dict[str, Any]) -> str:
    return a.get("gains_text", "")


def _rank(aggregates: Sequence[dict[str, Any]], name: str) -> list[dict[str, Any]]:
    out = []
    for axis in dict.fromkeys(a["axis"] for a in aggregates):
        mine = sorted((a for a in aggregates if a["axis"] == axis and name not in _excluded(a)),
                      key=lambda a: _rank_key(a, name))
        for i, a in enumerate(mine):
            out.append({"rank": i + 1, "axis": axis, "setting": a["setting"], "mean": a[f"{name}_mean"],
                        "median": a[f"{name}_median"], "worst": a[f"{name}_worst"], "gains": _gains_cell(a),
                        "on_front": bool(a.get("pareto", False))})
    return out


def _edges(setting: Setting | None, grids: Sequence[GridSpec]) -> str:
    """Which of a setting's swept values are the first or last of their grid (``""``: none)."""
    if setting is None or setting.grid >= len(grids):
        return ""
    grid = grids[setting.grid]
    out = []
    for ax, i in zip(grid.axes, setting.index, strict=True):
        if not ax.swept:
            continue
        if i == 0 or i == len(ax.values) - 1:
            end = "first" if i == 0 else "last"
            numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in ax.values)
            what = ("lowest" if i == 0 else "highest") if numeric and list(ax.values) == sorted(ax.values) \
                else end
            out.append(f"{ax.key}={ax.texts[i]} is the {what} value swept")
    return "; ".join(out)


def _best(aggregates: Sequence[dict[str, Any]], metrics: Sequence[Metric], grids: Sequence[GridSpec],
          by_label: dict[str, Setting]) -> list[dict[str, Any]]:
    out = []
    for axis in dict.fromkeys(a["axis"] for a in aggregates):
        every = [a for a in aggregates if a["axis"] == axis]
        for m in metrics:
            if m.lower_is_better is None:
                continue
            mine = [a for a in every if m.name not in _excluded(a)]
            top = min(mine, key=lambda a, m=m: _rank_key(a, m.name)) if mine else None
            ok = top is not None and math.isfinite(top[f"{m.name}_mean"])
            # an edge only means something for a pick of its own: a tie (fd's lag, 0 at every tau) is none
            tied = ok and top is not None and sum(
                _rank_key(a, m.name) == _rank_key(top, m.name) for a in mine) > 1
            why = "" if ok else next((_reasons(a).get(m.name) for a in mine if _reasons(a).get(m.name)), "")
            if not mine:
                why = f"not meaningful for any setting: {_excluded(every[0])[m.name]}"
            nan = math.nan
            out.append({"axis": axis, "metric": m.name, "unit": m.unit,
                        "setting": top["setting"] if ok and top is not None else None,
                        "mean": top[f"{m.name}_mean"] if top is not None else nan,
                        "median": top[f"{m.name}_median"] if top is not None else nan,
                        "worst": top[f"{m.name}_worst"] if top is not None else nan,
                        "gains": _gains_cell(top) if ok and top is not None else "",
                        "undefined": why, "n_excluded": len(every) - len(mine),
                        "on_front": bool(ok and top is not None and top.get("pareto", False)),
                        "edge": _edges(by_label.get(top["setting"]), grids)
                        if ok and top is not None and not tied else ""})
    return out


def _excluded_list(aggregates: Sequence[dict[str, Any]], metrics: Sequence[Metric]) -> list[dict[str, Any]]:
    order = [m.name for m in metrics]
    out: dict[tuple[str, str, str], list[str]] = {}
    for a in aggregates:
        for name, reason in _excluded(a).items():
            out.setdefault((a["axis"], a["setting"], reason), []).append(name)
    return [{"axis": axis, "setting": setting, "reason": reason,
             "metrics": sorted(names, key=lambda n: order.index(n) if n in order else len(order))}
            for (axis, setting, reason), names in out.items()]


def _front_values(items: Sequence[dict[str, Any]], x: str, y: str,
                  suffix: str) -> tuple[np.ndarray, np.ndarray]:
    """The front's coordinates of rows or aggregates; a metric not meaningful for one is NaN."""
    def value(a: dict[str, Any], name: str) -> float:
        v = a.get(f"{name}{suffix}")
        return math.nan if v is None or name in _excluded(a) else float(v)

    return (np.array([value(a, x) for a in items], dtype=np.float64),
            np.array([value(a, y) for a in items], dtype=np.float64))


def _mark_fronts(rows: list[dict[str, Any]], aggregates: list[dict[str, Any]], x: str, y: str,
                 grids: Sequence[GridSpec], by_label: dict[str, Setting]) -> tuple[list[dict[str, Any]],
                                                                                  list[dict[str, Any]]]:
    """Set ``pareto`` on every row (its log's and axis's front) and aggregate (the means'); the fronts."""
    from ..pareto import pareto_front

    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["log"], r["axis"]), []).append(r)
    for mine in groups.values():
        fx, fy = _front_values(mine, x, y, "")
        for r, on in zip(mine, pareto_front(fx, fy), strict=True):
            r["pareto"] = bool(on)
    front, notes = [], []
    for axis in dict.fromkeys(a["axis"] for a in aggregates):
        mine = [a for a in aggregates if a["axis"] == axis]
        fx, fy = _front_values(mine, x, y, "_mean")
        on = pareto_front(fx, fy)
        for a, o in zip(mine, on, strict=True):
            a["pareto"] = bool(o)
        members = sorted((i for i in range(len(mine)) if on[i]), key=lambda i: (fx[i], fy[i]))
        points = [(fx[i], fy[i]) for i in members]
        # an edge only means something for a point of its own (fd's q is the setpoint at every tau: a tie)
        front += [{"axis": axis, "setting": mine[i]["setting"], "x": float(fx[i]), "y": float(fy[i]),
                   "gains": _gains_cell(mine[i]),
                   "edge": _edges(by_label.get(mine[i]["setting"]), grids)
                   if points.count((fx[i], fy[i])) == 1 else ""}
                  for i in members]
        bad = ~(np.isfinite(fx) & np.isfinite(fy))
        reasons: dict[str, int] = {}
        for i in np.flatnonzero(bad):
            a = mine[i]
            for name, v in ((x, fx[i]), (y, fy[i])):
                if name in _excluded(a):
                    why = f"{name} not meaningful ({_excluded(a)[name]})"
                elif v != v:
                    why = f"{name} undefined" + (f" ({_reasons(a)[name]})" if _reasons(a).get(name) else "")
                elif not math.isfinite(v):
                    why = f"{name} NaN on some log (a run's NaN counts as +inf)"
                else:
                    continue
                reasons[why] = reasons.get(why, 0) + 1
                break
        why_text = "; ".join(f"{n} setting{'s' if n > 1 else ''}: {w}" for w, n in reasons.items())
        notes.append({"axis": axis, "n_settings": len(mine), "n_front": len(members),
                      "left_out": int(bad.sum()), "why": why_text})
    return front, notes


def parse_pareto(text: str | None, closed_loop: bool) -> tuple[str, str]:
    """Parse ``--pareto X,Y``: the front's two metrics.

    Parameters
    ----------
    text : str or None
        ``X,Y``, two ranked metric names; None or empty: :data:`DEFAULT_PARETO`.
    closed_loop : bool
        With a plant (the closed-loop metrics).

    Returns
    -------
    tuple of str
        ``(x, y)``.

    Raises
    ------
    SpecError
        If it is not two different ranked metrics of the sweep's kind.
    """
    if not text or not text.strip():
        return DEFAULT_PARETO["closed" if closed_loop else "open"]
    parts = [p.strip() for p in text.split(",")]
    ranked = [m.name for m in metric_table(closed_loop) if m.lower_is_better is not None]
    if len(parts) != 2 or parts[0] == parts[1]:
        raise SpecError(f"{text!r} is not two different metrics X,Y (e.g. "
                        f"{','.join(DEFAULT_PARETO['closed' if closed_loop else 'open'])})", where="--pareto")
    for p in parts:
        if p not in ranked:
            raise SpecError(f"unknown metric {p!r} ({'closed' if closed_loop else 'open'}-loop metrics: "
                            f"{', '.join(ranked)})", where="--pareto")
    return parts[0], parts[1]


def metric_table(closed_loop: bool) -> tuple[Metric, ...]:
    """The metrics of a sweep's rows.

    Parameters
    ----------
    closed_loop : bool
        With a plant.

    Returns
    -------
    tuple of Metric
        :data:`mcs_replay.metrics.METRICS` for a closed loop, :data:`OPEN_LOOP_METRICS` otherwise.
    """
    return METRICS if closed_loop else OPEN_LOOP_METRICS


# --------------------------------------------------------------------------------------------------
# The job
# --------------------------------------------------------------------------------------------------

def _check_outputs(job: SweepJob) -> None:
    from ..io.atomic import check_not_input

    outs = [p for p in (job.table, job.summary, job.rrd, job.plot) if p is not None]
    for out in outs:
        check_not_input(out, job.logs)
    for p in (job.table, job.summary):
        if p is not None and p.suffix.lower() not in (".csv", ".parquet"):
            raise OutputError("a table must end in .csv or .parquet", source=str(p))
    if job.rrd is not None and job.rrd.suffix.lower() != ".rrd":
        raise OutputError("the Rerun recording must end in .rrd", source=str(job.rrd))
    if job.plot is not None:
        if job.plot.suffix.lower() != ".png":
            raise OutputError("the plot of the Pareto front must end in .png", source=str(job.plot))
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            raise OutputError("--plot needs matplotlib (pip install 'mcs-replay[plot]')",
                              source=str(job.plot)) from None
    if len({p.resolve() for p in outs}) != len(outs):
        raise OutputError("two outputs name the same file", source=str(outs[0]))
    if any(p.suffix.lower() == ".parquet" for p in outs):
        try:
            import pyarrow  # noqa: F401
        except ImportError:
            raise OutputError("writing .parquet needs pyarrow (pip install pyarrow); or write .csv",
                              source=str(next(p for p in outs if p.suffix.lower() == ".parquet"))) from None


def _workers(job: SweepJob) -> int:
    if job.jobs is None:
        return max(1, min(os.cpu_count() or 1, len(job.logs)))
    if isinstance(job.jobs, bool) or int(job.jobs) != job.jobs or job.jobs < 1:
        raise SpecError(f"--jobs must be a whole number >= 1, got {job.jobs!r}", where="--jobs")
    return min(int(job.jobs), len(job.logs))


_MIN_CHUNK = 16
"""On a cluster, a log's settings are split in pieces of at least this many (each piece is one batch)."""


def _tasks(job: SweepJob, settings: tuple[Setting, ...], gains: dict[str, float], params: Any, checked: bool,
           executor: Any, progress: Progress, failed: dict[int, McsReplayError]) -> list[tuple[_Task, Any]]:
    """The pieces of work: one per log locally; on a cluster with the log's signals, its settings split."""
    from .executor import DaskExecutor

    if not isinstance(executor, DaskExecutor):
        return [(_Task(i, Path(p), job, settings, gains, params, checked), None)
                for i, p in enumerate(job.logs)]
    pieces = max(1, min(math.ceil(2 * executor.workers / len(job.logs)), len(settings) // _MIN_CHUNK))
    bounds = np.linspace(0, len(settings), pieces + 1).round().astype(int)
    tasks = []
    for i, p in enumerate(job.logs):
        progress.stage(f"reading {p}")
        try:
            data = executor.share(_read(job, Path(p)))
        except McsReplayError as e:
            if not job.keep_going:
                raise
            failed[i] = e.at(source=str(p))
            continue
        tasks += [(_Task(i, Path(p), job, settings[a:b], gains, params, checked), data)
                  for a, b in itertools.pairwise(bounds) if b > a]
    return tasks


def _evaluate(tasks: Sequence[tuple[_Task, Any]], executor: Any, n_logs: int,
              on_done: Callable[[int], None], failed: dict[int, McsReplayError],
              keep_going: bool) -> list[Any]:
    """Every task's result, merged per log in the logs' order (rows in setting order, notes in task order);
    None for a log in ``failed`` (``keep_going``: its pieces' errors are put there)."""
    from .executor import PieceFailed

    results = executor.map(sweep_log, tasks, lambda i: on_done(len(tasks[i][0].settings)),
                           keep_going=keep_going)
    failed.update({t.index: r.error.at(source=str(t.log)) for (t, _), r in zip(tasks, results, strict=True)
                   if isinstance(r, PieceFailed) and t.index not in failed})
    merged: list[Any] = [None] * n_logs
    for (t, _), result in zip(tasks, results, strict=True):
        if t.index in failed:
            continue
        rows, info, notes = result
        if merged[t.index] is None:
            merged[t.index] = ([], info, [])
        merged[t.index][0].extend(rows)
        merged[t.index][2].extend(n for n in notes if n not in merged[t.index][2])
    return merged


def _emit(notes: Sequence[str], seen: set[str]) -> None:
    for note in notes:
        if note not in seen:
            seen.add(note)
            warnings.warn(McsReplayWarning(note), stacklevel=3)


def run_sweep_job(job: SweepJob, progress: Progress | None = None) -> SweepReport:
    """Run one ``sweep`` job: evaluate every setting on every log, aggregate, rank, write the outputs.

    Parameters
    ----------
    job : SweepJob
        What to do.
    progress : Progress, optional
        Told of each stage and the facts worth telling; a :class:`SweepProgress` also
        shows a bar of log × setting evaluations.

    Returns
    -------
    SweepReport
        Rows, aggregates, the best setting per metric and the ranking.

    Raises
    ------
    SpecError
        On a malformed or empty grid, a parameter a filter does not take, a value it
        refuses (when the tick rate is known before reading: with a plant or ``--rate``),
        an unknown gain or metric, a plant mode that does not exist, or ``--jobs`` < 1.
    InputError
        If a log cannot be read or holds no tick in the window.
    OutputError
        If an output path is wrong or cannot be written.
    """
    from ..sim.registry import get_plant

    progress = progress or NullProgress()
    if not job.logs:
        raise InputError("no log given")
    plant = get_plant(job.plant) if job.plant else None
    closed = plant is not None
    if plant is not None:
        _plant_axes(plant, job.setpoint_mode or plant.modes[0])
        grids: list[GridSpec] = [parse_run_grid_spec(t, plant.gain_docs) for t in job.grids]
        gains = parse_gains(job.gains, plant.gain_docs)
    else:
        if job.gains:
            raise SpecError("--gains needs --plant", where="--gains")
        grids = [parse_grid_spec(t) for t in job.grids]
        gains = {}
    settings = tuple(expand_grids(grids))
    metrics = metric_table(closed)
    ranked_by = job.metric or DEFAULT_METRIC["closed" if closed else "open"]
    ranked = [m.name for m in metrics if m.lower_is_better is not None]
    if ranked_by not in ranked:
        raise SpecError(f"unknown metric {ranked_by!r} ({'closed' if closed else 'open'}-loop metrics: "
                        f"{', '.join(ranked)})", where="--metric")
    pareto_metrics = parse_pareto(",".join(job.pareto) if job.pareto else None, closed)
    workers = _workers(job)
    _check_outputs(job)
    params = None
    checked = False
    rate = job.window.rate_hz
    h0_known = 1.0 / rate if rate else 1.0 / plant.rate_hz if plant is not None else None
    if h0_known is not None:
        check_settings(settings, h0_known, grids)
        checked = True
    if plant is not None:
        from ..filters import FILTERS
        from ..sim.registry import apply_kinematics, load_plant_params

        params = apply_kinematics(plant, load_plant_params(plant, job.plant_params), job.kinematics)
        resolve_frame(job.frame, plant.frame_axes(job.setpoint_mode), "", (), plant.name)
        linear = ", ".join(name for name, f in FILTERS.items() if f.linear is not None)
        for g in grids:
            if FILTERS[g.name].linear is None:
                raise SpecError(f"{g.name!r} has no linear form, so it cannot run inside the "
                                f"{plant.name}'s loop (closed-loop sweeps take {linear})",
                                where=f"run {g.text!r}")
        for run in _runs(plant, settings, gains):
            plant.gains(run)  # an unknown gain or a bad value fails here, naming the run
    from .executor import make_executor

    with make_executor(workers, job.cluster) as executor:
        progress.info(f"{len(settings)} setting{'s' if len(settings) > 1 else ''} × {len(job.logs)} "
                      f"log{'s' if len(job.logs) > 1 else ''}"
                      + (f", {plant.name} closed loop" if plant is not None else ", open loop")
                      + (f", {executor.description}" if executor.workers > 1 or job.cluster else ""))
        failed: dict[int, McsReplayError] = {}
        tasks = _tasks(job, settings, gains, params, checked, executor, progress, failed)
        progress.stage("evaluating")
        start = getattr(progress, "start", None)
        advance = getattr(progress, "advance", None)
        if start is not None:
            start(len(settings) * len(job.logs))
        results = _evaluate(tasks, executor, len(job.logs),
                            lambda n: advance(n) if advance is not None else None, failed, job.keep_going)
    if len(failed) == len(job.logs):
        raise failed[min(failed)]
    skipped = [(str(job.logs[i]), str(e)) for i, e in sorted(failed.items())]
    job = replace(job, logs=[p for i, p in enumerate(job.logs) if i not in failed])  # what the rest is about
    results = [r for r in results if r is not None]
    seen: set[str] = set()
    rows: list[dict[str, Any]] = []
    logs = []
    for r, info, notes in results:
        _emit(notes, seen)
        rows.extend(r)
        logs.append(info)
    if not closed:
        rates = {i["rate_hz"] for i in logs}
        if len(rates) > 1:
            listed = ", ".join(f"{r:g}" for r in sorted(rates))
            progress.info(f"the logs have different tick rates ({listed} Hz): their metrics depend on it; "
                          "give --rate to compare at one rate")
    aggregates = aggregate_rows(rows, metrics)
    if closed:
        defaults = plant.default_gains if plant is not None else "paper's"
        text = {s.label: _gains_text({**gains, **s.gains}, s.filter.name, defaults) for s in settings}
        for a in aggregates:
            a["gains_text"] = text.get(a["setting"], "")
    by_label = {s.label: s for s in settings}
    front, front_notes = _mark_fronts(rows, aggregates, *pareto_metrics, grids, by_label)
    best = _best(aggregates, metrics, grids, by_label)
    ranking = _rank(aggregates, ranked_by)
    excluded = _excluded_list(aggregates, metrics)
    for a in aggregates:
        a.pop("gains_text", None)
    written: list[Path] = []
    for path, data in ((job.table, rows), (job.summary, aggregates)):
        if path is not None:
            _write_table(path, data, metrics)
            written.append(path)
            progress.info(f"wrote {path}")
    report = SweepReport(settings, metrics, closed, rows, aggregates, best, ranked_by, ranking, excluded,
                         pareto_metrics, front, front_notes, logs, written, skipped)
    if job.rrd is not None:
        progress.stage(f"writing {job.rrd}")
        _write_rrd(job, report, grids, plant, params, gains)
        written.append(job.rrd)
        progress.info(f"wrote {job.rrd}")
    if job.plot is not None:
        _write_plot(job.plot, report)
        written.append(job.plot)
        progress.info(f"wrote {job.plot}")
    return report


_ID_COLUMNS = ("log", "setting", "filter", "axis")
_WINDOW_COLUMNS = ("window_start_s", "window_end_s", "window_start_log_time_ns", "window_end_log_time_ns")
_META_COLUMNS = (*_WINDOW_COLUMNS, "rate_hz", "n_ticks", "n_logs", "mode", "setpoint_mode", "kinematics",
                 "frame", "gains", "gains_given", "undefined", "not_applicable", "not_meaningful", "pareto")


def _write_table(path: Path, rows: Sequence[dict[str, Any]], metrics: Sequence[Metric]) -> None:
    from ..io.table_writer import row_columns, write_table

    # identifying columns, then every parameter (of any grid), then the rest as the rows give them
    names = {m.name for m in metrics}
    columns = row_columns(rows)
    ids = [c for c in _ID_COLUMNS if c in columns]
    rest = [c for c in columns if c not in ids]
    params = [c for c in rest if c not in _META_COLUMNS and c not in names
              and not any(c.startswith(f"{m}_") for m in names)]
    write_table(path, rows, columns=ids + params + [c for c in rest if c not in params])


# --------------------------------------------------------------------------------------------------
# The Rerun recording
# --------------------------------------------------------------------------------------------------

_COLORS = [(70, 160, 255), (255, 120, 60), (90, 210, 120), (160, 120, 255), (60, 215, 215), (120, 120, 120),
           (230, 70, 70), (180, 140, 100)]
_PAPER_COLOR = (235, 85, 160)
_MAX_GROUPS = 8
_NOTE_PATH = "notes"
_FRONT_NOTE_PATH = "pareto_notes"


def _front_text(report: SweepReport) -> str:
    """The front tab's note: what the axes are, the front sorted by x, and what was left out."""
    xm, ym = report.pareto_metrics
    lines = [f"Pareto front: the settings no other beats in both {xm} (x) and {ym} (y), lower is better in "
             "both (red, joined in order of x; grey: dominated). Hover a point for its setting."]
    for note in report.pareto_notes:
        lines.append(f"{note['axis']}: {note['n_front']} of {note['n_settings']} on the front"
                     + (f"; never on it: {note['why']}" if note["why"] else ""))
        lines += [f"  {f['setting']}: {xm} {f['x']:.4g}, {ym} {f['y']:.4g}"
                  + (f" ({f['edge']})" if f["edge"] else "")
                  for f in report.pareto if f["axis"] == note["axis"]][:40]
    for e in report.excluded[:40]:
        lines.append(f"not ranked by {', '.join(e['metrics'])} ({e['axis']}): {e['setting']}: {e['reason']}")
    return "\n".join(lines)


def _front_data(report: SweepReport) -> list[dict[str, Any]]:
    """Per axis, what a picture of the front needs: labels, x and y means (NaN: not drawn), on the front."""
    units = {m.name: m.unit for m in report.metrics}
    xm, ym = report.pareto_metrics
    n_logs = len(report.logs)
    out = []
    for note in report.pareto_notes:
        mine = [a for a in report.aggregates if a["axis"] == note["axis"]]
        x, y = _front_values(mine, xm, ym, "_mean")
        over = f", mean over {n_logs} logs" if n_logs > 1 else ""
        out.append({"axis": note["axis"], "labels": tuple(a["setting"] for a in mine), "x": x, "y": y,
                    "on_front": np.array([bool(a.get("pareto")) for a in mine]),
                    "x_label": f"{xm} [{units.get(xm, '')}]", "y_label": f"{ym} [{units.get(ym, '')}]",
                    "title": f"{note['axis']}: {note['n_front']} of {note['n_settings']} settings on the "
                             f"front{over}"})
    return out


def _write_plot(path: Path, report: SweepReport) -> None:
    from ..io.pareto_plot import FrontPlot, write_front_png

    panels = [FrontPlot(d["title"], d["x_label"], d["y_label"], d["x"], d["y"], d["on_front"], d["labels"])
              for d in _front_data(report)]
    loop = "closed" if report.closed_loop else "open"
    write_front_png(path, panels, title=f"Pareto front of {len(report.settings)} settings ({loop} loop): "
                                        f"{report.pareto_metrics[0]} against {report.pareto_metrics[1]}")


def _overlay_settings(report: SweepReport, n: int) -> list[str]:
    """The labels of the best ``n`` settings by the ranking metric (the best of each axis first)."""
    out: list[str] = []
    axes = list(dict.fromkeys(r["axis"] for r in report.ranking))
    for rank in range(1, n + 1):
        for axis in axes:
            for r in report.ranking:
                if (r["axis"] == axis and r["rank"] == rank and r["setting"] not in out
                        and math.isfinite(r["mean"])):
                    out.append(r["setting"])
    return out[:n]


def _responses(job: SweepJob, log: Path, plant: Any, params: Any, gains: dict[str, float],
               chosen: Sequence[Setting]) -> tuple[SampledLog, dict[str, dict[str, dict[str, np.ndarray]]]]:
    """Re-run a few settings on one log, keeping their responses: label -> axis -> name -> (n,).

    With a plant the responses are written back in the log's frame, as the returned log's setpoints are."""
    from ..filters import get_filter

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", McsReplayWarning)
        sampled, frame, _ = _sample(job, log, plant, params=params, to_model_frame=False)
        grid = sampled.grid
        out: dict[str, dict[str, dict[str, np.ndarray]]] = {}
        if plant is None:
            paper = parse_grid_spec(PAPER_DEFAULT_OPEN_LOOP).settings()[0]
            paper = replace(paper, label=f"paper: {PAPER_DEFAULT_OPEN_LOOP}")
            for s in [*chosen, paper]:
                out[s.label] = {}
                for axis, x in sampled.setpoints.items():
                    res = get_filter(s.filter.name)(x, grid.h0, q0=_initial(sampled, axis), **s.filter.params)
                    out[s.label][axis] = {"response": res.q, "rate": res.qd}
            return sampled, out
        runs = _runs(plant, chosen, gains)
        paper = next(r for r in plant.paper_runs() if r.filter.name == "mcs")
        paper = replace(paper, label=f"paper: {paper.filter.text or paper.filter.name}")
        runs.append(paper)
        from ..frames import batch_in_frame

        model_setpoints = to_model(sampled.setpoints, frame) if frame is not None else sampled.setpoints
        batch = plant.simulate(model_setpoints, grid.h0, runs, mode=job.compare,
                               setpoint_mode=job.setpoint_mode or plant.modes[0], params=params,
                               noise=job.noise, t_ns=grid.t_ns)
        batch = batch_in_frame(batch, frame)
        for b, run in enumerate(batch.runs):
            sig = batch.run(b)
            out[run.label] = {axis: {"response": sig[plant.response(axis)],
                                     "command": sig.get(plant.command(axis), np.full(len(grid), np.nan))}
                              for axis in sampled.setpoints}
    return sampled, out


def _write_rrd(job: SweepJob, report: SweepReport, grids: Sequence[GridSpec], plant: Any, params: Any,
               gains: dict[str, float]) -> None:
    from ..io.atomic import atomic_output
    from ..io.rerun_writer import (
        MEASURED_COLOR,
        SETPOINT_COLOR,
        TIMELINE,
        Panel,
        PanelGroup,
        Scatter,
        Series,
        entity_path,
        robust_range,
        write_recording,
    )

    metrics = [m for m in report.metrics if m.lower_is_better is not None]
    by_label = {s.label: s for s in report.settings}
    agg = {(a["setting"], a["axis"]): a for a in report.aggregates}
    axes = list(dict.fromkeys(a["axis"] for a in report.aggregates))
    n_logs = len(report.logs)
    series: list[Series] = []
    tabs: list[PanelGroup] = []
    first_timeline = None
    grid_names = _grid_names(grids)
    scatters: list[Scatter] = []

    # the Pareto front first: the tab the recording opens on
    front_panels = [Panel("note", (_FRONT_NOTE_PATH,), kind="text")]
    for d in _front_data(report):
        path = entity_path("pareto", d["axis"])
        scatters.append(Scatter(path, d["x"], d["y"], d["on_front"], d["labels"], d["x_label"], d["y_label"],
                                color=_PAPER_COLOR))
        front_panels.append(Panel(d["title"], (path,), kind="scatter"))
    tabs.append(PanelGroup("Pareto front", tuple(front_panels), (0.2,) + (1.0,) * (len(front_panels) - 1)))

    def timed(path: str, name: str, color: tuple[int, int, int], t_ns: np.ndarray, values: np.ndarray,
              width: float = 2.0, step: bool = False) -> None:
        series.append(Series(path, name, np.asarray(t_ns, dtype=np.int64), np.asarray(values, np.float64),
                             color, width, step))

    def view(title: str, paths: Sequence[str], y_range: tuple[float, float] | None = None,
             legend: bool | None = None) -> Panel:
        return Panel(title, tuple(paths), y_range, legend=len(paths) > 1 if legend is None else legend)

    # metrics against each swept parameter: a tab per (grid, parameter), on a sequence timeline named after it
    for g, grid in enumerate(grids):
        mine = [s for s in report.settings if s.grid == g]
        swept = [p for p, a in enumerate(grid.axes) if a.swept]
        for p in swept:
            ax = grid.axes[p]
            timeline = ax.key
            first_timeline = first_timeline or timeline
            root = entity_path("sweep", grid_names[g], ax.key)
            others = [o for o in swept if o != p]
            groups: dict[tuple[int, ...], list[Setting]] = {}
            for s in mine:
                groups.setdefault(tuple(s.index[o] for o in others), []).append(s)
            keys = list(groups)
            if len(keys) > _MAX_GROUPS:
                keys = [keys[round(i)] for i in np.linspace(0, len(keys) - 1, _MAX_GROUPS)]
            value_path = f"{root}/value"
            numeric = [float(v) if isinstance(v, (int, float)) else math.nan for v in ax.values]
            series.append(Series(value_path, ax.key, np.arange(len(ax.values), dtype=np.int64),
                                 np.array(numeric), (110, 110, 110), 3.0, timeline=timeline, points=True))
            over = f"; metrics: mean over the {n_logs} logs" if n_logs > 1 else ""
            panels = [view(f"{ax.key} at each index of the {ax.key} timeline{over}", [value_path])]
            for mi, m in enumerate(metrics):
                paths = []
                for gi, key in enumerate(keys):
                    members = sorted(groups[key], key=lambda s, p=p: s.index[p])
                    glabel = ",".join(f"{grid.axes[o].key}={grid.axes[o].texts[i]}"
                                      for o, i in zip(others, key, strict=True))
                    for ai, axis in enumerate(axes):
                        color = _COLORS[(gi * len(axes) + ai) % len(_COLORS)]
                        idx = np.array([s.index[p] for s in members], dtype=np.int64)
                        # a metric not meaningful for a setting is a gap, as it is out of the ranking
                        vals = np.array([math.nan if m.name in _excluded(agg[(s.label, axis)])
                                         else agg[(s.label, axis)][f"{m.name}_mean"] for s in members])
                        name = " ".join(t for t in (glabel, axis if len(axes) > 1 else "") if t) or m.name
                        path = f"{root}/{entity_path(m.name, glabel or 'all', axis)}"
                        series.append(Series(path, name, idx, vals.astype(np.float64), color, 2.0,
                                             timeline=timeline))
                        paths.append(path)
                unit = f" [{m.unit}]" if m.unit and m.unit != "-" else ""
                # one legend (the first metric's): the colors mean the same in every panel
                panels.append(view(f"{m.name}{unit}", paths, legend=mi == 0 and len(paths) > 1))
            tabs.append(PanelGroup(f"metrics vs {ax.key} ({grid_names[g]})", tuple(panels), columns=4))

    # responses of the best few settings and the paper's default on the log's timeline
    chosen = [by_label[label] for label in _overlay_settings(report, job.overlays)]
    note = (f"Responses of the best {len(chosen)} settings by {report.ranked_by} and of the paper's default "
            f"MCS setting, on the log_time timeline: pick log_time in the time panel's timeline menu "
            f"(the metric tabs use the parameter timelines).")
    for log in job.logs[:job.overlay_logs]:
        sampled, resp = _responses(job, Path(log), plant, params, gains, chosen)
        t = sampled.grid.t_ns
        lname = Path(log).name
        panels = [Panel("note", (_NOTE_PATH,), kind="text")]
        for axis in sampled.setpoints:
            base = entity_path("responses", lname, axis)
            sp = sampled.pairs[axis].setpoint
            paths = [f"{base}/setpoint"]
            timed(paths[0], "setpoint", SETPOINT_COLOR, sp.t_ns, sp.values, 1.5, step=True)
            if sampled.pairs[axis].measured is not None:
                mm = sampled.pairs[axis].measured
                paths.append(f"{base}/recorded")
                timed(paths[-1], "recorded", MEASURED_COLOR, mm.t_ns, mm.values, 1.5)
            second, second_values = [], []
            key2 = "rate" if plant is None else "command"
            for i, (label, per_axis) in enumerate(resp.items()):
                color = _PAPER_COLOR if label.startswith("paper") else _COLORS[i % len(_COLORS)]
                p1 = f"{base}/{entity_path(label)}/response"
                timed(p1, label, color, t, per_axis[axis]["response"])
                paths.append(p1)
                p2 = f"{base}/{entity_path(label)}/{key2}"
                timed(p2, label, color, t, per_axis[axis][key2], 1.5)
                second.append(p2)
                second_values.append(per_axis[axis][key2])
            what = "q" if plant is None else f"simulated {plant.response(axis)}"
            panels.append(view(f"{lname} — {axis}: setpoint and {what}", paths))
            cmd = "" if plant is None else plant.command(axis)
            panels.append(view(f"{lname} — {axis}: " + ("q̇ (/s)" if plant is None else
                                                        "the controller's command" if cmd == "command"
                                                        else f"command {cmd}"),
                               second, robust_range(second_values) if plant is None else None))
        shares = (0.25,) + (1.0,) * (len(panels) - 1)
        tabs.append(PanelGroup(f"responses: {lname}", tuple(panels), shares))

    assert job.rrd is not None
    with atomic_output(job.rrd) as tmp:
        write_recording(tmp, series, tabs, app_id="mcs-replay-sweep",
                        recording_name=f"sweep of {len(report.settings)} settings over {n_logs} logs",
                        texts={_NOTE_PATH: note, _FRONT_NOTE_PATH: _front_text(report)},
                        timeline=first_timeline or TIMELINE, scatters=scatters)


def _grid_names(grids: Sequence[GridSpec]) -> list[str]:
    names: list[str] = []
    for g in grids:
        base, n = g.base, 1
        name = base
        while name in names:
            n += 1
            name = f"{base}_{n}"
        names.append(name)
    return names
