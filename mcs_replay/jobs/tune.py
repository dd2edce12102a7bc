"""The ``tune`` job: a particle swarm over gains and generator parameters, minimizing a closed-loop metric.

Application layer (like :mod:`mcs_replay.jobs.replay`): reads the logs, samples
their setpoints causally on the plant's tick grid, and lets pymoo's particle
swarm (:class:`pymoo.algorithms.soo.nonconvex.pso.PSO`, ask/tell) propose
settings of one ``--run``. Every population is simulated as **one batch per
log** (one :meth:`PlantDef.simulate` call: the runs of a batch differ in their
gains and their generator's parameters) and scored with
:func:`mcs_replay.metrics.closed_loop_metrics`.

**On a cluster** (``cluster``, :mod:`mcs_replay.jobs.executor`): the logs' sampled
setpoints are sent to every worker once, and each population is split into one
batch per worker (each batch still one simulation per log). A run's result does
not depend on the other runs of its batch, so the swarm sees the same values
and finds the same setting as in this process.

**Objective**: the metric summed over the logs and, within a log, over the
setpoint axes (one log with one axis: the metric itself). Lower is better.

**Penalty**: a run that diverged (a non-finite state or one past the model's
bounds) or whose metric is not finite scores, for that log and axis,
``PENALTY * scale * (2 - f)`` instead, where ``f`` is the fraction of the ticks
it ran before diverging (1 if it did not diverge) and ``scale`` is the starting
setting's value for that log and axis (1 where that is not a positive finite
number). A setting the generator or the controller rejects (e.g. MCS with
ratio >= 1) scores ``2 * PENALTY * scale``. So every diverged setting ranks
behind every one that stayed bounded, and one that lasted longer ranks ahead.

**Start**: the run as ``replay --run`` would take it (a spec without
parameters takes the paper's setting for the plant, missing gains the paper's
gains for that generator). It is evaluated with the first population (one
evaluation beyond the budget); its clipped copy is a particle of the first
swarm, so the best setting found is never worse than the start's.

**Evaluated values are the printed values**: every candidate is rounded to six
significant digits (integer parameters to whole numbers) and turned into a
``--run`` spec string that is parsed back before it is simulated, so the spec
printed for the best setting replays to exactly the metric reported.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..exceptions import InputError, McsReplayError, McsReplayWarning, SpecError
from ..frames import Frame, resolve_frame, to_model
from ..metrics import DEFAULT_DETECTION, StepDetection, Steps
from ..signals import SignalSpec
from ..sim import CompareMode, Noise, Run
from .progress import NullProgress, Progress
from .sampling import Sampling, sample_log

__all__ = [
    "DEFAULT_BOUNDS",
    "PENALTY",
    "TUNE_METRICS",
    "TuneJob",
    "TuneProblem",
    "TuneReport",
    "default_bounds",
    "format_run_spec",
    "parse_bounds",
    "parse_param_names",
    "run_tune_job",
    "simulate_specs",
]

PENALTY = 1000.0
"""The penalty factor of a diverged run (module docstring)."""

SIGNIFICANT_DIGITS = 6
"""Candidates are rounded to this many significant digits before they are evaluated and printed."""

TUNE_METRICS: tuple[str, ...] = ("istae", "iae", "mse", "cumulative_error", "overshoot_pct", "rise_time_s",
                                 "settling_time_s", "effort_rms", "effort_tv", "saturation_s")
"""The metrics ``--metric`` takes (keys of :func:`mcs_replay.metrics.closed_loop_metrics`)."""

_STEP_METRICS = frozenset({"overshoot_pct", "rise_time_s", "settling_time_s"})

DEFAULT_BOUNDS: dict[str, tuple[float, float]] = {
    "kp": (1.0, 100.0),
    "ki": (0.0, 20.0),
    "kd": (0.0, 50.0),
    "kp_*": (1.0, 150.0),
    "kd_*": (0.0, 50.0),
    "tilt_max": (0.1, 1.5),
    "ratio": (0.005, 0.5),
    "h": (0.01, 1.0),
    "tau": (0.0, 0.1),
    "tau2": (0.0, 2.0),
    "wn": (1.0, 200.0),
    "zeta": (0.3, 2.0),
}
"""Bounds of a parameter ``--bounds`` leaves out, by name (``kp_*``: every name starting ``kp_``).

Helicopter gains kp 1..100, ki 0..20, kd 0..50 (the paper's 28/2.5/15 and
45/4.5/20 inside); quadrotor ``kp_*`` 1..150 and ``kd_*`` 0..50 1/s² and 1/s
(Table II's inside), ``tilt_max`` 0.1..1.5 rad; MCS ratio h0/h 0.005..0.5
(h 0.01..1 s); fd τ1 0..0.1 s, τ2 0..2 s; cf2 ωn 1..200 rad/s, ζ 0.3..2. Any
other parameter: a fifth to five times its starting value (an error when that
is 0: give ``--bounds``).
"""


# --------------------------------------------------------------------------------------------------
# Parsing
# --------------------------------------------------------------------------------------------------

def parse_param_names(text: str) -> list[str]:
    """Parse ``--params kp,kd,ratio``: distinct names, in order.

    Parameters
    ----------
    text : str
        Comma-separated names.

    Returns
    -------
    list of str
        The names.

    Raises
    ------
    SpecError
        If the list is empty or a name repeats.
    """
    names = [p.strip() for p in text.split(",") if p.strip()]
    if not names:
        raise SpecError("no parameter to tune (e.g. --params kp,kd,ratio)", where="--params")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise SpecError(f"parameter {dup[0]!r} given twice", where="--params")
    return names


def parse_bounds(text: str | None) -> dict[str, tuple[float, float]]:
    """Parse ``--bounds kp=1:100,kd=0:50,ratio=0.005:0.5`` without evaluating anything.

    Parameters
    ----------
    text : str or None
        The argument; None or empty gives no bounds.

    Returns
    -------
    dict
        Name -> (low, high).

    Raises
    ------
    SpecError
        On an item that is not ``NAME=LO:HI``, a value that is not a finite
        number, a repeated name, or inverted bounds (lo > hi).
    """
    out: dict[str, tuple[float, float]] = {}
    for item in (text or "").split(","):
        item = item.strip()
        if not item:
            continue
        name, eq, rng = (p.strip() for p in item.partition("="))
        lo_text, colon, hi_text = (p.strip() for p in rng.partition(":"))
        if not eq or not name or not colon:
            raise SpecError(f"{item!r} is not NAME=LO:HI", where="--bounds")
        if name in out:
            raise SpecError(f"{name!r} given twice", where="--bounds")
        try:
            lo, hi = float(lo_text), float(hi_text)
        except ValueError:
            raise SpecError(f"{item!r}: bounds must be numbers", where="--bounds") from None
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise SpecError(f"{item!r}: bounds must be finite", where="--bounds")
        if lo > hi:
            raise SpecError(f"{name}: inverted bounds {lo:g} > {hi:g} (write LO:HI)", where="--bounds")
        out[name] = (lo, hi)
    return out


def default_bounds(name: str, start: float) -> tuple[float, float]:
    """The bounds of a parameter ``--bounds`` does not give (:data:`DEFAULT_BOUNDS`).

    Parameters
    ----------
    name : str
        The gain or generator parameter.
    start : float
        Its starting value.

    Returns
    -------
    tuple of float
        (low, high).

    Raises
    ------
    SpecError
        If the name has no default and the start is not positive.
    """
    if name in DEFAULT_BOUNDS:
        return DEFAULT_BOUNDS[name]
    for pattern, b in DEFAULT_BOUNDS.items():
        if pattern.endswith("*") and name.startswith(pattern[:-1]):
            return b
    if math.isfinite(start) and start > 0:
        return (start / 5.0, start * 5.0)
    raise SpecError(f"{name} has no default bounds and starts at {start:g}; give --bounds {name}=LO:HI",
                    where="--bounds")


def _num(v: Any) -> str:
    if isinstance(v, bool):
        return str(int(v))
    if isinstance(v, int | np.integer):
        return str(int(v))
    if isinstance(v, float | np.floating):
        f = float(v)
        return str(int(f)) if f.is_integer() and abs(f) < 1e15 else repr(f)
    return str(v)


def format_run_spec(name: str, filter_params: dict[str, Any], gains: dict[str, float],
                    outer_params: dict[str, Any] | None = None, label: str | None = None) -> str:
    """A ``--run`` spec string: ``NAME:param=value,...,gain=value,...[,outer_param=...][,label=...]``.

    Parameters
    ----------
    name : str
        The generator's name.
    filter_params : dict
        Its parameters.
    gains : dict
        The controller gains.
    outer_params : dict, optional
        The outer loop generator's parameters (written ``outer_<name>=``).
    label : str, optional
        The run's label.

    Returns
    -------
    str
        The spec; values in the shortest form that reads back to the same float.
    """
    items = [f"{k}={_num(v)}" for k, v in filter_params.items()]
    items += [f"{k}={_num(v)}" for k, v in gains.items()]
    items += [f"outer_{k}={_num(v)}" for k, v in (outer_params or {}).items()]
    if label:
        items.append(f"label={label}")
    return name + (":" + ",".join(items) if items else "")


def _round_sig(x: float, digits: int = SIGNIFICANT_DIGITS) -> float:
    return float(f"{float(x):.{digits}g}")


# --------------------------------------------------------------------------------------------------
# The job
# --------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class TuneJob(Sampling):
    """Everything ``mcs-replay tune`` is asked to do (``read``, ``window``: :class:`~.sampling.Sampling`)."""

    logs: list[Path]
    """The input logs (each read with the same selectors)."""
    setpoints: list[SignalSpec]
    """The ``-s`` arguments, named by the plant's axes."""
    plant: str
    """A name from :data:`mcs_replay.sim.registry.PLANTS`."""
    params: list[str]
    """The gains and generator parameters to tune."""
    run: str = "mcs"
    """The ``--run`` spec to start from (its generator is the one tuned)."""
    measured: list[SignalSpec] = field(default_factory=list)
    """The ``-m`` arguments: the recorded states, named as the setpoints they follow."""
    bounds: dict[str, tuple[float, float]] = field(default_factory=dict)
    """Name -> (low, high); names left out take :func:`default_bounds`."""
    metric: str = "istae"
    """One of :data:`TUNE_METRICS`."""
    budget: int = 600
    """Evaluations: ``budget // particles`` iterations of ``particles``."""
    particles: int = 20
    """The swarm's size."""
    seed: int = 0
    """Seeds the swarm (and the noise, with ``noise.seed``)."""
    setpoint_mode: str | None = None
    """The plant's setpoint mode; None: its default."""
    frame: Frame | None = None
    """The logs' frame (:mod:`mcs_replay.frames`), converted into the model's at the edge; None: each log's
    own default (a ULog or PX4 topics: NED, else ENU)."""
    kinematics: str | None = None
    """The quadrotor's ``paper`` or ``exact``; None: the parameter file's or ``exact``."""
    mode: CompareMode = CompareMode.FAIR
    """How derivatives of the measured state are obtained."""
    noise: Noise = field(default_factory=Noise)
    """Sensor and process noise (the same sequence for every candidate)."""
    plant_params: Path | None = None
    """A TOML file of plant parameters."""
    json_out: Path | None = None
    """Where to write the result and its history as JSON."""
    cluster: str | None = None
    """A Dask scheduler's address (``tcp://HOST:PORT``): split each population across its workers."""
    step_detection: StepDetection = DEFAULT_DETECTION
    """What counts as a step of a setpoint (``--steps``): the steps are found once per log and setpoint, and
    every candidate (and the recorded response) is measured on them, as in ``replay``."""


@dataclass(frozen=True, eq=False)
class TuneReport:
    """What a tune found."""

    names: tuple[str, ...]
    """The tuned parameters, in ``--params`` order."""
    bounds: dict[str, tuple[float, float]]
    """Name -> (low, high) used."""
    start: dict[str, float]
    """Name -> the starting setting's value."""
    start_value: float
    """The objective of the starting setting."""
    start_spec: str
    """The starting setting as a ``--run`` spec."""
    best: dict[str, float]
    """Name -> the best setting's value."""
    best_value: float
    """Its objective."""
    best_spec: str
    """The best setting as a ``--run`` spec (paste it into ``replay --run``)."""
    per_log: list[dict[str, Any]]
    """One per log and axis: ``log``, ``axis``, ``frame`` (the log's), ``start`` and ``best`` metric values.
    """
    recorded_value: float | None
    """The objective of the recorded responses (``-m``), where every log and axis has one."""
    history: list[dict[str, Any]]
    """One per iteration: ``iteration``, ``evaluations`` (so far, the start's included), ``iteration_best``,
    ``best`` (so far) and ``params`` (the best so far)."""
    evaluations: int
    """Settings simulated, the start's included."""
    iterations: int
    """Populations asked of the swarm."""
    metric: str
    """The metric."""
    aggregate: str = "sum over logs and axes"
    """How the objective combines logs and axes."""
    model: dict[str, str] = field(default_factory=dict)
    """``setpoint_mode``, ``kinematics`` and ``frame`` (the logs' frames, ``/``-joined when they differ)."""

    def to_json(self) -> dict[str, Any]:
        """The report as a JSON-ready dict (no NaN: non-finite values become None).

        Returns
        -------
        dict
            Every attribute, bounds as ``[low, high]`` lists.
        """
        def clean(v: Any) -> Any:
            if isinstance(v, float | np.floating):
                return float(v) if math.isfinite(v) else None
            if isinstance(v, dict):
                return {k: clean(x) for k, x in v.items()}
            if isinstance(v, list | tuple):
                return [clean(x) for x in v]
            return v

        return clean({
            "metric": self.metric, "aggregate": self.aggregate, "names": list(self.names),
            "bounds": {k: list(b) for k, b in self.bounds.items()},
            "start": {"params": self.start, "value": self.start_value, "spec": self.start_spec},
            "best": {"params": self.best, "value": self.best_value, "spec": self.best_spec},
            "recorded_value": self.recorded_value, "per_log": self.per_log, "history": self.history,
            "evaluations": self.evaluations, "iterations": self.iterations, **self.model,
        })


@dataclass(frozen=True, eq=False)
class _LogData:
    name: str
    setpoints: dict[str, np.ndarray]
    measured: dict[str, np.ndarray]
    t_s: np.ndarray
    h0: float
    t_ns: np.ndarray
    frame: str = ""
    steps: dict[str, Steps] = field(default_factory=dict)


def _read_log(path: Path, job: TuneJob, plant: Any, setpoint_mode: str, params: Any = None) -> _LogData:
    """The log's setpoints (and measured states) held at the plant's ticks, as ``replay`` samples them,
    in the model's frame."""
    sampled = sample_log(path, job.setpoints, job.measured, read=job.read, window=job.window, plant=plant,
                         setpoint_mode=setpoint_mode, params=params,
                         note=lambda text: warnings.warn(f"{path}: {text}", McsReplayWarning, stacklevel=2))
    grid = sampled.grid
    frame, _ = resolve_frame(job.frame, plant.frame_axes(setpoint_mode), sampled.log.format.value,
                             [s.selector for s in (*job.setpoints, *job.measured)], plant.name)
    setpoints, measured = sampled.setpoints, sampled.measured
    if frame is not None:
        setpoints, measured = to_model(setpoints, frame), to_model(measured, frame)
    from ..metrics import detect_steps

    t_s = (grid.t_ns - grid.t_ns[0]) / 1e9
    # found once, from the setpoint alone (as replay's score_batch): every candidate is measured on them
    steps = {a: detect_steps(t_s, x, job.step_detection) for a, x in setpoints.items()}
    return _LogData(str(path), setpoints, measured, t_s, grid.h0,
                    grid.t_ns, frame.value if frame is not None else "", steps)


@dataclass(frozen=True, eq=False)
class _Evaluation:
    """What a worker needs to score runs (picklable: the plant travels by name)."""

    plant: str
    logs: tuple[_LogData, ...]
    metric: str
    params: Any
    mode: CompareMode
    setpoint_mode: str
    noise: Noise


def _simulate(ev: _Evaluation, plant: Any, runs: Sequence[Run]) -> tuple[np.ndarray, np.ndarray]:
    """Each run's metric per log and axis, and the fraction of ticks it lasted (``TuneProblem.simulate``)."""
    from ..metrics import closed_loop_metrics, scored_signals

    n_components = sum(len(ld.setpoints) for ld in ev.logs)
    values = np.full((len(runs), n_components), np.nan)
    lasted = np.ones((len(runs), n_components))
    c = 0
    for ld in ev.logs:
        try:
            batch = plant.simulate(ld.setpoints, ld.h0, runs, mode=ev.mode, setpoint_mode=ev.setpoint_mode,
                                   params=ev.params, noise=ev.noise, t_ns=ld.t_ns,
                                   signals=scored_signals(plant, list(ld.setpoints)))
        except InputError as e:
            raise e.at(source=ld.name) from None
        n = ld.t_s.size
        for b in range(len(runs)):
            sig = batch.run(b)
            k = int(batch.diverged_at[b])
            for j, (axis, x) in enumerate(ld.setpoints.items()):
                if k >= 0:
                    lasted[b, c + j] = k / n
                    continue
                m = closed_loop_metrics(ld.t_s, x, sig[plant.response(axis)],
                                        command=sig.get(plant.command(axis)),
                                        command_limits=plant.command_limits,
                                        saturated=sig.get("saturated"), steps=ld.steps.get(axis))
                values[b, c + j] = m[ev.metric]
        c += len(ld.setpoints)
    return values, lasted


def simulate_specs(ev: _Evaluation, specs: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """Score ``--run`` specs as one batch per log (a piece of a population, run by a worker).

    Parameters
    ----------
    ev : _Evaluation
        The plant's name, the logs and how to score.
    specs : sequence of str
        The candidates (already checked by the client).

    Returns
    -------
    tuple of numpy.ndarray
        ``(values, lasted)``, each shape (len(specs), C) (:meth:`TuneProblem.simulate`).
    """
    from ..sim.registry import build_runs, get_plant

    plant = get_plant(ev.plant)
    runs = [build_runs(plant, [spec])[0] for spec in specs]
    return _simulate(ev, plant, runs)


class TuneProblem:
    """The objective of a tune: candidate settings in, one batched simulation per log, metric sums out.

    Parameters
    ----------
    plant : PlantDef
        The plant.
    logs : sequence of _LogData
        The logs' setpoints on their tick grids (from :func:`run_tune_job`).
    base : Run
        The starting run (its generator is the one tuned).
    base_spec : RunSpec
        Its parsed ``--run`` spec (the gains and outer parameters it gives).
    names : sequence of str
        The tuned parameters.
    metric : str
        One of :data:`TUNE_METRICS`.
    params : Any
        The plant's parameters.
    mode : CompareMode
        The comparison mode.
    setpoint_mode : str
        The plant's setpoint mode.
    noise : Noise
        The noise.
    """

    def __init__(self, plant: Any, logs: Sequence[_LogData], base: Run, base_spec: Any,
                 names: Sequence[str], metric: str, params: Any, mode: CompareMode, setpoint_mode: str,
                 noise: Noise) -> None:
        self.plant = plant
        self.logs = list(logs)
        self.base = base
        self.names = tuple(names)
        self.metric = metric
        self.params = params
        self.mode = mode
        self.setpoint_mode = setpoint_mode
        self.noise = noise
        fdef = base.filter.filter
        self.fdef = fdef
        self.h0 = self.logs[0].h0
        self.gain_names = [n for n in self.names if n in plant.gain_docs]
        self.filter_names = [n for n in self.names if n in fdef.param_names]
        self.integer = {n for n in self.filter_names if fdef.param(n).parse.__name__ == "parse_int"}
        self.fixed_gains = dict(base_spec.gains)
        self.outer_params = dict(base_spec.outer.params) if base_spec.outer is not None else None
        self.label = base_spec.filter.label
        self.kept_filter_params = self._kept_params()
        self.scale: np.ndarray | None = None
        self.n_components = sum(len(ld.setpoints) for ld in self.logs)
        self.evaluation = _Evaluation(plant.name, tuple(self.logs), metric, params, mode, setpoint_mode,
                                      noise)
        self.executor: Any = None  # an Executor: evaluate() splits each population across its workers
        self._shared: Any = None

    def use(self, executor: Any) -> None:
        """Evaluate the populations on ``executor`` (more than one worker: one batch per worker).

        Parameters
        ----------
        executor : Executor
            From :func:`mcs_replay.jobs.executor.make_executor`.
        """
        self.executor = executor
        self._shared = executor.share(self.evaluation) if executor.workers > 1 else None

    # -- candidates ------------------------------------------------------------------------------

    def _kept_params(self) -> dict[str, Any]:
        """The start's generator parameters that stay beside the tuned ones (an alternative is dropped)."""
        given = {k: v for k, v in self.base.filter.params.items() if k not in self.filter_names}
        if not self.filter_names:
            return given
        probe = {n: self.start_value(n) for n in self.filter_names}
        try:
            self.fdef.describe(self.h0, {**given, **probe})
            return given
        except McsReplayError:
            pass
        for k in list(given):  # e.g. mcs: tuning ratio drops the h the paper's setting gives
            rest = {a: b for a, b in given.items() if a != k}
            try:
                self.fdef.describe(self.h0, {**rest, **probe})
                return rest
            except McsReplayError:
                continue
        return {}

    def start_value(self, name: str) -> float:
        """The starting setting's value of a tuned parameter.

        Parameters
        ----------
        name : str
            A gain or a parameter of the generator.

        Returns
        -------
        float
            A gain: the run's (the paper's where the spec gives none); a generator
            parameter: its effective value (MCS ``ratio`` from the paper's ``h``),
            else its default; NaN if it has none.
        """
        if name in self.plant.gain_docs:
            if name in self.base.gains:
                return float(self.base.gains[name])
            full = self.plant.gains(self.base)
            if name in full and full[name] is not None:
                return float(full[name])
            probe = 987654.321  # a group gain (kp_att): read the start from a gain it sets
            changed = self.plant.gains(replace(self.base, gains={**self.base.gains, name: probe}))
            for k, v in changed.items():
                if v == probe and full.get(k) is not None:
                    return float(full[k])
            return float("nan")
        if name in self.base.filter.params:
            return float(self.base.filter.params[name])
        eff = self.fdef.describe(self.h0, self.base.filter.params)
        if name in eff:
            return float(eff[name])
        default = self.fdef.param(name).default
        return float(default) if default is not None else float("nan")

    def candidate(self, x: np.ndarray) -> tuple[dict[str, float], str]:
        """A candidate's rounded values and its ``--run`` spec.

        Parameters
        ----------
        x : numpy.ndarray
            Shape (d,): one value per tuned parameter, in ``names`` order.

        Returns
        -------
        tuple
            (name -> rounded value, spec string).
        """
        values = {}
        for n, v in zip(self.names, x, strict=True):
            values[n] = float(round(v)) if n in self.integer else _round_sig(v)
        fparams = {**self.kept_filter_params,
                   **{n: (int(values[n]) if n in self.integer else values[n]) for n in self.filter_names}}
        gains = {**self.fixed_gains, **{n: values[n] for n in self.gain_names}}
        return values, format_run_spec(self.fdef.name, fparams, gains, self.outer_params, self.label)

    def check(self, name: str, value: float) -> None:
        """Check that the generator or the controller accepts ``value`` for ``name`` (the start elsewhere).

        Parameters
        ----------
        name : str
            A tuned parameter.
        value : float
            The value to try.

        Raises
        ------
        McsReplayError
            If it is rejected.
        """
        x = np.array([value if n == name else self.start_value(n) for n in self.names])
        self._run(self.candidate(x)[1])

    def _run(self, spec: str) -> Run:
        from ..sim.registry import build_runs

        (run,) = build_runs(self.plant, [spec])
        run.filter.filter.describe(self.h0, run.filter.params)
        self.plant.gains(run)
        return run

    # -- evaluation ------------------------------------------------------------------------------

    def simulate(self, runs: Sequence[Run]) -> tuple[np.ndarray, np.ndarray]:
        """Each run's metric per log and axis: one batched simulation per log.

        Parameters
        ----------
        runs : sequence of Run
            The runs.

        Returns
        -------
        tuple of numpy.ndarray
            ``(values, lasted)``, each shape (B, C) with C the logs' axes in
            order: the metric (NaN where the run diverged or the metric is not
            finite) and the fraction of the ticks the run lasted (1: it did not diverge).
        """
        return _simulate(self.evaluation, self.plant, runs)

    def penalized(self, values: np.ndarray, lasted: np.ndarray) -> np.ndarray:
        """Replace the non-finite entries by the penalty (module docstring).

        Parameters
        ----------
        values : numpy.ndarray
            Shape (B, C): metrics, NaN where a run diverged or its metric is not finite.
        lasted : numpy.ndarray
            Shape (B, C): the fraction of ticks each run lasted.

        Returns
        -------
        numpy.ndarray
            Shape (B,): the objective of each run.
        """
        scale = self.scale if self.scale is not None else np.ones(values.shape[1])
        bad = ~np.isfinite(values)
        pen = PENALTY * scale[None, :] * (2.0 - lasted)
        return np.where(bad, pen, values).sum(axis=1)

    def evaluate(self, X: np.ndarray) -> tuple[np.ndarray, list[dict[str, float]], list[str]]:
        """The objective of each candidate: the population simulated as one batch per log (and worker).

        Parameters
        ----------
        X : numpy.ndarray
            Shape (P, d): one candidate per row, values in ``names`` order.

        Returns
        -------
        tuple
            (objective, shape (P,); each candidate's rounded values; each candidate's spec).
        """
        specs, vals, runs, good_specs, ok = [], [], [], [], []
        for x in X:
            values, spec = self.candidate(np.asarray(x, dtype=np.float64))
            vals.append(values)
            specs.append(spec)
            try:
                runs.append(self._run(spec))
                good_specs.append(spec)
                ok.append(True)
            except McsReplayError:
                ok.append(False)
        f = np.full(len(specs), 0.0)
        if runs and self._shared is not None:
            pieces = np.array_split(np.arange(len(good_specs)), min(self.executor.workers, len(good_specs)))
            parts = self.executor.map(simulate_specs, [(self._shared, [good_specs[i] for i in p])
                                                       for p in pieces if p.size])
            values = np.concatenate([v for v, _ in parts])
            lasted = np.concatenate([la for _, la in parts])
            f[np.asarray(ok)] = self.penalized(values, lasted)
        elif runs:
            f[np.asarray(ok)] = self.penalized(*self.simulate(runs))
        scale = self.scale if self.scale is not None else np.ones(self.n_components)
        f[~np.asarray(ok)] = 2.0 * PENALTY * float(scale.sum())
        return f, vals, specs


def run_tune_job(job: TuneJob, *, progress: Progress | None = None) -> TuneReport:
    """Run one ``tune`` job (module docstring).

    Parameters
    ----------
    job : TuneJob
        What to do.
    progress : Progress, optional
        Told of each stage and iteration.

    Returns
    -------
    TuneReport
        The start, the best setting and the history.

    Raises
    ------
    SpecError
        On an unknown metric or parameter, bounds the generator or controller
        rejects, a budget smaller than one swarm, or a step metric on logs
        whose setpoints have no steps.
    """
    try:
        import pymoo  # noqa: F401 - the optional extra
    except ImportError:
        raise SpecError("tune needs the optimizer pymoo: pip install 'mcs-replay[tune]'",
                        where="tune") from None
    from pymoo.algorithms.soo.nonconvex.pso import PSO
    from pymoo.core.evaluator import Evaluator
    from pymoo.core.problem import Problem
    from pymoo.operators.sampling.lhs import LHS
    from pymoo.problems.static import StaticProblem

    from ..sim.registry import apply_kinematics, build_runs, get_plant, load_plant_params
    from ..spec import parse_run_spec

    progress = progress or NullProgress()
    if job.metric not in TUNE_METRICS:
        raise SpecError(f"unknown metric {job.metric!r} (metrics: {', '.join(TUNE_METRICS)})",
                        where="--metric")
    if not job.logs:
        raise SpecError("no log to tune on", where="LOG")
    particles, budget = int(job.particles), int(job.budget)
    if particles < 2:
        raise SpecError(f"the swarm needs at least 2 particles, got {particles}", where="--particles")
    if budget < particles:
        raise SpecError(f"a budget of {budget} evaluations is less than one swarm of {particles} particles",
                        where="--budget")
    iterations = budget // particles
    plant = get_plant(job.plant)
    setpoint_mode, _ = plant.resolve_mode(job.setpoint_mode)
    resolve_frame(job.frame, plant.frame_axes(setpoint_mode), "", (), plant.name)  # fails early
    base_spec = parse_run_spec(job.run, plant.gain_docs)
    (base,) = build_runs(plant, [job.run])
    fdef = base.filter.filter
    names = list(job.params)
    if not names:
        raise SpecError("no parameter to tune", where="--params")
    valid = [*plant.gain_docs, *sorted(fdef.param_names)]
    for n in names:
        if n not in valid:
            raise SpecError(f"{n!r} is neither a gain of the {plant.name} nor a parameter of {fdef.name} "
                            f"(valid: {', '.join(valid)})", where="--params")
    for n in job.bounds:
        if n not in names:
            raise SpecError(f"bounds for {n!r}, which --params does not tune ({', '.join(names)})",
                            where="--bounds")
    from .executor import make_executor

    with make_executor(1, job.cluster) as executor:
        params = apply_kinematics(plant, load_plant_params(plant, job.plant_params), job.kinematics)
        logs = []
        for path in job.logs:
            progress.stage(f"reading {path}")
            logs.append(_read_log(Path(path), job, plant, setpoint_mode, params))
        problem = TuneProblem(plant, logs, base, base_spec, names, job.metric, params, job.mode,
                              setpoint_mode, job.noise)
        problem.use(executor)
        if job.cluster is not None:
            progress.info(f"evaluating on {executor.description}")
        start = {n: problem.start_value(n) for n in names}
        bounds = {}
        for n in names:
            lo, hi = job.bounds.get(n) or default_bounds(n, start[n])
            for v in (lo, hi):
                try:
                    problem.check(n, v)
                except McsReplayError as e:
                    raise SpecError(f"{n}={v:g} is rejected: {e.message}", where="--bounds") from None
            bounds[n] = (float(lo), float(hi))
        xl = np.array([bounds[n][0] for n in names])
        xu = np.array([bounds[n][1] for n in names])
        x_start = np.array([start[n] if math.isfinite(start[n]) else 0.5 * (bounds[n][0] + bounds[n][1])
                            for n in names])

        # the start, exactly as replay --run takes it
        progress.stage(f"simulating the start ({job.run})")
        start_raw, start_lasted = problem.simulate([base])
        if job.metric in _STEP_METRICS:
            for ld in logs:
                from ..metrics import detect_steps

                for axis, x in ld.setpoints.items():
                    found = (ld.steps[axis] if axis in ld.steps
                             else detect_steps(ld.t_s, x, job.step_detection))
                    if not found:
                        raise SpecError(f"{job.metric} needs steps, and the setpoint {axis} of {ld.name} has "
                                        f"none ({found.reason}); use an integral metric such as istae",
                                        where="--metric")
        comp = start_raw[0]
        problem.scale = np.where(np.isfinite(comp) & (comp > 0), comp, 1.0)
        start_value = float(problem.penalized(start_raw, start_lasted)[0])
        start_spec = base_spec.text
        recorded = _recorded_value(logs, job.metric, plant)

        lo_hi_problem = Problem(n_var=len(names), n_obj=1, xl=xl, xu=xu)
        rng = np.random.default_rng(job.seed)
        X0 = LHS().do(lo_hi_problem, particles, random_state=rng).get("X")
        X0[0] = np.clip(x_start, xl, xu)
        if np.any(x_start < xl) or np.any(x_start > xu):
            progress.info("the start lies outside the bounds; the swarm starts from it clipped")
        algorithm = PSO(pop_size=particles, sampling=X0)
        algorithm.setup(lo_hi_problem, termination=("n_gen", iterations), seed=int(job.seed), verbose=False)

        best_value, best_vals, best_spec = start_value, dict(start), start_spec
        best_comp = comp.copy()
        evaluations = 1
        history: list[dict[str, Any]] = []
        it = 0
        while algorithm.has_next():
            it += 1
            progress.stage(f"iteration {it}/{iterations}: best {best_value:.6g}")
            # pymoo's adaptation, tiny swarms
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                pop = algorithm.ask()
            X = pop.get("X")
            f, vals, specs = problem.evaluate(X)
            evaluations += len(f)
            Evaluator().eval(StaticProblem(lo_hi_problem, F=f[:, None]), pop)
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                algorithm.tell(infills=pop)
            i = int(np.argmin(f))
            if f[i] < best_value:
                best_value, best_vals, best_spec = float(f[i]), vals[i], specs[i]
                best_comp = None
            history.append({"iteration": it, "evaluations": evaluations, "iteration_best": float(f[i]),
                            "best": best_value, "params": dict(best_vals), "spec": best_spec})
        if best_comp is None:
            (best_run,) = build_runs(plant, [best_spec])
            best_comp = problem.simulate([best_run])[0][0]
        per_log = []
        c = 0
        for ld in logs:
            for axis in ld.setpoints:
                per_log.append({"log": ld.name, "axis": axis, "frame": ld.frame, "start": float(comp[c]),
                                "best": float(best_comp[c])})
                c += 1
        progress.info(f"{evaluations} evaluations ({iterations} iterations x {particles} particles, "
                      "and the start)")
        report = TuneReport(names=tuple(names), bounds=bounds, start=start, start_value=start_value,
                            start_spec=start_spec, best=best_vals, best_value=best_value, best_spec=best_spec,
                            per_log=per_log, recorded_value=recorded, history=history,
                            evaluations=evaluations, iterations=iterations, metric=job.metric,
                            model={"setpoint_mode": setpoint_mode,
                                   "kinematics": str(getattr(params, "kinematics", "")),
                                   "frame": "/".join(dict.fromkeys(ld.frame for ld in logs if ld.frame))})
        if job.json_out is not None:
            _write_json(job.json_out, report, job)
            progress.info(f"wrote {job.json_out}")
        return report


def _recorded_value(logs: Sequence[_LogData], metric: str, plant: Any) -> float | None:
    """The recorded responses' metric, summed over logs and axes, scored as ``score_batch`` scores them:
    the step metrics on the whole grid and the log's steps, the others over the ticks with a value."""
    from ..metrics import closed_loop_metrics, detect_steps

    total = 0.0
    for ld in logs:
        for axis in ld.setpoints:
            y = ld.measured.get(axis)
            if y is None:
                return None
            ok = np.isfinite(y)
            if ok.sum() < 2:
                return None
            x = ld.setpoints[axis]
            if metric in _STEP_METRICS or metric == "n_steps":
                found = ld.steps[axis] if axis in ld.steps else detect_steps(ld.t_s, x)
                total += closed_loop_metrics(ld.t_s, x, y, steps=found)[metric]
            else:
                total += closed_loop_metrics(ld.t_s[ok], x[ok], y[ok])[metric]
    return float(total)


def _write_json(path: Path, report: TuneReport, job: TuneJob) -> None:
    from ..io.atomic import write_json

    write_json(path, {"plant": job.plant, "run": job.run, "logs": [str(p) for p in job.logs],
                      "seed": job.seed, "budget": job.budget, "particles": job.particles,
                      "optimizer": "pymoo PSO", "step_detection": dataclasses.asdict(job.step_detection),
                      **report.to_json()})
