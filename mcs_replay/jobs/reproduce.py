"""The paper's experiments (Secs. III and IV) run from built-in scenarios: ours beside the paper's values.

Six experiments (:data:`EXPERIMENTS`), each run with the paper's two runs --
``conventional`` (the filtered-derivative path) and ``mcs`` -- in both
comparison modes (:class:`~mcs_replay.sim.CompareMode`: ``paper`` as Sec. III-A
describes the controllers, ``fair`` with the same derivative of the measured
state for both), no log needed. Every experiment's definition says what the
paper states and, in ``choices``, every detail we had to choose because the
paper does not give it. Nothing is tuned to the paper's numbers: the models and
gains are the paper's (Tables I and II, Sec. IV) and the numbers are what
comes out.

:func:`run_reproduce` returns one :class:`ReproRow` per (experiment, case,
run, mode) -- and per seed for ``quad-noise`` -- with the closed-loop metrics
of :func:`mcs_replay.metrics.closed_loop_metrics` and the value the paper
reports for that row, if it reports one. :func:`rows_to_json` gives the JSON
list, :func:`format_rows` the terminal table (:data:`TABLE_HEADERS`). With
``rrd_dir`` each experiment is also written as a Rerun recording.

This is an application layer, like :mod:`mcs_replay.jobs.filter`: the numeric core
(sim, metrics) does the work; the Rerun writer is imported only when a
recording is asked for.
"""

from __future__ import annotations

import math
import re
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..controllers.cascade import paper_gains
from ..exceptions import McsReplayWarning, OutputError, SpecError
from ..metrics import closed_loop_metrics, step_metrics
from ..plants.helicopter import ADC_MAX
from ..sim import CompareMode, Noise, Run, SimBatch
from ..spec import parse_filter_spec
from .progress import NullProgress, Progress

__all__ = [
    "EXPERIMENTS",
    "HELI_H0",
    "HELI_NOISE",
    "HELI_STEP_LEVELS",
    "MCS_AGILE_INNER",
    "MCS_AGILE_OUTER",
    "QUAD_H0",
    "TABLE_HEADERS",
    "TABLE_III",
    "TRACKING_FREQUENCIES_HZ",
    "Experiment",
    "ReproRow",
    "format_rows",
    "rows_to_json",
    "run_experiment",
    "run_reproduce",
]

QUAD_H0 = 0.01
"""Quadrotor controller tick, s (Sec. III-A: 100 Hz)."""
HELI_H0 = 0.005
"""Helicopter controller tick, s (Sec. IV: 200 Hz)."""
ATTITUDE_STEP_RAD = 0.1
"""The attitude step on roll, pitch and yaw at once, rad (Sec. III-B)."""
POSITION_STEP_M = 1.0
"""The position step on x, y and z at once, m (Sec. III-B)."""
ATTITUDE_DURATION_S = 2.5
"""The attitude step's duration, s (Sec. III-B: "simulated the scenarios for 2.5 seconds")."""
QUAD_NOISE = Noise(sensor=0.03, process=5.0)
"""Sec. III-C: sensor σ 0.03 on every measured state (its unit), process σ 5 rad/s on every rotor command."""
NOISE_SEEDS = (0, 1, 2, 3, 4)
"""Sec. III-C repeats the noisy simulations 5 times; ours use these seeds."""
TRACKING_FREQUENCIES_HZ = (0.1, 0.2, 0.3, 0.4, 0.5)
"""Sec. III-D and Table III: the sine frequencies."""
TRACKING_AMPLITUDE_M = 5.0
"""Sec. III-D: x swings between 5 and -5 m."""
TRACKING_Y_END_M = 50.0
"""Sec. III-D: y increases linearly from 0 to 50 m over the run."""
AGILE_FROM_HZ = 0.3
"""Sec. III-D: from this frequency on the MCS run uses the agile h0/h."""
MCS_AGILE_INNER = "mcs:ratio=0.50"
"""Sec. III-D: the agile inner (attitude) generator, h0/h = 0.50."""
MCS_AGILE_OUTER = "mcs:ratio=0.012"
"""Sec. III-D: the agile outer (position) generator, h0/h = 0.012."""
TABLE_III: dict[str, dict[float, float]] = {
    "mcs": {0.1: 0.0035, 0.2: 0.0623, 0.3: 2.3057, 0.4: 3.1485, 0.5: 5.2050},
    "conventional": {0.1: 0.0081, 0.2: 9.4134, 0.3: 12.4438, 0.4: 9.8825, 0.5: 9.6740},
}
"""Table III: mean square tracking error by run and frequency (Hz); the paper does not give the unit (m²)."""
HELI_STEP_LEVELS = (0.2, 0.6, 0.3, 0.6, 0.3)
"""Sec. IV: the sequential set points, normalized pot reading, in equal segments over 12.25 s."""
HELI_DURATION_S = 12.25
"""Sec. IV: both helicopter experiments last 12.25 s."""
HELI_NOISE = Noise(sensor=1.0 / ADC_MAX, seed=20221124)
"""The bundled helicopter sample's noise: 1 LSB of the 12-bit ADC before quantization, its seed."""

_PAPER_CUMULATIVE = {"heli-steps": {"conventional": 105.49, "mcs": 82.51},
                     "heli-sine": {"conventional": 677.24, "mcs": 375.82}}

def _step_figures(overshoot_pct: float, rise_time_s: float, settling_time_s: float) -> dict[str, float]:
    return {"overshoot_pct": overshoot_pct, "rise_time_s": rise_time_s, "settling_time_s": settling_time_s}


# Sec. III-B, read from the text ("about", "approximately", "within", "nearly zero").
_ATTITUDE_PAPER = {"conventional": _step_figures(40.0, 0.1, 1.0), "mcs": _step_figures(0.0, 0.25, 0.5)}
_ATTITUDE_NOTE = {
    "conventional": "Sec. III-B, approximate: rise 'about 0.1 s', overshoot 'about 40 percent' for all "
                    "angles (pitch 'slightly larger'), 'approximately 1 s' to settle",
    "mcs": "Sec. III-B, approximate: rise 'about 0.25 s', overshoot 'nearly zero', settles 'within 0.5 s'",
}
_POSITION_PAPER = {"conventional": _step_figures(13.0, 0.8, 2.0), "mcs": _step_figures(5.0, 0.7, 1.5)}
_POSITION_NOTE = {
    "conventional": "Sec. III-B, approximate: x, y rise 'about 0.8 s', overshoot 13 percent, settle "
                    "'within 2 s'",
    "mcs": "Sec. III-B, approximate: x, y rise 'about 0.7 s', overshoot 'about 5 percent', settle in "
           "'1.5 s, approximately'",
}
_ALTITUDE_PAPER = {"overshoot_pct": 0.0, "settling_time_s": 0.6}
_ALTITUDE_NOTE = ("Sec. III-B, approximate: both settle the altitude 'within 0.6 seconds with almost no "
                  "overshoot'")
_NOISE_NOTE = {
    "position": "Sec. III-C: over 5 repetitions 'the conventional quadrotor was destabilized and the "
                "MCS-based quadrotor stayed stable' in all cases (said after the position-step figure; "
                "attached here to the position step)",
    "attitude": "Sec. III-C gives no number for the attitude step: 'very large fluctuations' (conventional, "
                "Fig. 4(a)) against 'very tiny ripples' (MCS, Fig. 4(c))",
}


@dataclass(frozen=True)
class Experiment:
    """One of the paper's experiments, as we run it."""

    name: str
    """The name ``mcs-replay reproduce`` takes."""
    plant: str
    """``"quadrotor"`` or ``"helicopter"``."""
    section: str
    """Where the paper describes it."""
    title: str
    """One line: what it shows."""
    scenario: str
    """The setpoints, initial state, noise and duration, as the paper states them."""
    choices: tuple[str, ...]
    """Every detail we chose because the paper does not give it."""
    duration_s: float
    """Simulated time, s (``round(duration_s / h0)`` ticks from t = 0)."""
    h0: float
    """Controller tick, s."""
    cases: tuple[str, ...]
    """The cases reported (axes, frequencies, the step sequence)."""
    seeds: tuple[int, ...] = ()
    """Noise seeds, one simulation each (``quad-noise``); empty for one simulation."""
    noise: Noise = field(default_factory=Noise)
    """The noise of every simulation (its ``seed`` replaced by each of ``seeds`` where given)."""
    table_metrics: tuple[str, ...] = ()
    """The metrics the terminal table shows for this experiment (the paper's are added)."""


@dataclass(frozen=True)
class ReproRow:
    """One reproduced result: an experiment's case, one run, one comparison mode (and seed)."""

    experiment: str
    """The experiment's name (:data:`EXPERIMENTS`)."""
    case: str
    """The case: an axis (``roll``, ``x``), a frequency (``0.3 Hz``), ``steps``, ``sine``; for ``quad-
    noise`` ``<scenario> <axis>`` per seed and ``<scenario>: all seeds`` for the summary."""
    run: str
    """``conventional`` or ``mcs`` (``mcs-table-ii``: the supplementary MCS run of ``quad-tracking`` at
    0.3-0.5 Hz with Table II's h0/h)."""
    mode: str
    """``paper`` or ``fair`` (:class:`~mcs_replay.sim.CompareMode`)."""
    generator: str
    """The run's reference generator(s) as filter specs: ``inner <spec>, outer <spec>`` for the quadrotor,
    ``<spec>`` for the helicopter."""
    metrics: dict[str, float]
    """:func:`~mcs_replay.metrics.closed_loop_metrics` of the case (keys of
    :data:`~mcs_replay.metrics.METRICS`) plus ``diverged_at_s`` (s from the start, NaN if the run never
    diverged) and the experiment's own keys (``quad-tracking``: ``mse_y``, ``mse_xy``,
    ``mse_xy_to_reference``; the ``quad-noise`` summary: ``diverged_runs``, ``seeds``,
    ``first_divergence_s``, ``iae_mean_stable``). NaN where undefined."""
    paper: dict[str, float] = field(default_factory=dict)
    """Metric name -> the value the paper reports for this row (empty if none); each name is a key of
    ``metrics``."""
    paper_note: str | None = None
    """Where the paper's value comes from and how exact it is."""
    paper_approximate: bool = False
    """True when the paper's value is read from text such as "about 0.1 s"."""
    seed: int | None = None
    """The noise seed of a ``quad-noise`` per-seed row; None otherwise."""
    details: tuple[dict[str, float], ...] = ()
    """Step rows: :func:`~mcs_replay.metrics.step_metrics` per step. The ``quad-noise`` summary: ``{"seed",
    "diverged", "diverged_at_s"}`` per seed."""

    def to_json(self) -> dict[str, Any]:
        """This row as a JSON-ready dict (NaN and infinities as None).

        Returns
        -------
        dict
            Keys ``experiment, case, run, mode, generator, seed, metrics, paper,
            paper_note, paper_approximate, details``.
        """
        return {
            "experiment": self.experiment, "case": self.case, "run": self.run, "mode": self.mode,
            "generator": self.generator, "seed": self.seed, "metrics": _json_values(self.metrics),
            "paper": _json_values(self.paper),
            "paper_note": self.paper_note, "paper_approximate": self.paper_approximate,
            "details": [_json_values(d) for d in self.details],
        }


def _json_values(d: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, (bool, np.bool_)):
            out[k] = bool(v)
        elif isinstance(v, (int, np.integer)):
            out[k] = int(v)
        elif isinstance(v, (float, np.floating)):
            out[k] = float(v) if math.isfinite(v) else None
        else:
            out[k] = v
    return out


_STEP_CHOICES = (
    "Metrics from mcs_replay.metrics: rise 10-90 %, settling into ±2 % of the step, overshoot past the "
    "step's target; the paper does not define its own.",
)

EXPERIMENTS: dict[str, Experiment] = {
    "quad-attitude-step": Experiment(
        "quad-attitude-step", "quadrotor", "III-B, Fig. 3(a, c)",
        "attitude step response: overshoot, rise and settling time per angle",
        "0.1 rad on roll, pitch and yaw at once, 2.5 s, attitude setpoint mode, from level hover at yaw 0 "
        "(z held at 0), no noise.",
        ("The vehicle starts hovering level at the origin, yaw 0; x and y are not controlled in attitude "
         "mode and drift.", *_STEP_CHOICES),
        ATTITUDE_DURATION_S, QUAD_H0, ("roll", "pitch", "yaw"),
        table_metrics=("overshoot_pct", "rise_time_s", "settling_time_s")),
    "quad-position-step": Experiment(
        "quad-position-step", "quadrotor", "III-B, Fig. 3(b, d)",
        "position step response: overshoot, rise and settling time per axis",
        "1 m on x, y and z at once from the origin (yaw held at 0), position setpoint mode, no noise.",
        ("5 s simulated (the paper does not say; its Fig. 3 shows about 5 s and the slowest settling it "
         "reports is 2 s).", *_STEP_CHOICES),
        5.0, QUAD_H0, ("x", "y", "z"),
        table_metrics=("overshoot_pct", "rise_time_s", "settling_time_s")),
    "quad-noise": Experiment(
        "quad-noise", "quadrotor", "III-C, Fig. 4",
        "the two step scenarios under sensor and process noise: how many of 5 seeds diverge",
        "quad-attitude-step and quad-position-step with zero-mean Gaussian sensor noise σ = 0.03 on every "
        "measured state and process noise σ = 5 rad/s on every rotor speed command, 5 repetitions.",
        ("Seeds 0-4 (numpy.random.default_rng(seed)); every run of one seed sees the same noise.",
         "σ = 0.03 in each state's own unit (m, m/s, rad, rad/s): the paper gives one number for all states.",
         "Durations as the noise-free scenarios: 2.5 s for the attitude step, duration_s (5 s) for the "
         "position step.",
         "Diverged: a state non-finite, |roll| or |pitch| > π/2, more than 1000 m from the origin or below "
         "z = -100 m (mcs_replay.sim.quadrotor_loop).",
         "The paper's 'destabilized in all 5 cases' is attached to the position step (where the paper says "
         "it); for the attitude step it gives no number."),
        5.0, QUAD_H0, ("attitude", "position"), seeds=NOISE_SEEDS, noise=QUAD_NOISE,
        table_metrics=("diverged_runs", "iae_mean_stable")),
    "quad-tracking": Experiment(
        "quad-tracking", "quadrotor", "III-D, Fig. 5, Table III",
        "sine tracking at 0.1-0.5 Hz: mean square error",
        "x = 5 sin(2π f t) m, y rising linearly from 0 to 50 m over the run, from (0, 0), "
        "f = 0.1 ... 0.5 Hz; for 0.3-0.5 Hz the MCS run uses h0/h = 0.50 (inner) and 0.012 (outer).",
        ("20 s for every frequency, so y rises at 2.5 m/s (the paper gives no duration).",
         "The MSE compared with Table III is mse_xy, the mean over the ticks of the squared planar position "
         "error (x_d - x)² + (y_d - y)² against the setpoints (the paper does not say which error); mse is "
         "x alone, mse_y y alone, mse_xy_to_reference the planar error against the generators' own q.",
         "z and yaw held at 0; the vehicle starts hovering at the origin.",
         "At 0.3-0.5 Hz a supplementary run 'mcs-table-ii' keeps Table II's h0/h (0.060, 0.025), so the "
         "agile setting's effect can be told apart; the paper has no value for it."),
        20.0, QUAD_H0, tuple(f"{f:g} Hz" for f in TRACKING_FREQUENCIES_HZ),
        table_metrics=("mse_xy", "mse_xy_to_reference")),
    "heli-steps": Experiment(
        "heli-steps", "helicopter", "IV, Fig. 7",
        "sequential steps on the 1-DOF helicopter: cumulative error, overshoot per step",
        "Set points 0.2, 0.6, 0.3, 0.6, 0.3 (normalized pot reading) in equal segments over 12.25 s at "
        "200 Hz; PID 28, 2.5, 15 (conventional) and 45, 4.5, 20 with h = 0.05 s (MCS).",
        ("The plant model and parameters of mcs_replay.plants.helicopter (the paper gives no masses or "
         "motor constants); the lever starts at rest on its lower stop, motor off.",
         "Noise as the bundled sample: 1 LSB (1/4095) of sensor noise before the 12-bit ADC, seed 20221124; "
         "no process noise.",
         "The conventional derivative is the plain backward difference of the error (fd:tau=0): the paper "
         "gives no τ for the rig and τ ≥ 5 ms destabilizes its gains on this plant "
         "(mcs_replay.sim.helicopter_loop), so the paper and fair modes are the same law here.",
         "The error is setpoint minus the ADC reading the controller saw; Σ|e| over the 2450 ticks.",
         "Steps: jumps of at least 10 % of the range; the first segment (0.2, from the rest reading 0.159) "
         "is too small a jump to count, so 4 steps are measured."),
        HELI_DURATION_S, HELI_H0, ("steps",), noise=HELI_NOISE,
        table_metrics=("cumulative_error", "overshoot_steps_pct")),
    "heli-sine": Experiment(
        "heli-sine", "helicopter", "IV, Fig. 8",
        "1 Hz sine tracking on the 1-DOF helicopter: cumulative error",
        "Setpoint 0.3 (sin 2πt + 1) over 12.25 s at 200 Hz, the same PIDs as heli-steps.",
        ("As heli-steps (plant, noise, initial state, conventional derivative, error on the reading).",
         "The sine is beyond this plant model's reach: with the default pot mapping it swings the lever "
         "±81° at 1 Hz (peak angular acceleration ~56 rad/s²; gravity gives at most ~16 downward, full "
         "thrust ~36 upward) and a third of each period lies below the lower stop (reading 0.159), so both "
         "runs sit at an output limit nearly all the time."),
        HELI_DURATION_S, HELI_H0, ("sine",), noise=HELI_NOISE,
        table_metrics=("cumulative_error", "saturation_s")),
}
"""The six experiments by name, in the order they run."""


# --------------------------------------------------------------------------------------------------
# Plots for the Rerun recording (plain data; converted by the writer only when asked for)
# --------------------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class _Trace:
    tab: str
    panel: str
    label: str
    t_ns: np.ndarray
    values: np.ndarray
    color: int  # -1: the setpoint; else the run's index
    step: bool = False


@dataclass
class _Outcome:
    rows: list[ReproRow] = field(default_factory=list)
    traces: list[_Trace] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


def _simulate(fn: Callable[..., SimBatch], out: _Outcome, *args: Any, **kwargs: Any) -> SimBatch:
    """Run one batch, collecting its warnings (each reported once by run_reproduce)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        batch = fn(*args, **kwargs)
    for w in caught:
        msg = str(w.message)
        if msg not in out.warnings:
            out.warnings.append(msg)
    return batch


def _n_ticks(exp: Experiment) -> int:
    n = round(exp.duration_s / exp.h0)
    if n < 2:
        raise SpecError(f"duration {exp.duration_s!r} s is shorter than two ticks of {exp.h0} s",
                        where=f"experiment {exp.name!r}")
    return n


def _metrics(batch: SimBatch, b: int, setpoint: np.ndarray, response: np.ndarray,
             command: np.ndarray | None, limits: tuple[float, float] | None = None) -> dict[str, float]:
    t_s = batch.t_ns.astype(np.float64) / 1e9
    sat = batch.signals["saturated"][b]
    sat = np.where(np.isfinite(sat), sat, 0.0)
    m = closed_loop_metrics(t_s, setpoint, response, command=command, command_limits=limits, saturated=sat)
    k = int(batch.diverged_at[b])
    m["diverged"] = 1.0 if (k >= 0 or m["diverged"]) else 0.0
    m["diverged_at_s"] = float(t_s[k] - t_s[0]) if k >= 0 else math.nan
    return m


def _steps(batch: SimBatch, setpoint: np.ndarray, response: np.ndarray) -> tuple[dict[str, float], ...]:
    t_s = batch.t_ns.astype(np.float64) / 1e9
    return tuple(step_metrics(t_s, setpoint, response))


# --------------------------------------------------------------------------------------------------
# Quadrotor
# --------------------------------------------------------------------------------------------------

_QUAD_COMMAND = {"roll": "u2", "pitch": "u3", "yaw": "u4", "z": "u1", "x": "cmd_pitch_des",
                 "y": "cmd_roll_des"}
"""The command each axis's metrics take as its effort: the input it drives (x -> desired pitch, y -> roll)."""


def _quad_scenario(kind: str, n: int) -> tuple[str, dict[str, np.ndarray], dict[str, float], tuple[str, ...]]:
    if kind == "attitude":
        axes = ("roll", "pitch", "yaw")
        return "attitude", {a: np.full(n, ATTITUDE_STEP_RAD) for a in axes}, {"yaw": 0.0}, axes
    axes = ("x", "y", "z")
    return "position", {a: np.full(n, POSITION_STEP_M) for a in axes}, {"x": 0.0, "y": 0.0, "z": 0.0}, axes


def _quad_generator(run: Run) -> str:
    from ..sim.quadrotor_loop import outer_filter

    outer = outer_filter(run)
    return f"inner {run.filter.text or run.filter.name}, outer {outer.text or outer.name}"


def _quad_rotor_traces(out: _Outcome, tab: str, batch: SimBatch, labels: Sequence[str],
                       suffix: str = "") -> None:
    for b, label in enumerate(labels):
        for i in range(1, 5):
            out.traces.append(_Trace(tab, f"rotor speed commands{suffix} (rad/s)", f"{label} ω{i}",
                                     batch.t_ns, batch.signals[f"omega_cmd{i}"][b], b, step=True))


def _quad_steps(exp: Experiment, out: _Outcome, kind: str) -> None:
    from ..sim.quadrotor_loop import paper_runs, simulate_quadrotor

    n = _n_ticks(exp)
    smode, setpoints, init, axes = _quad_scenario(kind, n)
    runs = paper_runs()
    for mode in CompareMode:
        batch = _simulate(simulate_quadrotor, out, setpoints, exp.h0, runs, setpoint_mode=smode,
                          mode=mode, initial_state=init)
        tab = f"{mode.value} mode"
        for axis in axes:
            unit = "rad" if kind == "attitude" else "m"
            out.traces.append(_Trace(tab, f"{axis} ({unit})", "setpoint", batch.t_ns, setpoints[axis], -1,
                                     step=True))
            for b, run in enumerate(runs):
                resp = batch.signals[axis][b]
                if kind == "attitude":
                    paper, note = _ATTITUDE_PAPER[run.label], _ATTITUDE_NOTE[run.label]
                elif axis == "z":
                    paper, note = _ALTITUDE_PAPER, _ALTITUDE_NOTE
                else:
                    paper, note = _POSITION_PAPER[run.label], _POSITION_NOTE[run.label]
                out.rows.append(ReproRow(
                    exp.name, axis, run.label, mode.value, _quad_generator(run),
                    _metrics(batch, b, setpoints[axis], resp, batch.signals[_QUAD_COMMAND[axis]][b]),
                    dict(paper), note, True, details=_steps(batch, setpoints[axis], resp)))
                out.traces.append(_Trace(tab, f"{axis} ({unit})", run.label, batch.t_ns, resp, b))
        _quad_rotor_traces(out, tab, batch, [r.label for r in runs])


def _run_attitude_step(exp: Experiment, out: _Outcome) -> None:
    _quad_steps(exp, out, "attitude")


def _run_position_step(exp: Experiment, out: _Outcome) -> None:
    _quad_steps(exp, out, "position")


def _run_noise(exp: Experiment, out: _Outcome) -> None:
    from ..sim.quadrotor_loop import paper_runs, simulate_quadrotor

    runs = paper_runs()
    seeds = exp.seeds or (exp.noise.seed,)
    for kind in exp.cases:
        if kind not in ("attitude", "position"):
            raise SpecError(f"unknown noise scenario {kind!r}; valid: attitude, position",
                            where=f"experiment {exp.name!r}")
        duration = min(exp.duration_s, ATTITUDE_DURATION_S) if kind == "attitude" else exp.duration_s
        n = max(2, round(duration / exp.h0))
        smode, setpoints, init, axes = _quad_scenario(kind, n)
        for mode in CompareMode:
            tab = f"{kind} step, {mode.value} mode"
            per_run: dict[str, list[tuple[int, ReproRow]]] = {r.label: [] for r in runs}
            for axis in axes:
                out.traces.append(_Trace(tab, f"{axis}", "setpoint", np.round(np.arange(n) * exp.h0 * 1e9)
                                         .astype(np.int64), setpoints[axis], -1, step=True))
            for seed in seeds:
                noise = Noise(exp.noise.sensor, exp.noise.process, seed)
                batch = _simulate(simulate_quadrotor, out, setpoints, exp.h0, runs, setpoint_mode=smode,
                                  mode=mode, initial_state=init, noise=noise)
                for b, run in enumerate(runs):
                    for axis in axes:
                        resp = batch.signals[axis][b]
                        row = ReproRow(exp.name, f"{kind} {axis}", run.label, mode.value,
                                       _quad_generator(run),
                                       _metrics(batch, b, setpoints[axis], resp,
                                                batch.signals[_QUAD_COMMAND[axis]][b]),
                                       seed=seed, details=_steps(batch, setpoints[axis], resp))
                        out.rows.append(row)
                        per_run[run.label].append((seed, row))
                        out.traces.append(_Trace(tab, f"{axis}", f"{run.label} seed {seed}", batch.t_ns,
                                                 resp, b))
                if seed == seeds[0]:
                    _quad_rotor_traces(out, tab, batch, [r.label for r in runs], suffix=f", seed {seed}")
            for run in runs:
                out.rows.append(_noise_summary(exp, kind, run, mode, per_run[run.label], len(seeds)))


def _noise_summary(exp: Experiment, kind: str, run: Run, mode: CompareMode,
                   per_seed: list[tuple[int, ReproRow]], n_seeds: int) -> ReproRow:
    by_seed: dict[int, list[ReproRow]] = {}
    for seed, row in per_seed:
        by_seed.setdefault(seed, []).append(row)
    details = []
    stable_iae: list[float] = []
    first = math.inf
    for seed, rows in by_seed.items():
        div = any(r.metrics["diverged"] for r in rows)
        at = rows[0].metrics["diverged_at_s"]
        details.append({"seed": seed, "diverged": bool(div), "diverged_at_s": at})
        if div and math.isfinite(at):
            first = min(first, at)
        if not div:
            stable_iae.extend(r.metrics["iae"] for r in rows)
    count = sum(1 for d in details if d["diverged"])
    metrics = {"diverged_runs": float(count), "seeds": float(n_seeds),
               "first_divergence_s": first if math.isfinite(first) else math.nan,
               "iae_mean_stable": float(np.mean(stable_iae)) if stable_iae else math.nan}
    paper: dict[str, float] = {}
    if kind == "position":
        paper = {"diverged_runs": 5.0 if run.label == "conventional" else 0.0}
    return ReproRow(exp.name, f"{kind}: all seeds", run.label, mode.value, _quad_generator(run), metrics,
                    paper, _NOISE_NOTE[kind], False, details=tuple(details))


def _run_tracking(exp: Experiment, out: _Outcome) -> None:
    from ..sim.quadrotor_loop import paper_runs, simulate_quadrotor

    n = _n_ticks(exp)
    t = np.arange(n) * exp.h0
    conventional, mcs = paper_runs()
    agile = Run("mcs", parse_filter_spec(MCS_AGILE_INNER), paper_gains("mcs"),
                parse_filter_spec(MCS_AGILE_OUTER))
    table_ii = Run("mcs-table-ii", mcs.filter, mcs.gains, mcs.outer_filter)
    for case in exp.cases:
        f = float(case.split()[0])
        runs = (conventional, agile, table_ii) if f >= AGILE_FROM_HZ - 1e-12 else (conventional, mcs)
        sp = {"x": TRACKING_AMPLITUDE_M * np.sin(2.0 * np.pi * f * t),
              "y": TRACKING_Y_END_M * t / t[-1]}
        for mode in CompareMode:
            batch = _simulate(simulate_quadrotor, out, sp, exp.h0, runs, setpoint_mode="position", mode=mode,
                              initial_state={"x": 0.0, "y": 0.0, "z": 0.0})
            tab = f"{case}, {mode.value} mode"
            for axis in ("x", "y"):
                out.traces.append(_Trace(tab, f"{axis} (m)", "setpoint", batch.t_ns, sp[axis], -1))
            for b, run in enumerate(runs):
                x, y = batch.signals["x"][b], batch.signals["y"][b]
                m = _metrics(batch, b, sp["x"], x, batch.signals["cmd_pitch_des"][b])
                ex, ey = sp["x"] - x, sp["y"] - y
                m["mse_y"] = float(np.mean(ey * ey))
                m["mse_xy"] = float(np.mean(ex * ex + ey * ey))
                rx, ry = batch.signals["ref_x"][b] - x, batch.signals["ref_y"][b] - y
                m["mse_xy_to_reference"] = float(np.mean(rx * rx + ry * ry))
                paper: dict[str, float] = {}
                note = None
                if run.label in TABLE_III and f in TABLE_III[run.label]:
                    paper = {"mse_xy": TABLE_III[run.label][f]}
                    note = "Table III" + (" (MCS with the agile h0/h 0.50, 0.012)"
                                          if run is agile else "")
                out.rows.append(ReproRow(exp.name, case, run.label, mode.value, _quad_generator(run), m,
                                         paper, note, False))
                for axis, v in (("x", x), ("y", y)):
                    out.traces.append(_Trace(tab, f"{axis} (m)", run.label, batch.t_ns, v, b))
            _quad_rotor_traces(out, tab, batch, [r.label for r in runs])


# --------------------------------------------------------------------------------------------------
# Helicopter
# --------------------------------------------------------------------------------------------------

def _heli_setpoint(exp: Experiment, n: int) -> np.ndarray:
    if exp.name == "heli-sine":
        t = np.arange(n) * exp.h0
        return 0.3 * (np.sin(2.0 * np.pi * t) + 1.0)
    seg = max(1, n // len(HELI_STEP_LEVELS))
    idx = np.minimum(np.arange(n) // seg, len(HELI_STEP_LEVELS) - 1)
    return np.asarray(HELI_STEP_LEVELS, dtype=np.float64)[idx]


def _run_heli(exp: Experiment, out: _Outcome) -> None:
    from ..controllers.pid import U_MAX, U_MIN
    from ..sim.helicopter_loop import paper_runs, simulate_helicopter

    n = _n_ticks(exp)
    x = _heli_setpoint(exp, n)
    runs = paper_runs()
    case = exp.cases[0]
    for mode in CompareMode:
        batch = _simulate(simulate_helicopter, out, x, exp.h0, runs, mode=mode, noise=exp.noise)
        tab = f"{mode.value} mode"
        out.traces.append(_Trace(tab, "reading (normalized)", "setpoint", batch.t_ns, x, -1, step=True))
        for b, run in enumerate(runs):
            y = batch.signals["reading"][b]
            u = batch.signals["command"][b]
            m = _metrics(batch, b, x, y, u, (U_MIN, U_MAX))
            paper = {}
            note = None
            if exp.name in _PAPER_CUMULATIVE:
                paper = {"cumulative_error": _PAPER_CUMULATIVE[exp.name][run.label]}
                note = f"Sec. IV: cumulative error over {HELI_DURATION_S:g} s, measured on the rig"
            details = _steps(batch, x, y) if case == "steps" else ()
            out.rows.append(ReproRow(exp.name, case, run.label, mode.value,
                                     run.filter.text or run.filter.name, m, paper, note, False,
                                     details=details))
            out.traces.append(_Trace(tab, "reading (normalized)", run.label, batch.t_ns, y, b))
            out.traces.append(_Trace(tab, "command u", run.label, batch.t_ns, u, b, step=True))
            out.traces.append(_Trace(tab, "PWM duty", run.label, batch.t_ns, batch.signals["duty"][b], b,
                                     step=True))


_RUNNERS: dict[str, Callable[[Experiment, _Outcome], None]] = {
    "quad-attitude-step": _run_attitude_step,
    "quad-position-step": _run_position_step,
    "quad-noise": _run_noise,
    "quad-tracking": _run_tracking,
    "heli-steps": _run_heli,
    "heli-sine": _run_heli,
}


# --------------------------------------------------------------------------------------------------
# Running
# --------------------------------------------------------------------------------------------------

def _resolve(names: Sequence[str] | None) -> list[Experiment]:
    if not names:
        return list(EXPERIMENTS.values())
    unknown = [n for n in names if n not in EXPERIMENTS]
    if unknown:
        plural = "s" if len(unknown) > 1 else ""
        raise SpecError(f"unknown experiment{plural} {', '.join(map(repr, unknown))}; "
                        f"known experiments: {', '.join(EXPERIMENTS)}", where="reproduce")
    seen: list[str] = []
    for n in names:
        if n not in seen:
            seen.append(n)
    return [EXPERIMENTS[n] for n in seen]


def _run(exp: Experiment) -> _Outcome:
    runner = _RUNNERS.get(exp.name)
    if runner is None:
        raise SpecError(f"no runner for experiment {exp.name!r}; known experiments: {', '.join(EXPERIMENTS)}",
                        where="reproduce")
    out = _Outcome()
    runner(exp, out)
    return out


def run_experiment(experiment: Experiment) -> list[ReproRow]:
    """Run one experiment (a built-in one or a variant of it, e.g. shorter) and return its rows.

    Parameters
    ----------
    experiment : Experiment
        One of :data:`EXPERIMENTS`, or a ``dataclasses.replace`` of one (its
        ``name`` chooses the scenario; ``duration_s``, ``seeds``, ``cases`` and
        ``noise`` may differ).

    Returns
    -------
    list of ReproRow
        In the order cases x modes x runs (``quad-noise``: per seed, then the summaries).

    Raises
    ------
    SpecError
        If the name is not a built-in experiment's, or the duration is shorter than two ticks.
    """
    out = _run(experiment)
    for msg in out.warnings:
        warnings.warn(f"{experiment.name}: {msg}", McsReplayWarning, stacklevel=2)
    return out.rows


def run_reproduce(names: Sequence[str] | None = None, *, rrd_dir: Path | None = None, live: str | None = None,
                  progress: Progress | None = None) -> list[ReproRow]:
    """Run the paper's experiments and return ours beside the paper's, row by row.

    Each experiment runs the paper's ``conventional`` and ``mcs`` runs in both
    comparison modes, batched (one simulation call per scenario, mode and
    seed). A warning a simulation raises (e.g. on an MCS ratio) is emitted once
    per experiment, as :class:`~mcs_replay.exceptions.McsReplayWarning`.

    Parameters
    ----------
    names : sequence of str, optional
        Experiment names (:data:`EXPERIMENTS`), run in the order given
        (duplicates once); None or empty runs all six.
    rrd_dir : Path, optional
        A directory (created if missing) for one Rerun recording per experiment,
        ``<rrd_dir>/<experiment>.rrd``: setpoints, every run's response in each
        mode, the commands (rotor speed commands; the helicopter's u and duty). ``-``: every recording to
        stdout, one after the other (``| rerun -`` shows each).
    live : str, optional
        Stream each experiment's recording into a viewer too: ``spawn`` (``--spawn``) or a gRPC address
        (``--connect``) (:func:`mcs_replay.io.rerun_writer.write_recording`).
    progress : Progress, optional
        Where stages and facts are reported (default: nowhere).

    Returns
    -------
    list of ReproRow
        Every experiment's rows, in run order.

    Raises
    ------
    SpecError
        If a name is not an experiment's (the message lists the known ones).
    OutputError
        If ``rrd_dir`` cannot be created or a recording cannot be written.
    """
    from ..io.rerun_writer import STDOUT

    experiments = _resolve(names)
    progress = progress or NullProgress()
    to_stdout = rrd_dir is not None and str(rrd_dir) == STDOUT
    if rrd_dir is not None and not to_stdout:
        rrd_dir = Path(rrd_dir)
        try:
            rrd_dir.mkdir(parents=True, exist_ok=True)
        except (FileExistsError, NotADirectoryError):
            raise OutputError("not a directory", source=str(rrd_dir)) from None
        except OSError as e:
            raise OutputError(f"cannot create the directory: {e.strerror or e}",
                              source=str(rrd_dir)) from None
    rows: list[ReproRow] = []
    told: set[str] = set()
    for exp in experiments:
        progress.stage(f"reproducing {exp.name} (Sec. {exp.section}): {exp.title}")
        out = _run(exp)
        rows.extend(out.rows)
        for msg in out.warnings:
            if msg not in told:
                told.add(msg)
                warnings.warn(f"{exp.name}: {msg}", McsReplayWarning, stacklevel=2)
        for fact in _facts(exp, out.rows):
            progress.info(fact)
        if rrd_dir is not None or live is not None:
            path = None if rrd_dir is None else rrd_dir if to_stdout else Path(rrd_dir) / f"{exp.name}.rrd"
            _write_rrd(path, exp, out.traces, live)
            if path is not None and not to_stdout:
                progress.info(f"wrote {path}")
    return rows


def _facts(exp: Experiment, rows: Sequence[ReproRow]) -> list[str]:
    """One line per noise summary and per diverged run: what the user should not miss."""
    facts = []
    for r in rows:
        if r.seed is None and "diverged_runs" in r.metrics:
            facts.append(f"{exp.name} {r.case} {r.run} ({r.mode} mode): diverged in "
                         f"{int(r.metrics['diverged_runs'])} of {int(r.metrics['seeds'])} seeds")
        elif r.seed is None and r.metrics.get("diverged") and not exp.seeds:
            facts.append(f"{exp.name} {r.case} {r.run} ({r.mode} mode): diverged at "
                         f"{r.metrics['diverged_at_s']:.2f} s")
    return facts


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_-]+", "_", name).strip("_") or "_"


def _write_rrd(path: Path | None, exp: Experiment, traces: Sequence[_Trace], live: str | None = None) -> None:
    """One experiment's recording: a file, stdout (``-``) or a viewer only (None), simulated time from 0 s
    on a duration timeline."""
    from ..io.rerun_writer import (
        FILTER_COLORS,
        SETPOINT_COLOR,
        Panel,
        PanelGroup,
        Series,
        is_relative_clock,
        recording_target,
        write_recording,
    )

    series: list[Series] = []
    tabs: dict[str, dict[str, list[str]]] = {}
    for tr in traces:
        p = "/".join(_safe(part) for part in (tr.tab, tr.panel, tr.label))
        color = SETPOINT_COLOR if tr.color < 0 else FILTER_COLORS[tr.color % len(FILTER_COLORS)]
        width = 1.5 if tr.color < 0 or "ω" in tr.label else 2.0
        series.append(Series(p, tr.label, np.asarray(tr.t_ns, dtype=np.int64),
                             np.asarray(tr.values, dtype=np.float64), color, width=width, step=tr.step))
        tabs.setdefault(tr.tab, {}).setdefault(tr.panel, []).append(p)
    groups = [PanelGroup(tab, tuple(Panel(title, tuple(paths)) for title, paths in panels.items()))
              for tab, panels in tabs.items()]
    start = min((int(tr.t_ns[0]) for tr in traces if len(tr.t_ns)), default=0)
    with recording_target(path) as target:  # a file of the output set, stdout, or a viewer only
        write_recording(target, series, groups, recording_name=f"mcs-replay reproduce {exp.name}",
                        duration=is_relative_clock(start), live=live)


# --------------------------------------------------------------------------------------------------
# Output
# --------------------------------------------------------------------------------------------------

def rows_to_json(rows: Sequence[ReproRow]) -> list[dict[str, Any]]:
    """The rows as a JSON-ready list (``json.dumps(..., allow_nan=False)`` works on it).

    Parameters
    ----------
    rows : sequence of ReproRow
        As :func:`run_reproduce` returns them.

    Returns
    -------
    list of dict
        One :meth:`ReproRow.to_json` dict per row; NaN is None.
    """
    return [r.to_json() for r in rows]


TABLE_HEADERS: tuple[str, ...] = ("experiment", "case", "run", "metric", "ours, paper mode",
                                  "ours, fair mode", "paper")
"""The columns of :func:`format_rows`'s table."""

_LABELS = {
    "overshoot_pct": "overshoot %",
    "rise_time_s": "rise time s",
    "settling_time_s": "settling time s",
    "cumulative_error": "cumulative error Σ|e|",
    "overshoot_steps_pct": "overshoot per step %",
    "saturation_s": "time saturated s",
    "mse_xy": "MSE x-y m²",
    "mse_xy_to_reference": "MSE x-y to own reference m²",
    "diverged_runs": "diverged (of seeds)",
    "iae_mean_stable": "mean IAE, stable seeds",
}


def _fmt(v: float, digits: int = 4) -> str:
    if not math.isfinite(v):
        return "-"
    return "0" if v == 0.0 else f"{v:.{digits}g}"


def _cell(row: ReproRow | None, metric: str) -> str:
    if row is None:
        return ""
    m = row.metrics
    if metric == "overshoot_steps_pct":
        return ", ".join(_fmt(d["overshoot_pct"], 2) for d in row.details) or "-"
    if metric == "diverged_runs":
        seeds = [str(d["seed"]) for d in row.details if d["diverged"]]
        text = f"{int(m['diverged_runs'])} of {int(m['seeds'])}"
        return f"{text} (seeds {', '.join(seeds)})" if seeds else text
    if m.get("diverged") and row.seed is None and not math.isfinite(m.get(metric, math.nan)):
        return f"diverged at {m['diverged_at_s']:.2f} s"
    return _fmt(m.get(metric, math.nan))


def _paper_cell(rows: Sequence[ReproRow | None], metric: str) -> str:
    for r in rows:
        if r is not None and metric in r.paper:
            v = r.paper[metric]
            if metric == "diverged_runs":
                return f"{int(v)} of 5"
            return ("≈" if r.paper_approximate else "") + f"{v:g}"
    return ""


def format_rows(rows: Sequence[ReproRow]) -> list[tuple[str, ...]]:
    """The terminal table: a line per (experiment, case, run, metric), both modes and the paper side by side.

    Each experiment shows its :attr:`Experiment.table_metrics` and every metric
    the paper reports for the row. ``quad-noise`` shows its summaries (how many
    seeds diverged, and which); its per-seed rows are in the JSON only. A value
    that is undefined shows ``-``; a run that diverged shows when; a value the
    paper gives only approximately is marked ``≈``.

    Parameters
    ----------
    rows
        As :func:`rows_to_json`.

    Returns
    -------
    list of tuple of str
        Lines of :data:`TABLE_HEADERS`' columns, in the rows' order.
    """
    groups: dict[tuple[str, str, str], dict[str, ReproRow]] = {}
    for r in rows:
        if r.seed is not None:
            continue
        groups.setdefault((r.experiment, r.case, r.run), {})[r.mode] = r
    lines: list[tuple[str, ...]] = []
    for (exp_name, case, run), by_mode in groups.items():
        pm, fm = by_mode.get(CompareMode.PAPER.value), by_mode.get(CompareMode.FAIR.value)
        exp = EXPERIMENTS.get(exp_name)
        metrics = list(exp.table_metrics) if exp is not None else []
        for r in (pm, fm):
            if r is not None:
                metrics += [k for k in r.paper if k not in metrics]
        for metric in metrics:
            lines.append((exp_name, case, run, _LABELS.get(metric, metric), _cell(pm, metric),
                          _cell(fm, metric), _paper_cell((pm, fm), metric)))
    return lines
