"""The ``fit --plant quadrotor-rate`` job: identify a multicopter's rate-loop twin from its PX4 log.

Reads, per axis, the rate setpoint, the measured body rate and (where the log
has it) the torque command, by PX4's topic names unless ``-s/-m/-u`` say
otherwise (:data:`DEFAULT_SOURCES`, the first the log has); the controller's
gains from the log's parameters (:func:`~mcs_replay.controllers.px4_rate.gains_from_px4`,
``--params FILE`` over them); finds the segments flown (:func:`flown_segments`);
fits each axis's plant terms on the first part of the flown time and
validates them on the rest (:func:`mcs_replay.identify.identify_axis`); and
writes the twin (TOML, loaded by ``--plant-params``), a JSON report and a
Rerun recording of the held-out part.

Every figure is in the log's body frame (PX4: FRD), rad/s.
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..exceptions import InputError, McsReplayWarning, SpecError
from ..identify import AxisData, AxisFit, identify_axis, simulate_axis
from ..plants.rate_twin import AXES, PLANT_TERMS, RateTwinParams
from ..signals import SignalSpec
from .flight import (
    DEFAULT_SOURCES,
    MIN_SEGMENT_S,
    LogStreams,
    choose_source,
    covered_segments,
    flown_segments,
    motors_off,
)
from .progress import NullProgress, Progress
from .sampling import Sampling

__all__ = ["DEFAULT_SOURCES", "MIN_SEGMENT_S", "TwinFit", "TwinFitJob", "run_twin_fit_job", "twin_json",
           "twin_toml"]




@dataclass(frozen=True)
class TwinFitJob(Sampling):
    """Everything ``mcs-replay fit --plant quadrotor-rate`` is asked to do."""

    log: Path
    """The PX4 log (ULog, ulog2csv folder, or any log with ``-s/-m`` given)."""
    axes: tuple[str, ...] = AXES
    """The axes to fit."""
    setpoints: dict[str, SignalSpec] = field(default_factory=dict)
    """Axis -> the rate setpoint selector, over :data:`DEFAULT_SOURCES`."""
    measured: dict[str, SignalSpec] = field(default_factory=dict)
    """Axis -> the measured rate selector."""
    commands: dict[str, SignalSpec] = field(default_factory=dict)
    """Axis -> the torque command selector."""
    holdout: float = 0.3
    """The fraction of the flown time held out for validation (the last part)."""
    px4_params: Path | None = None
    """``--params``: a PX4 parameter file (``ulog_params`` output) over the log's parameters."""
    plant_params: Path | None = None
    """A twin TOML: the start of the plant terms and any gains the log lacks."""
    out: Path | None = None
    """``-o``: the twin (TOML)."""
    json_out: Path | None = None
    """``--json``: the report."""
    rrd: Path | None = None
    """``--rrd``: recorded vs twin rate and command on the held-out part."""


@dataclass(frozen=True, eq=False)
class TwinFit:
    """What a twin fit found."""

    params: RateTwinParams
    """The twin: fitted plant terms, the log's gains."""
    axes: tuple[AxisFit, ...]
    """Per axis: the fit and its validation."""
    sources: dict[str, str]
    """Field of :attr:`params` -> where its value came from."""
    streams: dict[str, dict[str, str]]
    """Axis -> ``setpoint``/``measured``/``command`` -> the selector read (``command`` absent: none)."""
    segments_s: tuple[tuple[float, float], ...]
    """The flown segments used, s from the log's start."""
    segment_reason: str
    """How they were found."""
    split_s: float
    """Held-out from this time on, s from the log's start."""
    rate_hz: float
    """The controller's tick rate the twin was fitted at."""
    rate_reason: str
    """Why that rate."""
    notes: list[str] = field(default_factory=list)
    """Firmware behaviour not modelled for these parameters, and other caveats."""
    data: dict[str, AxisData] = field(default_factory=dict)
    """The streams each axis was fitted on (for the recording)."""
    start_ns: int = 0
    """The log's start, ns on its clock (every time above counts from it)."""
    log_problems: list[str] = field(default_factory=list)
    """Why no axis can fit, found in the log itself (the motors not running)."""

    @property
    def problems(self) -> list[str]:
        """The log's problems, then every axis's."""
        return [*self.log_problems, *(p for a in self.axes for p in a.problems)]


def _control_rate(window_rate: float | None, params: Mapping[str, float], legacy: bool) -> tuple[float, str]:
    if window_rate is not None:
        return float(window_rate), "--rate"
    if not legacy and "IMU_GYRO_RATEMAX" in params and float(params["IMU_GYRO_RATEMAX"]) > 0:
        return (float(params["IMU_GYRO_RATEMAX"]),
                "IMU_GYRO_RATEMAX (the rate controller runs at the gyro rate)")
    return 250.0, "250 Hz (PX4's rate loop on the boards of the legacy firmware; --rate to change)"


def run_twin_fit_job(job: TwinFitJob, *, progress: Progress | None = None) -> TwinFit:
    """Run one twin fit: read, find the flight, fit every axis, validate, write.

    Parameters
    ----------
    job : TwinFitJob
        What to do.
    progress : Progress, optional
        Told of each stage and of the files written.

    Returns
    -------
    TwinFit
        The twin and its validation.

    Raises
    ------
    InputError
        If a stream is missing, the log holds no flight, or too little of it to fit and validate.
    """
    from ..controllers.px4_rate import gains_from_px4
    from ..io.atomic import OutputPath, atomic_output, check_outputs
    from ..io.readers import log_info, numeric_fields, read_log_params, read_signals
    from ..sim.registry import get_plant, load_plant_params

    progress = progress or NullProgress()
    for a in job.axes:
        if a not in AXES:
            raise SpecError(f"unknown axis {a!r} (axes: {', '.join(AXES)})", where="--axes")
    if not (0.05 <= job.holdout <= 0.9):
        raise SpecError(f"the held-out fraction must be within 0.05 and 0.9, got {job.holdout!r}",
                        where="--holdout")
    check_outputs([OutputPath(job.out, "-o", (".toml",), "the twin"),
                   OutputPath(job.json_out, "--json", (".json",), "the report"),
                   OutputPath(job.rrd, "--rrd", (".rrd",), "the Rerun recording")], [job.log])
    plant = get_plant("quadrotor-rate")
    base: RateTwinParams = load_plant_params(plant, job.plant_params)
    progress.stage(f"reading {job.log}")
    try:
        px4 = dict(read_log_params(job.log))
    except InputError:
        px4 = {}
    if job.px4_params is not None:
        px4.update(read_log_params(job.px4_params))
    psource = "the log" if job.px4_params is None else f"the log and {job.px4_params.name}"
    gain_fields, sources, notes = gains_from_px4(px4, tuple(job.axes), source=psource)
    if not any(k in px4 for k in ("MC_ROLLRATE_P", "MC_PITCHRATE_P", "MC_YAWRATE_P")):
        notes.append("the log has no rate-controller gains (MC_*RATE_P): the gains are "
                     + ("the parameter file's" if job.plant_params else "PX4's defaults")
                     + "; --params FILE to give them")
    legacy = gain_fields.get("controller") == "px4-legacy"
    rate, rate_reason = _control_rate(job.window.rate_hz, px4, legacy)
    base = replace(base, **gain_fields, control_rate=rate)
    log_streams = LogStreams(job.log, job.read, numeric_fields(log_info(job.log, job.read)))
    streams: dict[str, dict[str, SignalSpec]] = {}
    for a in job.axes:
        s = choose_source("setpoint", a, job.setpoints, log_streams, True)
        m = choose_source("measured", a, job.measured, log_streams, True)
        c = choose_source("command", a, job.commands, log_streams, False)
        streams[a] = {"setpoint": s, "measured": m, **({"command": c} if c is not None else {})}
    specs = [spec for a in job.axes for spec in streams[a].values()]
    log = read_signals(job.log, specs, job.read)
    sig = dict(zip((f"{a}/{k}" for a in job.axes for k in streams[a]), log.signals, strict=True))
    start_ns = log.start_ns + (0 if job.window.start_s is None else int(job.window.start_s * 1e9))
    end_ns = log.end_ns if job.window.end_s is None else log.start_ns + int(job.window.end_s * 1e9)
    if job.window.start_s is not None or job.window.end_s is not None:
        segs = [(start_ns, end_ns)]
        seg_reason = "--start/--end"
    else:
        segs, seg_reason = flown_segments(log_streams, start_ns, end_ns)
    flown_s = ", ".join(f"{(a - log.start_ns) / 1e9:.2f}–{(b - log.start_ns) / 1e9:.2f} s" for a, b in segs)
    segs, cut_notes = covered_segments(
        segs, {spec.text or spec.selector: v for spec, v in zip(specs, log.signals, strict=True)},
        log.start_ns, min_s=0.0 if seg_reason == "--start/--end" else MIN_SEGMENT_S)
    if not segs:
        raise InputError(f"no part of the flight ({flown_s}, {seg_reason}) long enough to fit where every "
                         f"stream has samples ({'; '.join(cut_notes)}); give --start/--end to choose a part "
                         "by hand", source=str(job.log))
    notes.extend(cut_notes)
    h0 = 1.0 / rate
    step_ns = round(h0 * 1e9)
    # the last tick at or after b
    t_list = [np.arange(a, b + step_ns, step_ns, dtype=np.int64) for a, b in segs]
    t_ns = np.concatenate(t_list)
    bounds = np.cumsum([0] + [len(t) for t in t_list])
    seg_idx = tuple((int(bounds[i]), int(bounds[i + 1])) for i in range(len(segs))
                    if bounds[i + 1] - bounds[i] > 2)
    flown = sum(b - a for a, b in segs)
    # the split: the first (1 - holdout) of the flown time is fitted
    target = (1.0 - job.holdout) * flown
    acc = 0
    split_ns = segs[-1][1]
    for a, b in segs:
        if acc + (b - a) >= target:
            split_ns = a + int(target - acc)
            break
        acc += b - a
    to_s = lambda t: (np.asarray(t, dtype=np.int64) - log.start_ns) / 1e9  # noqa: E731
    t_s = to_s(t_ns)
    off = motors_off(log_streams, segs)
    progress.info(f"flown: {', '.join(f'{to_s(a):.1f}–{to_s(b):.1f} s' for a, b in segs)} ({seg_reason}); "
                  f"held out from {to_s(split_ns):.1f} s; controller at {rate:g} Hz ({rate_reason})")
    data: dict[str, AxisData] = {}
    for a in job.axes:
        sp, ms = sig[f"{a}/setpoint"], sig[f"{a}/measured"]
        if not len(sp) or not len(ms):
            raise InputError(f"the {a} setpoint or rate has no samples", source=str(job.log))
        i = np.searchsorted(sp.t_ns, t_ns, side="right") - 1
        held = sp.values[np.clip(i, 0, len(sp) - 1)]
        held = np.where(i >= 0, held, sp.values[0])
        inside = np.zeros(len(ms), dtype=bool)
        for s0, s1 in segs:
            inside |= (ms.t_ns >= s0) & (ms.t_ns <= s1)
        cmd = sig.get(f"{a}/command")
        c_t = c_v = None
        if cmd is not None and len(cmd):
            cin = np.zeros(len(cmd), dtype=bool)
            for s0, s1 in segs:
                cin |= (cmd.t_ns >= s0) & (cmd.t_ns <= s1)
            c_t, c_v = to_s(cmd.t_ns[cin]), cmd.values[cin]
        data[a] = AxisData(a, t_s, held, to_s(ms.t_ns[inside]), ms.values[inside], seg_idx,
                           float(to_s(split_ns)), c_t, c_v)
    progress.stage("fitting")
    fits = []
    params = base
    for a in job.axes:
        progress.info(f"fitting {a}: {len(data[a].rate)} rate samples"
                      + (f", {len(data[a].command)} command samples" if data[a].command is not None
                         else ", no command"))
        try:
            f = identify_axis(data[a], h0, params)
        except InputError as e:
            raise e.at(source=str(job.log)) from None
        fits.append(f)
        params = replace(params, **{f"{a}_{t}": f.params[t] for t in PLANT_TERMS})
        sources.update({f"{a}_{t}": "fitted" for t in PLANT_TERMS})
    sources["control_rate"] = rate_reason
    result = TwinFit(params=params, axes=tuple(fits), sources=sources,
                     streams={a: {k: v.text or v.selector for k, v in streams[a].items()} for a in job.axes},
                     segments_s=tuple((float(to_s(a)), float(to_s(b))) for a, b in segs),
                     segment_reason=seg_reason, split_s=float(to_s(split_ns)), rate_hz=rate,
                     rate_reason=rate_reason, notes=notes, data=data, start_ns=log.start_ns,
                     log_problems=[off] if off else [])
    for note in notes:
        warnings.warn(McsReplayWarning(f"{job.log}: {note}"), stacklevel=2)
    for problem in result.problems:
        warnings.warn(McsReplayWarning(f"poor fit of {job.log}: {problem}"), stacklevel=2)
    writes = []
    if job.out is not None:
        writes.append((job.out, lambda p: p.write_text(twin_toml(result, source=job.log.name))))
    if job.json_out is not None:
        writes.append((job.json_out, lambda p: p.write_text(twin_json(result, source=job.log.name))))
    if job.rrd is not None:
        writes.append((job.rrd, lambda p: _write_rrd(p, result, h0, job.log.name)))
    _write_all(writes, atomic_output)
    for p, _ in writes:
        progress.info(f"wrote {p}")
    return result


def _write_all(writes: Sequence[tuple[Path, Any]], atomic_output: Any) -> None:
    """Write every output to its temporary; rename them only when all are complete."""
    from contextlib import ExitStack

    with ExitStack() as stack:
        for path, write in writes:
            tmp = stack.enter_context(atomic_output(path))
            write(tmp)


def _num(v: float) -> str:
    return repr(float(v)) if math.isfinite(v) else "nan"


def twin_toml(result: TwinFit, source: str = "") -> str:
    """The twin as a TOML file that ``--plant-params`` loads: ``[quadrotor-rate]`` with every parameter,
    ``[validation.AXIS]`` with the held-out figures, ``[sources]`` with where each value came from.

    Parameters
    ----------
    result : TwinFit
        The fit.
    source : str
        The log's name, in the header.

    Returns
    -------
    str
        The file's text.
    """
    from .. import __version__

    lines = [f"# rate-loop twin fitted by mcs-replay {__version__} fit --plant quadrotor-rate"
             + (f" to {source}" if source else ""),
             f"# flown segments ({result.segment_reason}): "
             + ", ".join(f"{a:.2f}-{b:.2f} s" for a, b in result.segments_s)
             + f"; held out from {result.split_s:.2f} s; body frame of the log (PX4: FRD), SI units"]
    lines += [f"# POOR FIT: {p}" for p in result.problems]
    lines += [f"# NOTE: {n}" for n in result.notes]
    lines += ["", "[quadrotor-rate]"]
    fit = {f"{a.axis}_{t}": a for a in result.axes for t in PLANT_TERMS}
    for name, value in result.params.to_dict().items():
        line = f"{name} = {json.dumps(value) if isinstance(value, str) else _num(value)}"
        if name in fit:
            a = fit[name]
            term = name.split("_", 1)[1]
            se = a.stderr.get(term, float("nan"))
            note = a.stderr_notes.get(term)
            line += f"  # fitted ± {'unavailable (' + note + ')' if note else f'{se:.3g}'}"
        lines.append(line)
    for a in result.axes:
        lines += ["", f"[validation.{a.axis}]",
                  f"r2_holdout = {_num(a.r2_holdout)}", f"nrmse_holdout = {_num(a.nrmse_holdout)}",
                  f"r2_fit = {_num(a.r2_fit)}", f"baseline_r2_holdout = {_num(a.baseline_r2_holdout)}",
                  f"baseline_nrmse_holdout = {_num(a.baseline_nrmse_holdout)}",
                  f"baseline_delay_s = {_num(a.baseline_delay_s)}",
                  f"beats_baseline = {'true' if a.beats_baseline else 'false'}",
                  f"n_fit = {a.n_fit}", f"n_holdout = {a.n_holdout}",
                  f"command_used = {'true' if a.command_used else 'false'}"]
    lines += ["", "[sources]"]
    lines += [f"{k} = {json.dumps(v)}" for k, v in result.sources.items()]
    return "\n".join(lines) + "\n"


def twin_json(result: TwinFit, source: str = "") -> str:
    """The report as JSON: ``{"log", "segments_s", "split_s", "rate_hz", "axes": [...]}`` with one object
    per axis ``{"axis", "r2_holdout", "nrmse_holdout", "baseline_r2_holdout", "baseline_delay_s",
    "beats_baseline", "params", ...}`` (non-finite figures as null).

    Parameters
    ----------
    result : TwinFit
        The fit.
    source : str
        The log's name.

    Returns
    -------
    str
        The JSON text.
    """
    def num(v: float) -> float | None:
        return float(v) if math.isfinite(v) else None

    axes = []
    for a in result.axes:
        axes.append({"axis": a.axis, "r2_holdout": num(a.r2_holdout), "nrmse_holdout": num(a.nrmse_holdout),
                     "baseline_r2_holdout": num(a.baseline_r2_holdout),
                     "baseline_nrmse_holdout": num(a.baseline_nrmse_holdout),
                     "baseline_delay_s": num(a.baseline_delay_s), "beats_baseline": a.beats_baseline,
                     "r2_fit": num(a.r2_fit), "command_used": a.command_used,
                     "command_r2_holdout": num(a.command_r2_holdout),
                     "params": {t: num(v) for t, v in a.params.items()},
                     "stderr": {t: num(v) for t, v in a.stderr.items()},
                     "streams": result.streams.get(a.axis, {}), "problems": a.problems})
    return json.dumps({"log": source, "frame": "body frame of the log (PX4: FRD)",
                       "segments_s": [list(s) for s in result.segments_s],
                       "segment_reason": result.segment_reason, "split_s": result.split_s,
                       "rate_hz": result.rate_hz, "controller": result.params.controller,
                       "notes": result.notes, "problems": result.log_problems, "axes": axes},
                      indent=2) + "\n"


def _write_rrd(path: Path, result: TwinFit, h0: float, name: str) -> None:
    from ..io.rerun_writer import write_twin_rrd

    series: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]] = {}
    for a in result.axes:
        d = result.data[a.axis]
        r, u = simulate_axis(d, result.params, h0)
        hold = d.rate_t >= d.split_s
        s = {"recorded rate": (d.rate_t[hold], d.rate[hold]), "twin rate": (d.rate_t[hold], r[hold])}
        ht = d.t_s >= d.split_s
        s["setpoint"] = (d.t_s[ht], d.setpoint[ht])
        if d.command is not None and d.command_t is not None and u is not None:
            ch = d.command_t >= d.split_s
            s["recorded command"] = (d.command_t[ch], d.command[ch])
            s["twin command"] = (d.command_t[ch], u[ch])
        series[a.axis] = s
    write_twin_rrd(path, series, title=f"twin of {name}: held-out part", start_ns=result.start_ns)
