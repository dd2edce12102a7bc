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
(``cluster``: the settings of a log are then also split across the workers);
:mod:`mcs_replay.jobs.executor` is the one place that knows how. Either way the
results are those of a run in this process. The workers read their own logs --
a path they share with the client, or a URL (:mod:`mcs_replay.io.remote`) -- and
keep the last logs they sampled, by content (a log split into pieces is read once
per worker): the client sends paths and options, so its memory and time do not
grow with the fleet.

**No lost work.** With a results folder (``resume``, or by default
``TABLE.results`` beside the table while the sweep runs), every piece is written
to it as it arrives (:mod:`mcs_replay.jobs.results_store`: a Parquet dataset keyed
by the log's content hash and the setting); what is already there is not
computed again. The result has one row
per log × setting × axis, the mean, median, p90 and worst over the logs per
setting and axis, the best setting per metric, the ranking by one metric and the
Pareto front of two.

**Steps.** The steps of each setpoint are found once per log
(:func:`mcs_replay.metrics.detect_steps` with the job's ``step_detection``, from
the setpoint alone) and every setting's run is measured on them, as ``replay``
measures its runs: a sweep and a replay of one log give the same numbers.

**Aggregates and NaN.** Every metric here is better lower (except
``n_steps``, which is not ranked). Per setting and axis the mean, median, 90th
percentile and worst over the logs are NaN-safe: a log where a metric is NaN --
the run's (a step that did not settle) or not applicable there (the row's
``not_applicable``: the step metrics of a setpoint without steps, the effort of a
plant without a command) -- is left out of them and never turns them infinite;
the run's NaNs are counted (``<metric>_n_undefined``), and the ranking puts a
setting undefined on fewer logs first, then the lower mean, then the lower worst.
When a metric is left out on every log, the summaries are NaN, with the reason in
the aggregate's ``undefined``. A log whose setpoint is constant or quiet
(:func:`mcs_replay.metrics.quiet_setpoint`: every generator scores 0 on it) is
reported and left out of every aggregate. Integral closed-loop metrics grow with
the log's length; their per-second forms (:data:`PER_SECOND_METRICS`) weigh a
short and a long log alike, and rank by default. Each log's value is also
divided by the baseline setting's on the same log (``--baseline``, default the
paper's conventional filter): ``<metric>_vs_baseline`` is the median of those
ratios. A log given twice (the same content, :func:`content_hash`) is warned of: it
weighs twice in every aggregate.
"""

from __future__ import annotations

import collections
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
from .sampling import SampledLog, Sampling, for_log, sample_log
from .sweep_grid import (
    GridSpec,
    Setting,
    check_settings,
    expand_grids,
    parse_gains,
    parse_grid_spec,
    parse_run_grid_spec,
    per_tick_settings,
)

__all__ = [
    "DEFAULT_BASELINE",
    "DEFAULT_METRIC",
    "DEFAULT_PARETO",
    "OPEN_LOOP_METRICS",
    "PAPER_DEFAULT_OPEN_LOOP",
    "PER_SECOND_METRICS",
    "SweepJob",
    "SweepProgress",
    "SweepReport",
    "aggregate_rows",
    "content_hash",
    "metric_table",
    "parse_pareto",
    "rms_d2q",
    "run_sweep_job",
    "sweep_log",
]

OPEN_LOOP_METRICS: tuple[Metric, ...] = (
    Metric("lag_s", "s", "the delay that best aligns q with the setpoint (|metrics.best_lag|, a lead "
           "searched too and counted as a lag)", True),
    Metric("rms_error", "x", "tracking error: RMS over the ticks of q - x", True),
    Metric("lag_qd_s", "s", "the delay (|metrics.best_lag|, a lead too) that best aligns q̇ with the "
           "reference derivative (the derivative of the zero-phase smoothed setpoint, "
           "metrics.reference_derivative; used only for scoring)", True),
    Metric("rms_error_qd", "x/s", "q̇'s error: RMS over the ticks of q̇ minus the reference derivative",
           True),
    Metric("rms_qd", "x/s", "RMS of q̇", True),
    Metric("peak_qd", "x/s", "largest |q̇|", True),
    Metric("rms_qdd", "x/s²", "RMS of q̈", True),
    Metric("peak_qdd", "x/s²", "largest |q̈|", True),
    Metric("rms_jerk", "x/s³", "smoothness: RMS of (q̈[k] - q̈[k-1]) / h0", True),
    Metric("rms_d2q", "x/s²", "roughness of q itself: RMS over ticks 2..n-1 of "
           "(q[k] - 2 q[k-1] + q[k-2]) / h0² (from q alone: what the generator's own q̈ says does not "
           "enter)", True),
    Metric("noise_gain_q", "-", "std of q per std of white noise added to the setpoint (independent per "
           "tick); closed form for linear generators, measured for the others "
           "(metrics.measured_noise_gains)", True),
    Metric("noise_gain_qd", "1/s", "std of q̇ (x/s) per std (x) of white noise on the setpoint", True),
    Metric("noise_gain_qdd", "1/s²", "std of q̈ (x/s²) per std (x) of white noise on the setpoint", True),
)
"""The open-loop metrics of a setting against the sampled setpoint x, in table order.

``x`` stands for the setpoint's unit. Every generator is judged on the same
quantities (:data:`mcs_replay.metrics.CHOICES` states each choice): the lag and
error of q against the setpoint and of q̇ against the reference derivative, and
the noise gains. The noise gains of a linear generator are the H2 norms of its
impulse responses (:func:`mcs_replay.filters.batch.noise_gains`): output standard
deviation per unit input standard deviation, one independent noise sample per
tick; they depend on the setting and the tick rate only. Those of ``levant`` and
``ruckig`` are measured (:func:`mcs_replay.metrics.measured_noise_gains`).

The q̇ and q̈ metrics measure the generator's own derivative outputs; for some
settings one of them is constant by construction (MCS's q̈ at h0/h = 0.5) and the
ranking and the front leave it out (:mod:`mcs_replay.pareto`). ``rms_d2q`` measures
the same roughness from q alone, so it means the same for every generator.
"""

DEFAULT_METRIC = {"open": "rms_error_qd", "closed": "istae_per_s"}
"""The metric that ranks the settings when ``--metric`` is not given (and picks the overlays).

Each is meaningful for every generator and zero for none by construction: open loop
``rms_error_qd``, the RMS error of q̇ against the reference derivative (a lag and a
noise cost in one: ``fd`` passes q = x and wins ``rms_error`` by construction, but
its q̇ is scored like every other's); closed loop ``istae_per_s``, ISTAE over the
log's ∫√t dt, so that a long log does not outweigh a short one."""

DEFAULT_PARETO = {"open": ("lag_qd_s", "noise_gain_qd"), "closed": ("iae_per_s", "effort_tv_per_s")}
"""The two metrics of the Pareto front when ``--pareto`` is not given: lag against noise gain.

Open loop: ``lag_qd_s``, the delay of q̇ behind the reference derivative (the
derivative of the zero-phase smoothed setpoint, :func:`mcs_replay.metrics.reference_derivative`;
every generator's q̇ lags it, ``fd``'s too, where q's own lag is 0 by construction),
against ``noise_gain_qd``, how much white noise on the setpoint reaches q̇ (1/s).
Closed loop: ``iae_per_s`` (∫|e| dt per second of log: what the response's lag
behind the setpoint costs; defined for every setpoint, where ``rise_time_s`` needs
steps, which a real flight's setpoint often has none of) against ``effort_tv_per_s``
(the total variation of the controller's command per second: how rough what the
actuators are asked is). Per second, so the means over logs of different lengths
weigh each log alike."""

PER_SECOND_METRICS: tuple[Metric, ...] = (
    Metric("istae_per_s", "x", "ISTAE per ∫√t dt over the log (= istae / (2/3 T^1.5), T the log's length): "
           "the √t-weighted mean |e|, so a long log does not outweigh a short one", True),
    Metric("iae_per_s", "x", "IAE per second of log (= iae / T): the mean |e|", True),
    Metric("effort_tv_per_s", "u/s", "the command's total variation per second of log (= effort_tv / T)",
           True),
    Metric("saturation_per_s", "-", "the fraction of the log with the command saturated (= saturation_s / T)",
           True),
)
"""The closed-loop integral metrics normalised by the log's duration (sweep only; ``replay`` prints the
integrals). A NaN or not-applicable integral makes its per-second form so too."""

_PER_SECOND = {"istae_per_s": "istae", "iae_per_s": "iae", "effort_tv_per_s": "effort_tv",
               "saturation_per_s": "saturation_s"}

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
    """``--rrd``: the Rerun recording (``-``: to stdout)."""
    plot: Path | None = None
    """``--plot``: a picture of the Pareto front, ``.png``, ``.svg`` or ``.html`` (matplotlib)."""
    live: str | None = None
    """Stream the recording into a viewer too: ``spawn`` (``--spawn``) or a gRPC address (``--connect``)."""
    overlays: int = 3
    """How many of the best settings the recording overlays (besides the paper's default)."""
    overlay_logs: int = 4
    """On how many logs (the first ones) the recording overlays responses."""
    step_detection: StepDetection = DEFAULT_DETECTION
    """What counts as a step of a setpoint (``--steps``), for the step metrics."""
    resume: Path | None = None
    """``--resume DIR``: the results dataset (:mod:`~mcs_replay.jobs.results_store`): the pieces in it are
    taken, not computed, and every new one is added as it arrives; the folder is kept. None: the pieces
    stream into ``TABLE.results`` beside the table (or the first output), removed once the outputs are
    written -- an interrupted run leaves it, to resume from."""
    baseline: str | None = None
    """``--baseline SPEC``: the setting every log's values are also divided by (one grid spec of one
    setting); None: :data:`DEFAULT_BASELINE`; ``"none"``: no baseline."""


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
    column, ``rate_hz``, ``h0_s`` (the log's tick period), ``selectors`` (with alternatives or per-log
    selectors: JSON, signal -> the selector read on the log), ``n_ticks``, closed loop also ``mode``,
    ``setpoint_mode``, ``kinematics``, ``frame`` (the log's, :mod:`mcs_replay.frames`), ``gains`` (every
    gain used, JSON) and ``gains_given`` (the keys set by the grid or ``--gains``; the others are the
    paper's for the filter), then the metrics, then (closed loop) ``undefined`` (JSON: metric -> why it is
    NaN) and ``not_applicable`` (the NaN metrics that are the setpoint's or the plant's, not the run's:
    comma-separated), (open loop) ``not_meaningful`` (JSON: metric -> why it does not rank this setting,
    :func:`mcs_replay.pareto.not_meaningful`; the value is kept), and ``pareto`` (bool: the setting is on
    this log's and axis's Pareto front of :attr:`pareto_metrics`, by the row's own values)."""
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
    """Per log: ``log``, ``rate_hz``, ``h0_s``, ``rate_reason``, ``n_ticks``, ``frame`` and ``frame_reason``
    (closed loop; ``""`` open loop or for a plant without a frame)."""
    written: list[Path]
    """The files written."""
    skipped: list[tuple[str, str]] = field(default_factory=list)
    """With ``keep_going``: each log skipped and why (its error), in the logs' order."""
    baseline: str | None = None
    """The baseline setting's label (``<metric>_vs_baseline`` divides by it); None: no baseline."""
    quiet: list[dict[str, Any]] = field(default_factory=list)
    """The logs and axes left out of the aggregates because their setpoint is constant or quiet:
    ``log``, ``axis``, ``why`` (:func:`mcs_replay.metrics.quiet_setpoint`)."""
    duplicates: list[tuple[str, str]] = field(default_factory=list)
    """The logs given twice: (a later path, the first path with the same content); each is warned of."""
    not_aggregated: dict[str, str] = field(default_factory=dict)
    """The settings left out of :attr:`aggregates` (and so of every ranking) because the logs differ in
    tick rate and the setting is given per tick: label -> why
    (:func:`~mcs_replay.jobs.sweep_grid.per_tick_settings`). Their rows are in :attr:`rows`."""


# --------------------------------------------------------------------------------------------------
# One log
# --------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Task:
    """What a worker needs for one log and some of its settings (all picklable: the plant travels by name)."""

    index: int
    log: Path | str  # a URL stays a string (mcs_replay.io.remote)
    job: SweepJob  # without its logs: a piece's size does not grow with the fleet
    settings: tuple[Setting, ...]
    gains: dict[str, float]
    plant_params: Any
    checked: bool  # the settings were already checked at this log's tick period
    log_key: str | None = None  # the log's content hash, when the client has it (the results dataset)
    job_key: str = ""  # the job's fingerprint: with log_key, the key of the worker's sampled-log cache


def _plant_axes(plant: Any, setpoint_mode: str) -> tuple[str, ...]:
    return plant.resolve_mode(setpoint_mode)[1]


def _sample(job: SweepJob, log: Path | str, plant: Any, data: Any = None, *, params: Any = None,
            to_model_frame: bool = True) -> tuple[SampledLog, Frame | None, str]:
    """The log held on its grid, with a plant in the model's frame (``to_model_frame``), its frame and why.

    ``log`` may be a URL (read through a local copy, :func:`mcs_replay.io.remote.local_copy`)."""
    from ..io.remote import as_location, local_copy

    job = for_log(job, log)
    log = as_location(log)
    with local_copy(log) as local:
        sampled = sample_log(local, job.setpoints, job.measured, read=job.read, window=job.window,
                             plant=plant, setpoint_mode=job.setpoint_mode, signals=data, params=params)
    for note in sampled.log.notes:
        warnings.warn(McsReplayWarning(f"{log}: {note}"), stacklevel=2)
    if plant is None:
        return sampled, None, ""
    frame, reason = resolve_frame(job.frame, plant.frame_axes(job.setpoint_mode), sampled.log.format.value,
                                  sampled.log.selectors(), plant.name)
    if frame is not None and to_model_frame:
        sampled = replace(sampled, setpoints=to_model(sampled.setpoints, frame),
                          measured=to_model(sampled.measured, frame))
    return sampled, frame, reason


def _open_loop_metrics(settings: Sequence[Setting], x: np.ndarray, q0: float, h0: float,
                       xd_ref: np.ndarray) -> list[dict[str, float]]:
    """The open-loop metrics of every setting over one setpoint: linear forms batched, the rest one by one.

    ``xd_ref`` (shape (n,), x/s) is the reference derivative q̇ is scored against."""
    from ..filters import get_filter
    from ..filters.batch import LANES, MAX_BATCH_ORDER, batch_stats, noise_gains, output_stats, ramp_lag
    from ..metrics import best_lag, measured_noise_gains, rms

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

    def lag(ref: np.ndarray, y: np.ndarray, i: int) -> float:
        # the magnitude of the best delay, a lead searched too (metrics.CHOICES)
        return abs(best_lag(ref, y, h0, lag_window(i), lead=True))

    def rate_metrics(i: int, qd: np.ndarray) -> dict[str, float]:
        return {"lag_qd_s": lag(xd_ref, qd, i), "rms_error_qd": rms(qd - xd_ref)}

    batched = [i for i in forms if forms[i].order <= MAX_BATCH_ORDER]
    chunk = max(LANES, (_CHUNK_BYTES // (3 * 8 * n)) // LANES * LANES)
    for group in ([i for i in batched if forms[i].order <= 2], [i for i in batched if forms[i].order > 2]):
        for c0 in range(0, len(group), chunk):
            idx = group[c0:c0 + chunk]
            st = batch_stats(x, h0, [forms[i] for i in idx], keep_qd=True)
            assert st.q is not None and st.qd is not None
            for j, i in enumerate(idx):
                g = noise_gains(forms[i])
                out[i] = {"lag_s": lag(x, st.q[j], i),
                          "rms_error": float(st.rms_error[j]), **rate_metrics(i, st.qd[j]),
                          "rms_qd": float(st.rms_qd[j]), "peak_qd": float(st.peak_qd[j]),
                          "rms_qdd": float(st.rms_qdd[j]), "peak_qdd": float(st.peak_qdd[j]),
                          "rms_jerk": float(st.rms_jerk[j]), "rms_d2q": rms_d2q(st.q[j], h0),
                          "noise_gain_q": float(g[0]),
                          "noise_gain_qd": float(g[1]), "noise_gain_qdd": float(g[2])}
    for i, s in enumerate(settings):
        if out[i] is not None:
            continue
        gen = get_filter(s.filter.name)
        res = gen(x, h0, q0=q0, **s.filter.params)
        params = s.filter.params
        g = (noise_gains(forms[i]) if i in forms
             else measured_noise_gains(lambda v, gen=gen, p=params: tuple(gen(v, h0, q0=q0, **p)), x))
        stats = output_stats(x, h0, res)
        out[i] = {"lag_s": lag(x, res.q, i), "rms_error": stats.pop("rms_error"),
                  **rate_metrics(i, np.asarray(res.qd, dtype=np.float64)), **stats,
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
        The log's selected signals, already read; None (what a sweep sends): read them from ``task.log``
        here, a path or a URL (or take them from this process's cache of the logs it sampled last).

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
        sampled, frame, frame_reason = _sampled(task, plant, signals)
        h0 = sampled.grid.h0
        if not task.checked:
            check_settings(task.settings, h0, [parse_grid_spec(t) if plant is None else
                                               parse_run_grid_spec(t, plant.gain_docs) for t in job.grids])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", McsReplayWarning)  # check_settings told of the filters' warnings
            rows = (_closed_loop_rows(task, plant, sampled, frame) if plant is not None
                    else _open_loop_rows(task, sampled))
    notes = [str(w.message) for w in caught if issubclass(w.category, McsReplayWarning)]
    info = {"log": str(task.log), "rate_hz": sampled.rate.rate_hz, "h0_s": h0,
            "rate_reason": sampled.rate.reason,
            "n_ticks": len(sampled.grid), "frame": frame.value if frame is not None else "",
            "frame_reason": frame_reason}
    return rows, info, notes


_SAMPLED_CACHE = 2
"""How many sampled logs a worker keeps (by content, :func:`_sampled`): the pieces of one log that reach it
one after the other read it once."""

_sampled_logs: collections.OrderedDict[Any, tuple[Any, list[str]]] = collections.OrderedDict()


def _cache_key(task: _Task) -> Any:
    """What identifies a log's sampled signals in this process: its content and the job; None: unknown."""
    if task.log_key is not None:
        return (task.log_key, task.job_key)
    from ..io.remote import is_url

    if is_url(task.log) or not task.job_key:
        return None
    try:
        st = os.stat(task.log)
    except OSError:
        return None
    return (str(task.log), st.st_size, st.st_mtime_ns, task.job_key)


def _sampled(task: _Task, plant: Any, signals: Any) -> tuple[SampledLog, Frame | None, str]:
    """:func:`_sample` of the task's log, through this process's cache of its last sampled logs
    (:data:`_SAMPLED_CACHE`).

    A log taken from the cache tells the warnings its reading told again."""
    key = _cache_key(task) if signals is None else None
    if key is not None and key in _sampled_logs:
        _sampled_logs.move_to_end(key)
        value, notes = _sampled_logs[key]
        for note in notes:
            warnings.warn(McsReplayWarning(note), stacklevel=2)
        return value
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", McsReplayWarning)
        value = _sample(task.job, task.log, plant, signals, params=task.plant_params)
    notes = [str(w.message) for w in caught if issubclass(w.category, McsReplayWarning)]
    for w in caught:
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    if key is not None:
        _sampled_logs[key] = (value, notes)
        while len(_sampled_logs) > _SAMPLED_CACHE:
            _sampled_logs.popitem(last=False)
    return value


def _initial(sampled: SampledLog, axis: str) -> float:
    x = sampled.setpoints[axis]
    m = sampled.measured.get(axis)
    return float(m[0]) if m is not None and math.isfinite(m[0]) else float(x[0])


def _sample_interval(sampled: SampledLog, axis: str) -> float:
    """The setpoint's median sample interval, s (0 if it has fewer than two samples)."""
    t = np.asarray(sampled.pairs[axis].setpoint.t_ns, dtype=np.int64)
    return float(np.median(np.diff(t))) / 1e9 if t.size > 1 else 0.0


def _log_columns(job: SweepJob, sampled: SampledLog) -> dict[str, Any]:
    """The log's own columns of its rows: ``h0_s`` (its tick period) and, when a signal had alternatives
    (``A|B``), ``selectors`` (JSON: signal -> the selector read on this log; ``NAME/measured`` for the
    measured states)."""
    cols: dict[str, Any] = {"h0_s": sampled.grid.h0}
    specs = [*job.setpoints, *job.measured]
    if any(sp.alternatives for sp in specs) or job.per_log:
        n_sp = len(job.setpoints)
        pairs = enumerate(zip(sampled.log.signals, sampled.log.specs, strict=True))
        cols["selectors"] = json.dumps({(sig.name if i < n_sp else f"{sig.name}/measured"): used.selector
                                        for i, (sig, used) in pairs}, ensure_ascii=False)
    return cols


def _open_loop_rows(task: _Task, sampled: SampledLog) -> list[dict[str, Any]]:
    from ..filters import get_filter
    from ..metrics import quiet_setpoint, reference_derivative
    from ..pareto import not_meaningful
    from ..ticks import window_columns

    h0 = sampled.grid.h0
    window = window_columns(sampled.grid)
    rows = []
    per_axis = {a: _open_loop_metrics(task.settings, x, _initial(sampled, a), h0,
                                      reference_derivative(x, h0, _sample_interval(sampled, a)))
                for a, x in sampled.setpoints.items()}
    names = [m.name for m in OPEN_LOOP_METRICS]
    quiet = {a: quiet_setpoint(x) for a, x in sampled.setpoints.items()}
    for i, s in enumerate(task.settings):
        excluded = json.dumps(not_meaningful(get_filter(s.filter.name), s.filter.params, h0, names),
                              sort_keys=True, ensure_ascii=False)
        for axis, metrics in per_axis.items():
            rows.append({"log": str(task.log), "setting": s.label, "filter": s.filter.name, "axis": axis,
                         **_param_columns(s, None), "rate_hz": sampled.rate.rate_hz,
                         **_log_columns(for_log(task.job, task.log), sampled),
                         "n_ticks": len(sampled.grid), **window,
                         **metrics[i], "quiet": quiet[axis], "not_meaningful": excluded})
    return rows




def _closed_loop_rows(task: _Task, plant: Any, sampled: SampledLog,
                      frame: Frame | None) -> list[dict[str, Any]]:
    from ..frames import model_fields
    from ..metrics import closed_loop_metrics, detect_steps, quiet_setpoint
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
    duration = float(t_s[-1]) if t_s.size > 1 else math.nan
    scale = {"istae_per_s": 1.5 / duration ** 1.5 if duration > 0 else math.nan}
    scale.update({k: 1.0 / duration if duration > 0 else math.nan for k in _PER_SECOND if k not in scale})
    quiet = {a: quiet_setpoint(x) for a, x in sampled.setpoints.items()}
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
                         **_param_columns(s, run), "rate_hz": sampled.rate.rate_hz,
                         **_log_columns(for_log(task.job, task.log), sampled), "n_ticks": len(grid),
                         **window, "mode": batch.mode.value, **model, "gains": gains,
                         "gains_given": ",".join(run.gains),
                         **{k: m[k] for k in names},
                         **{k: m[base] * scale[k] for k, base in _PER_SECOND.items()},
                         "duration_s": duration, "quiet": quiet[axis],
                         "undefined": json.dumps({**m.undefined, **{
                             k: m.undefined[b] for k, b in _PER_SECOND.items() if b in m.undefined}},
                             sort_keys=True),
                         "not_applicable": ",".join(sorted({*m.not_applicable,
                                                            *(k for k, b in _PER_SECOND.items()
                                                              if b in m.not_applicable)}))})
    return rows


# --------------------------------------------------------------------------------------------------
# Aggregates and ranking
# --------------------------------------------------------------------------------------------------

_STATS = ("mean", "median", "p90", "worst")
"""The summaries over the logs of every metric, per setting and axis (``<metric>_<stat>``)."""


def _summaries(values: np.ndarray, skip: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Per row, the mean, median, 90th percentile and worst of one metric over the logs (the columns).

    NaN-safe: a NaN -- a run's (a step that did not settle) or left out (``skip``: a NaN
    not applicable on that log, or a log that does not count) -- is left out and never
    makes a summary infinite; the run's NaNs are counted in ``n_undefined``. A row with no
    value left gives NaN (module docstring). ``values`` and ``skip``: shape (rows, logs).
    """
    v = np.asarray(values, dtype=np.float64)
    left_out = np.zeros(v.shape, dtype=bool) if skip is None else np.asarray(skip, dtype=bool)
    undefined = np.isnan(v) & ~left_out
    v = np.where(left_out, np.nan, v)
    none = np.all(np.isnan(v), axis=1)
    v[none] = 0.0  # filled below with NaN; keeps the nan-reductions quiet
    with np.errstate(invalid="ignore"):  # inf - inf in a median of infinities (a diverged run's inf)
        ranked = np.sort(v, axis=1)  # NaN last
        out = {"mean": np.nanmean(v, axis=1), "median": _quantile(ranked, 0.5),
               "p90": _quantile(ranked, 0.9), "worst": np.nanmax(v, axis=1)}
    for x in out.values():
        x[none] = np.nan
    out["n_undefined"] = undefined.sum(axis=1)
    return out


def _quantile(ranked: np.ndarray, q: float) -> np.ndarray:
    """Per row of ``ranked`` (each sorted, NaN last), the ``q`` quantile of its non-NaN values, linearly
    interpolated between order statistics as ``numpy.nanquantile`` does (vectorised: that one loops rows)."""
    n = np.sum(~np.isnan(ranked), axis=1)
    pos = q * np.maximum(n - 1, 0)
    lo = np.floor(pos).astype(np.int64)
    hi = np.minimum(lo + 1, np.maximum(n - 1, 0))
    rows = np.arange(ranked.shape[0])
    a, b = ranked[rows, lo], ranked[rows, hi]
    frac = pos - lo
    with np.errstate(invalid="ignore"):
        return np.where((frac > 0) & (a != b), a + (b - a) * frac, a)


def _not_applicable(row: dict[str, Any]) -> set[str]:
    text = row.get("not_applicable") or ""
    return set(text.split(",")) if isinstance(text, str) and text else set()


def _reasons(row: dict[str, Any]) -> dict[str, str]:
    text = row.get("undefined") or "{}"
    return json.loads(text) if isinstance(text, str) else dict(text)


def _quiet(row: dict[str, Any]) -> str:
    q = row.get("quiet") or ""
    return q if isinstance(q, str) else ""


def aggregate_rows(rows: Sequence[dict[str, Any]], metrics: Sequence[Metric],
                   baseline: str | None = None) -> list[dict[str, Any]]:
    """Per setting and axis, the mean, median, p90 and worst of every metric over the logs.

    Parameters
    ----------
    rows : sequence of dict
        Per-log rows with ``log``, ``setting``, ``axis`` and the metrics' keys (:attr:`SweepReport.rows`);
        a row whose ``quiet`` is set (its setpoint is constant or quiet) is left out.
    metrics : sequence of Metric
        The metrics to aggregate.
    baseline : str, optional
        The label of the baseline setting: each log's value of every setting is also
        divided by the baseline's on the same log and axis (``<name>_vs_baseline``).

    Returns
    -------
    list of dict
        One per setting × axis in the order the rows first name them: the row's
        identifying columns (everything but ``log``, the metrics and the per-log
        ``n_ticks`` and ``rate_hz``), ``n_logs`` (the logs counted), ``n_quiet`` (the logs
        left out: quiet setpoint), and per metric ``<name>_mean``, ``_median``, ``_p90``,
        ``_worst`` (worst = largest) over the logs where it is defined, ``_n_undefined``
        (the logs where it is the run's NaN: counted, left out of the summaries), and with a
        baseline ``_vs_baseline`` (the median over the logs of value / baseline's value; NaN
        where the baseline's is not positive and finite).
    """
    names = {m.name for m in metrics}
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["setting"], r["axis"]), []).append(r)
    base: dict[tuple[str, str], dict[str, Any]] = {}
    if baseline is not None:
        base = {(r["log"], r["axis"]): r for r in rows if r["setting"] == baseline}
    out = []
    members = list(groups.values())
    for mine in members:
        first = mine[0]
        agg = {k: v for k, v in first.items() if k not in names
               and k not in ("log", "n_ticks", "rate_hz", "h0_s", "selectors", "undefined", "not_applicable",
                             "not_meaningful", "pareto", "quiet", "duration_s")
               and k not in _WINDOW_COLUMNS}
        n_quiet = sum(1 for r in mine if _quiet(r))
        agg["n_logs"] = len(mine) - n_quiet
        agg["n_quiet"] = n_quiet
        out.append(agg)
    # the groups of one size at once: a (groups, logs) array per metric, reduced along the logs
    by_size: dict[int, list[int]] = {}
    for g, mine in enumerate(members):
        by_size.setdefault(len(mine), []).append(g)
    for idx in by_size.values():
        na = [[_not_applicable(r) for r in members[g]] for g in idx]
        quiet = np.array([[bool(_quiet(r)) for r in members[g]] for g in idx], dtype=bool)
        for m in metrics:
            v = np.array([[r[m.name] for r in members[g]] for g in idx], dtype=np.float64)
            skip = np.array([[m.name in s for s in row] for row in na], dtype=bool) | quiet
            summary = _summaries(v, skip)
            ratio = None
            if baseline is not None:
                b = np.array([[base.get((r["log"], r["axis"]), {}).get(m.name, math.nan) for r in members[g]]
                              for g in idx], dtype=np.float64)
                with np.errstate(invalid="ignore", divide="ignore"):
                    rel = np.where(np.isfinite(b) & (b > 0), v / np.where(b > 0, b, 1.0), np.nan)
                rel = np.where(skip, np.nan, rel)
                empty = np.all(np.isnan(rel), axis=1)
                rel[empty] = 0.0
                ratio = np.nanmedian(rel, axis=1)
                ratio[empty] = np.nan
            for j, g in enumerate(idx):
                for k in _STATS:
                    out[g][f"{m.name}_{k}"] = float(summary[k][j])
                out[g][f"{m.name}_n_undefined"] = int(summary["n_undefined"][j])
                if ratio is not None:
                    out[g][f"{m.name}_vs_baseline"] = float(ratio[j])
    for agg, mine in zip(out, members, strict=True):
        why: dict[str, str] = {}
        counted = [r for r in mine if not _quiet(r)]
        for m in metrics:
            if math.isnan(agg[f"{m.name}_mean"]):
                if not counted:
                    why[m.name] = f"the setpoint is quiet on every log: {_quiet(mine[0])}"
                    continue
                reason = next((_reasons(r).get(m.name) for r in counted if _reasons(r).get(m.name)), None)
                if reason:
                    why[m.name] = reason if len(counted) == 1 else f"on every log; e.g. {reason}"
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


def _rank_key(a: dict[str, Any], name: str) -> tuple[float, float, float]:
    """Fewest logs where the metric is undefined (the run's NaN) first, then the mean, then the worst."""
    def key(v: float) -> float:
        return math.inf if v != v else v

    return (float(a.get(f"{name}_n_undefined", 0)), key(a[f"{name}_mean"]), key(a[f"{name}_worst"]))


def _gains_cell(a: dict[str, Any]) -> str:
    return a.get("gains_text", "")


def _rank(aggregates: Sequence[dict[str, Any]], name: str) -> list[dict[str, Any]]:
    out = []
    for axis in dict.fromkeys(a["axis"] for a in aggregates):
        mine = sorted((a for a in aggregates if a["axis"] == axis and name not in _excluded(a)),
                      key=lambda a: _rank_key(a, name))
        for i, a in enumerate(mine):
            out.append({"rank": i + 1, "axis": axis, "setting": a["setting"], "mean": a[f"{name}_mean"],
                        "median": a[f"{name}_median"], "p90": a[f"{name}_p90"], "worst": a[f"{name}_worst"],
                        "n_undefined": a.get(f"{name}_n_undefined", 0),
                        "vs_baseline": a.get(f"{name}_vs_baseline", math.nan), "gains": _gains_cell(a),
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
                        "p90": top[f"{m.name}_p90"] if top is not None else nan,
                        "worst": top[f"{m.name}_worst"] if top is not None else nan,
                        "n_undefined": top.get(f"{m.name}_n_undefined", 0) if top is not None else 0,
                        "vs_baseline": top.get(f"{m.name}_vs_baseline", nan) if top is not None else nan,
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
        :data:`mcs_replay.metrics.METRICS` and :data:`PER_SECOND_METRICS` for a closed loop,
        :data:`OPEN_LOOP_METRICS` otherwise.
    """
    return (*METRICS, *PER_SECOND_METRICS) if closed_loop else OPEN_LOOP_METRICS


# --------------------------------------------------------------------------------------------------
# The job
# --------------------------------------------------------------------------------------------------

DEFAULT_BASELINE = "fd"
"""The baseline setting when ``--baseline`` is not given: the paper's conventional filter.

Open loop ``fd`` with its defaults, τ1 = 0.02 s and τ2 = 0.99 s (the paper's Table II,
the conventional controller's inner loop); closed loop ``fd`` with the plant's paper
parameters and conventional gains (the paper's ``conventional`` run)."""


def _same_setting(a: Setting, b: Setting) -> bool:
    return (a.filter.name, a.filter.params, a.gains, a.outer.params if a.outer else None) == \
        (b.filter.name, b.filter.params, b.gains, b.outer.params if b.outer else None)


def _with_baseline(job: SweepJob, grids: list[GridSpec], settings: tuple[Setting, ...],
                   plant: Any) -> tuple[SweepJob, list[GridSpec], tuple[Setting, ...], str | None]:
    """The job, grids and settings with the baseline setting (appended unless a grid has it), its label."""
    text = (job.baseline if job.baseline is not None else DEFAULT_BASELINE).strip()
    if text.lower() in ("", "none"):
        return job, grids, settings, None
    try:
        grid = parse_grid_spec(text) if plant is None else parse_run_grid_spec(text, plant.gain_docs)
    except SpecError as e:
        raise e.at(where="--baseline") from None
    if grid.size != 1:
        raise SpecError(f"{text!r} is {grid.size} settings; the baseline is one setting", where="--baseline")
    candidate = grid.settings(len(grids))[0]
    same = next((s for s in settings if _same_setting(s, candidate)), None)
    if same is not None:
        return job, grids, settings, same.label
    label, n = f"baseline {candidate.label}", 1
    while label in {s.label for s in settings}:
        n += 1
        label = f"baseline {candidate.label}_{n}"
    candidate = replace(candidate, label=label, filter=replace(candidate.filter, label=label))
    return replace(job, grids=[*job.grids, text]), [*grids, grid], (*settings, candidate), label


def content_hash(path: Path | str) -> str | None:
    """A log's content key, the one the results dataset is keyed by (:func:`mcs_replay.io.remote.log_key`:
    SHA-256 of a file's bytes, or of a folder's file names and bytes; a URL by its server's validators).

    Parameters
    ----------
    path : Path or str
        A log file, folder or URL.

    Returns
    -------
    str or None
        The hex digest; None if the log cannot be read here (its reader then says what is wrong).
    """
    from ..io.remote import as_location, log_key

    try:
        return log_key(as_location(path))
    except (McsReplayError, OSError):
        return None


def _duplicates(logs: Sequence[Path], keys: Sequence[str | None]) -> list[tuple[str, str]]:
    """The logs whose content an earlier one has (``keys``: :func:`content_hash` of each): (the later path,
    the first with that content).

    Each is warned of: it counts once per time it is given, so it weighs twice in every
    aggregate (give it once)."""
    seen: dict[str, Path] = {}
    found: list[tuple[str, str]] = []
    for p, digest in zip(logs, keys, strict=True):
        if digest is None:
            continue
        if digest in seen:
            found.append((str(p), str(seen[digest])))
            warnings.warn(McsReplayWarning(f"{p}: the same content as {seen[digest]} (a log given twice): it "
                                           "weighs twice in every aggregate; give it once"), stacklevel=3)
        else:
            seen[digest] = Path(p)
    return found


def _check_outputs(job: SweepJob) -> None:
    from ..io.atomic import check_not_input
    from ..io.plot_writer import PLOT_SUFFIXES, plot_kind
    from ..io.rerun_writer import recording_file

    outs = [p for p in (job.table, job.summary, recording_file(job.rrd), job.plot) if p is not None]
    for out in outs:
        check_not_input(out, job.logs)
    for p in (job.table, job.summary):
        if p is not None and p.suffix.lower() not in (".csv", ".parquet"):
            raise OutputError("a table must end in .csv or .parquet", source=str(p))
    if recording_file(job.rrd) is not None and job.rrd.suffix.lower() != ".rrd":  # type: ignore[union-attr]
        raise OutputError("the Rerun recording must end in .rrd", source=str(job.rrd))
    if job.plot is not None:
        if job.plot.suffix.lower() not in PLOT_SUFFIXES:
            plot_kind(job.plot)  # the one-line error naming the suffixes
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
           executor: Any, todo: Sequence[Sequence[int]], log_keys: Sequence[str | None],
           job_key: str) -> tuple[list[tuple[_Task]], list[list[int]]]:
    """The pieces of work and the settings (indices) each computes: per log its settings in ``todo``, one
    piece locally, split across the workers on a cluster. A piece holds the log's path or URL and the job
    without its list of logs: the workers read the logs."""
    from ..io.remote import as_location
    from .executor import DaskExecutor

    lean = replace(job, logs=[])
    pieces = 1
    if isinstance(executor, DaskExecutor):
        busy = sum(1 for t in todo if t) or 1
        pieces = max(1, min(math.ceil(2 * executor.workers / busy), len(settings) // _MIN_CHUNK))
    tasks: list[tuple[_Task]] = []
    covers: list[list[int]] = []
    for i, p in enumerate(job.logs):
        wanted = list(todo[i])
        if not wanted:
            continue
        bounds = np.linspace(0, len(wanted), min(pieces, len(wanted)) + 1).round().astype(int)
        for a, b in itertools.pairwise(bounds):
            if b > a:
                part = wanted[a:b]
                tasks.append((_Task(i, as_location(p), lean, tuple(settings[k] for k in part), gains, params,
                                    checked, log_keys[i], job_key),))
                covers.append(part)
    return tasks, covers


def _evaluate(tasks: Sequence[tuple[_Task]], covers: Sequence[Sequence[int]], executor: Any, n_logs: int,
              on_done: Callable[[int], None], failed: dict[int, McsReplayError], keep_going: bool,
              store: Any = None, stored: Sequence[dict[int, Any]] = ()) -> list[Any]:
    """Every log's result, its rows in setting order (computed, or ``stored[log]``: setting index ->
    :class:`~mcs_replay.jobs.results_store.StoredSetting`), notes in setting order; None for a log in
    ``failed`` (``keep_going``: its pieces' errors are put there). Each piece's result is written to
    ``store`` as it arrives (the ``stored`` stage of :mod:`mcs_replay._hooks` follows each)."""
    from .._hooks import at_stage
    from .executor import PieceFailed

    def arrived(k: int, result: Any) -> None:
        t = tasks[k][0]
        if store is None or isinstance(result, PieceFailed) or t.log_key is None:
            return
        rows, info, notes = result
        store.put(t.log_key, str(t.log), [store.setting_key(s) for s in t.settings], rows, info, notes)
        at_stage("stored")

    results = executor.map(sweep_log, tasks, lambda k: on_done(len(tasks[k][0].settings)),
                           keep_going=keep_going, on_result=arrived if store is not None else None)
    failed.update({t.index: r.error.at(source=str(t.log)) for (t,), r in zip(tasks, results, strict=True)
                   if isinstance(r, PieceFailed) and t.index not in failed})
    per_log: list[dict[int, tuple[list[dict[str, Any]], dict[str, Any], list[str]]]] = [
        {k: (v.rows, v.info, v.notes) for k, v in (stored[i] if stored else {}).items()}
        for i in range(n_logs)]
    for (t,), part, result in zip(tasks, covers, results, strict=True):
        if t.index in failed:
            continue
        rows, info, notes = result
        per, rest = divmod(len(rows), len(part))
        assert not rest, "a piece's rows split evenly over its settings"
        for j, k in enumerate(part):
            per_log[t.index][k] = (rows[j * per:(j + 1) * per], info, notes)
    merged: list[Any] = [None] * n_logs
    for i, pieces in enumerate(per_log):
        if i in failed or not pieces:
            continue
        rows, notes = [], []
        for k in sorted(pieces):
            r, _, n = pieces[k]
            rows.extend(r)
            notes.extend(x for x in n if x not in notes)
        merged[i] = (rows, pieces[min(pieces)][1], notes)
    return merged


def _per_tick(settings: Sequence[Setting], plant: Any, rates: Sequence[float]) -> dict[str, str]:
    """The settings that are a different filter on the logs' different rates (label -> why)."""
    if len(set(rates)) < 2:
        return {}
    specs = [(s.label, s.filter) for s in settings] if plant is None else \
        [(s.label, r.filter) for s, r in zip(settings, _runs(plant, settings, {}), strict=True)]
    return per_tick_settings(specs, rates)


def _tell_rates(progress: Progress, logs: Sequence[dict[str, Any]], not_aggregated: dict[str, str]) -> None:
    """Say each log's tick rate when they differ, and which settings are not aggregated for it."""
    if len({i["rate_hz"] for i in logs}) < 2:
        return
    listed = ", ".join(f"{Path(i['log']).name} {i['rate_hz']:g} Hz (h0 = {i['h0_s'] * 1e3:.4g} ms)"
                       for i in logs[:8]) + (f" and {len(logs) - 8} more" if len(logs) > 8 else "")
    progress.info(f"the logs' tick rates differ: {listed}; a setting given in seconds is the same filter on "
                  "each, its metrics still depend on the rate (give --rate to compare at one rate)")
    if not_aggregated:
        labels = list(not_aggregated)
        shown = ", ".join(labels[:4]) + (f" and {len(labels) - 4} more" if len(labels) > 4 else "")
        warnings.warn(McsReplayWarning(  # a warning: -q leaves it on the terminal
            f"not aggregated over the logs ({len(labels)} setting{'s' if len(labels) > 1 else ''}, their "
            f"rows are in the table): {shown}: {not_aggregated[labels[0]]}"), stacklevel=3)


def _fingerprint(job: SweepJob, gains: dict[str, float], params: Any) -> str:
    """Everything of the job but its logs that changes a setting's numbers, as text (the results keys).

    The job's fields that only say where the work runs or what is written are left out, and its grids (each
    setting is keyed by itself, :meth:`~.results_store.ResultsStore.setting_key`); every other one
    is in (a field added later is in by default), with the plant parameters' file by its content and this
    version of mcs-replay."""
    import hashlib

    from .. import __version__

    lean = replace(job, logs=[], grids=[], jobs=1, cluster=None, keep_going=False, table=None, summary=None,
                   rrd=None, plot=None, overlays=0, overlay_logs=0, metric=None, pareto=None, resume=None)
    text = f"mcs-replay {__version__}\0{lean!r}\0{gains!r}\0{params!r}"
    if job.plant_params is not None:
        try:
            text += "\0" + hashlib.sha256(Path(job.plant_params).read_bytes()).hexdigest()
        except OSError:
            pass
    return hashlib.sha256(text.encode()).hexdigest()


def _results_folder(job: SweepJob) -> tuple[Path | None, bool]:
    """The results dataset's folder and whether it is the user's (``resume``: kept) or the run's own."""
    if job.resume is not None:
        return Path(job.resume), True
    first = next((p for p in (job.table, job.summary, job.rrd, job.plot) if p is not None), None)
    if first is None:
        return None, False
    return Path(first).with_name(Path(first).name + ".results"), False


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
    n_grid = len(settings)
    job, grids, settings, baseline = _with_baseline(job, grids, settings, plant)
    log_keys = [content_hash(p) for p in job.logs]  # once: for the duplicates and the results dataset
    duplicates = _duplicates(job.logs, log_keys)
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

    folder, kept = _results_folder(job)
    store, stored, todo = None, [{} for _ in job.logs], [range(len(settings)) for _ in job.logs]
    job_key = _fingerprint(job, gains, params)
    if folder is not None:
        from ..io.remote import as_location
        from .results_store import ResultsStore

        store = ResultsStore(folder, job_key)
        setting_keys = [store.setting_key(s) for s in settings]
        found = store.load({k for k in log_keys if k is not None}, set(setting_keys)) if kept else {}
        stored = [{k: v.at(str(as_location(p))) for k, sk in enumerate(setting_keys)
                   if (v := found.get((log_keys[i], sk))) is not None} for i, p in enumerate(job.logs)]
        todo = [[k for k in range(len(settings)) if k not in stored[i]] for i in range(len(job.logs))]
        if kept:
            have = sum(len(d) for d in stored)
            progress.info(f"resuming from {folder}: {have} of {len(settings) * len(job.logs)} log × setting "
                          f"results there, {len(settings) * len(job.logs) - have} to compute")
    n_todo = sum(len(t) for t in todo)
    with make_executor(workers if n_todo else 1, job.cluster if n_todo else None) as executor:
        added = f" + {baseline}" if len(settings) > n_grid else ""
        progress.info(f"{n_grid} setting{'s' if n_grid > 1 else ''}{added} × {len(job.logs)} "
                      f"log{'s' if len(job.logs) > 1 else ''}"
                      + (f", {plant.name} closed loop" if plant is not None else ", open loop")
                      + (f", {executor.description}" if executor.workers > 1 or (job.cluster and n_todo)
                         else ""))
        failed: dict[int, McsReplayError] = {}
        tasks, covers = _tasks(job, settings, gains, params, checked, executor, todo, log_keys, job_key)
        progress.stage("evaluating")
        start = getattr(progress, "start", None)
        advance = getattr(progress, "advance", None)
        if start is not None:
            start(n_todo)
        try:
            results = _evaluate(tasks, covers, executor, len(job.logs),
                                lambda n: advance(n) if advance is not None else None, failed, job.keep_going,
                                store, stored)
        except BaseException:
            _say_kept(store, folder)
            raise
        finally:
            _sampled_logs.clear()  # this process's cache (inline: the client's)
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
    not_aggregated = _per_tick(settings, plant, [i["rate_hz"] for i in logs])
    _tell_rates(progress, logs, not_aggregated)
    aggregates = aggregate_rows([r for r in rows if r["setting"] not in not_aggregated], metrics, baseline)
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
    try:
        for path, data in ((job.table, rows), (job.summary, aggregates)):
            if path is not None:
                _write_table(path, data, metrics)
                written.append(path)
                progress.info(f"wrote {path}")
        quiet = list({(r["log"], r["axis"]): {"log": r["log"], "axis": r["axis"], "why": r["quiet"]}
                      for r in rows if _quiet(r)}.values())
        report = SweepReport(settings, metrics, closed, rows, aggregates, best, ranked_by, ranking, excluded,
                             pareto_metrics, front, front_notes, logs, written, skipped, baseline=baseline,
                             quiet=quiet, duplicates=duplicates,
                             not_aggregated=not_aggregated)
        if job.rrd is not None or job.live is not None:
            from ..io.rerun_writer import recording_file

            progress.stage(f"writing {job.rrd or 'to the viewer'}")
            _write_rrd(job, report, grids, plant, params, gains)
            if recording_file(job.rrd) is not None:
                written.append(job.rrd)  # type: ignore[arg-type]
                progress.info(f"wrote {job.rrd}")
        if job.plot is not None:
            _write_plot(job.plot, report)
            written.append(job.plot)
            progress.info(f"wrote {job.plot}")
    except BaseException:
        _say_kept(store, folder)  # the work is done: a rerun with --resume only writes
        raise
    if store is not None and not kept:
        store.remove()  # the run's own: every output is written (the user's --resume folder is kept)
    return report


def _say_kept(store: Any, folder: Any) -> None:
    """Warn that a failed run's finished pieces are kept, and how to use them."""
    if store is not None and store.written:
        warnings.warn(McsReplayWarning(
            f"{store.written} finished piece{'s' if store.written != 1 else ''} of this run kept in "
            f"{folder}: rerun with --resume {folder} to compute only the rest"), stacklevel=3)


_ID_COLUMNS = ("log", "setting", "filter", "axis")
_WINDOW_COLUMNS = ("window_start_s", "window_end_s", "window_start_log_time_ns", "window_end_log_time_ns")
_META_COLUMNS = (*_WINDOW_COLUMNS, "rate_hz", "h0_s", "selectors", "n_ticks", "n_logs", "n_quiet",
                 "duration_s", "quiet", "mode", "setpoint_mode", "kinematics", "frame", "gains",
                 "gains_given", "undefined", "not_applicable", "not_meaningful", "pareto")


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
    from ..io.pareto_plot import FrontPlot, write_front_plot

    panels = [FrontPlot(d["title"], d["x_label"], d["y_label"], d["x"], d["y"], d["on_front"], d["labels"])
              for d in _front_data(report)]
    loop = "closed" if report.closed_loop else "open"
    write_front_plot(path, panels, title=f"Pareto front of {len(report.settings)} settings ({loop} loop): "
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
    from ..io.rerun_writer import (
        MEASURED_COLOR,
        SETPOINT_COLOR,
        TIMELINE,
        Panel,
        PanelGroup,
        Scatter,
        Series,
        entity_path,
        is_relative_clock,
        recording_target,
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
            over = (f"; metrics over the {n_logs} logs: the mean (thick) and the spread, median, p90 and "
                    "worst (thin)" if n_logs > 1 else "")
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
                        # (a setting not aggregated over logs of different rates is a gap too)
                        name = " ".join(t for t in (glabel, axis if len(axes) > 1 else "") if t) or m.name
                        path = f"{root}/{entity_path(m.name, glabel or 'all', axis)}"
                        # the mean, and over several logs their spread: median, p90 and worst, thinner
                        for stat, width in (("mean", 2.0), *((("median", 1.0), ("p90", 1.0), ("worst", 0.5))
                                                             if n_logs > 1 else ())):
                            vals = np.array([math.nan if (a := agg.get((s.label, axis))) is None
                                             or m.name in _excluded(a) else a[f"{m.name}_{stat}"]
                                             for s in members])
                            p_stat = path if stat == "mean" else f"{path}/{stat}"
                            series.append(Series(p_stat, name if stat == "mean" else f"{name} {stat}", idx,
                                                 vals.astype(np.float64), color, width, timeline=timeline))
                            paths.append(p_stat)
                unit = f" [{m.unit}]" if m.unit and m.unit != "-" else ""
                # one legend (the first metric's): the colors mean the same in every panel
                panels.append(view(f"{m.name}{unit}", paths, legend=mi == 0 and len(paths) > 1))
            tabs.append(PanelGroup(f"metrics vs {ax.key} ({grid_names[g]})", tuple(panels), columns=4))

    # responses of the best few settings and the paper's default on the log's timeline
    chosen = [by_label[label] for label in _overlay_settings(report, job.overlays)]
    note = (f"Responses of the best {len(chosen)} settings by {report.ranked_by} and of the paper's default "
            f"MCS setting, on the log_time timeline: pick log_time in the time panel's timeline menu "
            f"(the metric tabs use the parameter timelines).")
    relative = []  # per log overlaid: on a relative clock (a CSV from 0 s); all of them: a duration timeline
    shown_logs = job.logs[:job.overlay_logs]
    names = _log_names([Path(p) for p in shown_logs])
    for log, lname in zip(shown_logs, names, strict=True):
        sampled, resp = _responses(job, Path(log), plant, params, gains, chosen)
        t = sampled.grid.t_ns
        relative.append(is_relative_clock(sampled.grid.origin_ns))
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

    with recording_target(job.rrd) as target:  # a file of the output set, stdout, or a viewer only
        write_recording(target, series, tabs, app_id="mcs-replay-sweep",
                        recording_name=f"sweep of {len(report.settings)} settings over {n_logs} logs",
                        texts={_NOTE_PATH: note, _FRONT_NOTE_PATH: _front_text(report)},
                        timeline=first_timeline or TIMELINE, scatters=scatters,
                        duration=bool(relative) and all(relative), live=job.live)


def _log_names(logs: Sequence[Path]) -> list[str]:
    """A short name per log, unique among them: the file name, with as many parent folders as it takes.

    Two logs named ``flight.ulg`` in folders ``a`` and ``b`` become ``a/flight.ulg`` and ``b/flight.ulg``
    (their recording entities and tabs are their own); the same path given twice gets ``#2``."""
    parts = [Path(os.path.abspath(p)).parts for p in logs]
    depth = [1] * len(logs)
    while True:
        names = ["/".join(pp[-d:]) for pp, d in zip(parts, depth, strict=True)]
        paths: dict[str, set[tuple[str, ...]]] = {}
        for n, pp in zip(names, parts, strict=True):
            paths.setdefault(n, set()).add(pp)
        # a name two different paths share: both grow by a folder (one path given twice does not)
        grow = [i for i, n in enumerate(names) if len(paths[n]) > 1 and depth[i] < len(parts[i])]
        if not grow:
            break
        for i in grow:
            depth[i] += 1
    out: list[str] = []
    for n in names:
        k, name = 1, n
        while name in out:
            k += 1
            name = f"{n}#{k}"
        out.append(name)
    return out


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
