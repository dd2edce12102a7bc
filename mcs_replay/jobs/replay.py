"""The ``replay`` job: a log's setpoints, sampled causally at the plant's rate, drive each run's closed loop.

Application layer (like :mod:`mcs_replay.jobs.filter`): reads the log, builds the runs
from ``--run`` specs (or the paper's two), simulates them as one batch per
comparison mode, scores every run and the recorded response, and writes the
requested outputs.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..exceptions import InputError, McsReplayWarning
from ..frames import Frame, batch_in_frame, describe_frame, model_fields, resolve_frame, to_model
from ..metrics import DEFAULT_DETECTION, StepDetection, score_batch
from ..signals import SignalSpec
from ..sim import CompareMode, Noise, Run, SimBatch
from ..ticks import window_columns
from .preflight import DEFAULT_LIMITS, JobLimits
from .progress import NullProgress, Progress, measured_stage
from .sampling import Sampling, sample_log

__all__ = ["ReplayJob", "ReplayReport", "batch_in_frame", "model_fields", "run_replay_job", "window_columns"]


@dataclass(frozen=True)
class ReplayJob(Sampling):
    """Everything ``mcs-replay replay`` is asked to do (``read``, ``window``: see
    :class:`~.sampling.Sampling`)."""

    log: Path
    """The input log."""
    setpoints: list[SignalSpec]
    """The ``-s`` arguments, named by the plant's axes."""
    plant: str
    """A name from :data:`mcs_replay.sim.registry.PLANTS`."""
    measured: list[SignalSpec] = field(default_factory=list)
    """The ``-m`` arguments: the recorded states, named as the setpoints they follow."""
    setpoint_mode: str | None = None
    """The plant's setpoint mode (quadrotor: ``position``, ``attitude`` or ``rate``); None: the default."""
    frame: Frame | None = None
    """The frame the log's signals are in (:mod:`mcs_replay.frames`): converted into the model's right after
    sampling, and what is written goes back to it. None: from the log
    (:func:`~mcs_replay.frames.default_frame`: a ULog or PX4 topics are NED, else ENU)."""
    kinematics: str | None = None
    """The quadrotor's ``paper`` or ``exact`` attitude kinematics, over the parameter file; None: the
    parameter file's or the registry's default (``exact``)."""
    runs: list[str] = field(default_factory=list)
    """``--run`` specs; empty: the paper's two runs."""
    mode: CompareMode = CompareMode.FAIR
    """How derivatives of the measured state are obtained."""
    noise: Noise = field(default_factory=Noise)
    """Sensor and process noise, and the seed."""
    plant_params: Path | None = None
    """A TOML file of plant parameters."""
    out: Path | None = None
    """``-o``: the augmented MCAP."""
    rrd: Path | None = None
    """``--rrd``: the Rerun recording."""
    table: Path | None = None
    """``--table``: the metrics table (CSV)."""
    step_detection: StepDetection = DEFAULT_DETECTION
    """What counts as a step of a setpoint for the step metrics (``--steps``)."""
    limits: JobLimits = DEFAULT_LIMITS
    """``--force`` and ``--memory-budget``: how big the job may be (:mod:`~.preflight`)."""
    live: str | None = None
    """Stream the recording into a viewer too: ``spawn`` (``--spawn``) or a gRPC address (``--connect``)."""
    plot: Path | None = None
    """``--plot``: a picture (``.png``, ``.svg``, ``.html``)."""


@dataclass(frozen=True, eq=False)
class ReplayReport:
    """What a replay did."""

    batch: SimBatch
    """Every run's response."""
    setpoints: dict[str, np.ndarray]
    """Axis -> shape (n,): the setpoint held at each tick, in the model's frame."""
    measured: dict[str, np.ndarray]
    """Axis -> shape (n,): the recorded state held at each tick (where ``-m`` gave one), in the model's
    frame."""
    rows: list[dict[str, Any]]
    """One per (run or ``recorded``) and axis: ``run``, ``axis``, ``mode``, ``source``
    (``simulated``/``recorded``), ``gains``, the metrics of
    :func:`mcs_replay.metrics.closed_loop_metrics` and ``steps``, the metrics of each step
    (:func:`mcs_replay.metrics.step_metrics`; empty when the setpoint has none)."""
    written: list[Path]
    """The files written."""
    frame: Frame | None = None
    """The log's frame (None: the plant has none). ``batch`` is in the model's frame; the files written are
    in this one (:func:`mcs_replay.frames.from_model`)."""
    frame_reason: str = ""
    """Why that frame (``--frame``, ``a PX4 ULog``, ...)."""


def run_replay_job(job: ReplayJob, *, command_line: Sequence[str] = (),
                   progress: Progress | None = None) -> ReplayReport:
    """Run one ``replay`` job.

    Parameters
    ----------
    job : ReplayJob
        What to do.
    command_line : sequence of str
        Recorded in the outputs.
    progress : Progress, optional
        Told of each stage and of the files written.

    Raises
    ------
    SelectorError
        If a setpoint is not one of the plant's axes.
    """
    from ..sim.registry import apply_kinematics, build_runs, get_plant, load_plant_params

    progress = progress or NullProgress()
    plant = get_plant(job.plant)
    setpoint_mode, axes = plant.resolve_mode(job.setpoint_mode)
    params = apply_kinematics(plant, load_plant_params(plant, job.plant_params), job.kinematics)
    frame_axes = plant.frame_axes(setpoint_mode)  # none for a plant in the log's own frame
    resolve_frame(job.frame, frame_axes, "", (), plant.name)  # a --frame the plant has none for fails early
    runs = build_runs(plant, job.runs)
    from .._hooks import at_stage
    from ..io.probe import probe_log, probe_signals
    from ..io.readers import read_signals

    _check_outputs(job)  # the preflight: every output path, then the job's size, before the log is read
    streams = None  # a PX4 flight's streams, listed once for the stream names and the flight window
    if plant.px4_flight and (not job.setpoints or not job.measured or
                             (job.window.start_s is None and job.window.end_s is None)):
        from ..io.readers import log_info, numeric_fields
        from .flight import LogStreams

        streams = LogStreams(job.log, job.read, numeric_fields(log_info(job.log, job.read)))
    if streams is not None and (not job.setpoints or not job.measured):
        job = _px4_streams(job, axes, streams, progress)
    if not job.setpoints:
        raise InputError(f"the {plant.name} needs setpoints: give -s AXIS=SELECTOR for its axes "
                         f"({', '.join(axes)})", source=str(job.log))
    probe = probe_log(job.log, job.read)
    rate_hz = job.window.rate_hz if job.window.rate_hz is not None else plant.rate_for(params)[0]
    if probe is not None:
        _check_size(job, probe, rate_hz, len(axes), len(runs))
    at_stage("read")
    from ..io.watch import watch_reading

    with watch_reading() as watch:  # how far the reading is: the percent done and the time left on a terminal
        measured_stage(progress, f"reading {job.log}", watch.fraction)
        signals = read_signals(job.log, [*job.setpoints, *job.measured], job.read)
    if streams is not None and job.window.start_s is None and job.window.end_s is None:
        job = _flight_window(job, signals, streams, progress)
    if probe is None:  # ULog, bags, an MCAP without summary: estimated from what was read, before the work
        _check_size(job, probe_signals(signals, len(job.setpoints)), rate_hz, len(axes), len(runs))
    sampled = sample_log(job.log, job.setpoints, job.measured, read=job.read, window=job.window, plant=plant,
                         setpoint_mode=setpoint_mode, note=progress.info, signals=signals, params=params)
    log, grid, named = sampled.log, sampled.grid, sampled.pairs
    frame, frame_reason = resolve_frame(job.frame, frame_axes, log.format.value,
                                        log.selectors(), plant.name)
    setpoints = to_model(sampled.setpoints, frame) if frame is not None else dict(sampled.setpoints)
    measured = to_model(sampled.measured, frame) if frame is not None else dict(sampled.measured)
    rate = sampled.rate.rate_hz
    progress.info(f"{plant.name}: {len(runs)} runs, {len(grid)} ticks at {rate:g} Hz, mode {job.mode.value}")
    if frame is not None:
        progress.info(f"frame: {describe_frame(frame)} ({frame_reason})")
    at_stage("work")
    progress.stage("simulating")
    try:
        batch = plant.simulate(setpoints, grid.h0, runs, mode=job.mode, setpoint_mode=setpoint_mode,
                               params=params, noise=job.noise, t_ns=grid.t_ns)
    except InputError as e:
        raise e.at(source=str(job.log)) from None
    for b in np.flatnonzero(batch.diverged):
        k = int(batch.diverged_at[b])
        t_div = (grid.t_ns[k] - grid.origin_ns) / 1e9
        progress.info(f"run {batch.runs[b].label} diverged at t = {t_div:.3f} s")
    t_s = (grid.t_ns - grid.t_ns[0]) / 1e9
    rows = score_batch(batch, plant, setpoints, measured, t_s, detection=job.step_detection)
    model = model_fields(batch, setpoint_mode, frame)
    if job.plant_params is not None and plant.params_note is not None:  # the twin: which, and how good
        model["plant_params"] = plant.params_note(job.plant_params)
        progress.info(model["plant_params"])
    rows = [{**r, **model} for r in rows]
    from ..io.atomic import output_set
    from ..io.recovery import RECORD_NAME, comment_lines, recovery_record

    record = recovery_record(log)  # what --recover lost, in every output
    written: list[Path] = []
    with output_set():  # every output complete, then renamed together (or none)
        if job.table is not None:
            _write_table(job.table, rows, grid, comments=comment_lines(record))
            at_stage("write")
            written.append(job.table)
        if job.rrd is not None or job.live is not None:
            from ..io.rerun_writer import recording_file

            progress.stage(f"writing {job.rrd or 'to the viewer'}")
            _write_rrd(job.rrd, plant, batch, named, frame, job.log.name,
                       properties={RECORD_NAME: record} if record else None, live=job.live)
            at_stage("write")
            if recording_file(job.rrd) is not None:
                written.append(job.rrd)
        if job.out is not None:
            with watch_reading() as watch:  # an MCAP input is read again, its records passed through
                measured_stage(progress, f"writing {job.out}", watch.fraction)
                _write_mcap(job, sampled, plant, runs, batch, rows, command_line, model, frame_reason)
            at_stage("write")
            written.append(job.out)
        if job.plot is not None:
            progress.stage(f"drawing {job.plot}")
            _write_plot(job.plot, plant, batch, named, frame,
                        f"replay {job.log.name} ({batch.mode.value} mode)")
            at_stage("write")
            written.append(job.plot)
    for p in written:
        progress.info(f"wrote {p}")
    return ReplayReport(batch, setpoints, measured, rows, written, frame, frame_reason)






def _write_mcap(job: ReplayJob, sampled: Any, plant: Any, runs: Sequence[Run], batch: SimBatch,
                rows: list[dict[str, Any]], command_line: Sequence[str], model: dict[str, str],
                frame_reason: str) -> None:
    """The augmented MCAP: the input, each run's generator on the setpoints (as ``filter`` writes
    them) and, per run, its simulated state, reference and commands under ``/mcs_replay/sim/<run>/``,
    all in the log's frame (``model["frame"]``)."""
    import dataclasses
    import json

    from .. import __version__
    from .._resources import data_dir
    from ..io import LogFormat
    from ..io.atomic import atomic_output
    from ..io.mcap_writer import AddedChannel, filter_output_channels, pipeline_metadata, write_augmented_mcap
    from ..pipeline import run_filters

    log, grid = sampled.log, sampled.grid
    # each run's generator on the held setpoints, on the replay's own grid and rate choice (its
    # reason: the plant's control rate, or --rate)
    generators = run_filters(sampled, [replace(r.filter, label=r.label) for r in runs])
    channels = filter_output_channels(generators, logs=[str(job.log)])
    frame = Frame(model["frame"]) if model["frame"] else None
    batch = batch_in_frame(batch, frame)
    frame_text = describe_frame(frame)
    noise = json.dumps({"sensor": job.noise.sensor, "process": job.noise.process, "seed": job.noise.seed})
    for b, run in enumerate(batch.runs):
        meta = {"run": run.label, "plant": plant.name, "mode": batch.mode.value, **model,
                "frame_description": frame_text,
                "filter": run.filter.text or run.filter.name,
                "gains": json.dumps(plant.gains(run), sort_keys=True), "noise": noise,
                "diverged_at_tick": str(int(batch.diverged_at[b]))}
        for kind, fields in plant.channels.items():
            channels.append(AddedChannel(
                topic=f"/mcs_replay/sim/{run.label}/{kind}",
                schema_name=f"mcs_replay.sim.{plant.name}.{kind}",
                schema=(data_dir("schemas") / f"sim_{plant.name}_{kind}.json").read_bytes(), t_ns=grid.t_ns,
                fields=fields, arrays=tuple(batch.signals[f][b] for f in fields),
                metadata={**meta, "kind": kind}))
    metrics = {"plant": plant.name, "mode": batch.mode.value, **model, "frame_description": frame_text,
               "frame_reason": frame_reason,
               "step_detection": json.dumps(dataclasses.asdict(job.step_detection), sort_keys=True),
               "rows": json.dumps(rows, default=float, allow_nan=True).replace("NaN", "null")}
    source, records = [], []
    if log.format in (LogFormat.ULOG, LogFormat.ULOG_CSV):  # the ULog's topics go in as JSON channels
        from ..io.ulog_mcap import ulog_source

        source, records = ulog_source(job.log, recover=job.read.recover)
    elif log.format is LogFormat.ROSBAG:  # the bag's messages go in unchanged (ros1 or cdr)
        from ..io.rosbag_reader import bag_source

        source, records = bag_source(job.log, recover=job.read.recover)
    from ..io.recovery import RECORD_NAME, recovery_record

    record = recovery_record(log)
    if record is not None and log.format is not LogFormat.MCAP:  # an MCAP input's: the writer's own
        records = [*records, (RECORD_NAME, record)]
    with atomic_output(job.out) as tmp:
        write_augmented_mcap(
            tmp, channels, input_path=job.log if log.format is LogFormat.MCAP else None,
            command_line=list(command_line), version=__version__, run_metadata=pipeline_metadata(generators),
            extra_metadata={"input": str(job.log), "input_format": log.format.value, "command": "replay",
                            **model, "frame_description": frame_text},
            extra_records=[("mcs_replay.metrics", metrics), *records], source_channels=source,
            recover=job.read.recover)


def _check_outputs(job: ReplayJob) -> None:
    from ..io.atomic import OutputPath, check_outputs
    from ..io.plot_writer import PLOT_SUFFIXES
    from ..io.rerun_writer import recording_file

    check_outputs([OutputPath(job.table, "--table", (".csv",), "the metrics table"),
                   OutputPath(recording_file(job.rrd), "--rrd", (".rrd",), "the Rerun recording"),
                   OutputPath(job.out, "-o", (".mcap",), "the augmented log"),
                   OutputPath(job.plot, "--plot", PLOT_SUFFIXES, "the plot")], [job.log])


def _px4_streams(job: ReplayJob, axes: Sequence[str], streams: Any, progress: Progress) -> ReplayJob:
    """The job with the rate loop's streams the user left out taken from their PX4 names
    (:data:`~.flight.DEFAULT_SOURCES`): every axis's setpoint when no ``-s`` is given, the measured rate of
    every setpoint axis when no ``-m`` is given."""
    from .flight import choose_source

    setpoints = list(job.setpoints)
    if not setpoints:
        for axis in axes:
            spec = choose_source("setpoint", axis.removesuffix("_rate"), {}, streams, True)
            assert spec is not None
            setpoints.append(replace(spec, name=axis))
    measured = list(job.measured)
    if not measured:
        for sp in setpoints:
            spec = choose_source("measured", sp.name.removesuffix("_rate"), {}, streams, False)
            if spec is not None:
                measured.append(replace(spec, name=sp.name, named=True))
    chosen = [f"{s.name}={s.selector}" for s in (*setpoints, *measured)
              if s not in job.setpoints and s not in job.measured]
    if chosen:
        progress.info(f"streams from their PX4 names: {', '.join(chosen)}")
    return replace(job, setpoints=setpoints, measured=measured)


def _flight_window(job: ReplayJob, signals: Any, streams: Any, progress: Progress) -> ReplayJob:
    """The job with its window set to the flight (first take-off to last landing) when the log shows one;
    else the whole log, and a warning."""
    from .flight import flown_segments

    try:
        segs, reason = flown_segments(streams, signals.start_ns, signals.end_ns)
    except InputError as e:
        warnings.warn(McsReplayWarning(f"{job.log}: no flight found ({e.message}): the whole log is "
                                       "replayed; --start/--end choose a part"), stacklevel=2)
        return job
    a, b = (segs[0][0] - signals.start_ns) / 1e9, (segs[-1][1] - signals.start_ns) / 1e9
    progress.info(f"replaying the flight, {a:.2f}–{b:.2f} s ({reason}); --start/--end choose another part")
    return replace(job, window=replace(job.window, start_s=a, end_s=b))


def _check_size(job: ReplayJob, probe: Any, rate_hz: float, axes: int, runs: int) -> None:
    from ..io.rerun_writer import recording_file
    from .preflight import check_job_size

    try:
        size = job.log.stat().st_size if job.log.is_file() else 0
    except OSError:
        size = 0
    check_job_size(probe, rate_hz=rate_hz, start_s=job.window.start_s, end_s=job.window.end_s, signals=axes,
                   generators=runs, runs=runs,
                   outputs=[p for p in (job.table, recording_file(job.rrd), job.out) if p],
                   input_bytes=size, limits=job.limits, source=str(job.log))


def _write_table(path: Path, rows: list[dict[str, Any]], grid: Any = None, *,
                 comments: Sequence[str] = ()) -> None:
    import json

    from ..io.table_writer import write_table

    window = window_columns(grid) if grid is not None else {}
    write_table(path, [{**r, "gains": json.dumps(r["gains"], sort_keys=True),
                        "steps": json.dumps(r.get("steps", []), default=float).replace("NaN", "null"),
                        "undefined": json.dumps(r.get("undefined", {}), sort_keys=True), **window}
                       for r in rows], comments=comments)


_RUN_COLORS = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
               (140, 86, 75), (227, 119, 194), (188, 189, 34), (23, 190, 207)]


def _write_rrd(path: Path | None, plant: Any, batch: SimBatch, named: dict, frame: Frame | None, name: str,
               properties: dict[str, Any] | None = None, live: str | None = None) -> None:
    """The plots in the log's frame (beside the recorded signals); the 3-D view in the model's (z up)."""
    from ..io.rerun_writer import (
        Body3D,
        Panel,
        PanelGroup,
        Series,
        is_relative_clock,
        recording_target,
        write_recording,
    )

    model_batch, batch = batch, batch_in_frame(batch, frame)
    in_frame = f", {frame.value} frame" if frame is not None else ""
    series, groups = [], []
    t = batch.t_ns
    for axis, pair in named.items():
        paths = []
        sp = pair.setpoint
        series.append(Series(f"{axis}/setpoint", "setpoint", sp.t_ns, sp.values, (150, 150, 150), step=True))
        paths.append(f"{axis}/setpoint")
        if pair.measured is not None:
            m = pair.measured
            series.append(Series(f"{axis}/recorded", "recorded", m.t_ns, m.values, (230, 170, 0)))
            paths.append(f"{axis}/recorded")
        for b, run in enumerate(batch.runs):
            color = _RUN_COLORS[b % len(_RUN_COLORS)]
            sig = batch.run(b)
            p = f"sim/{run.label}/{axis}"
            series.append(Series(p, run.label, t, sig[plant.response(axis)], color))
            paths.append(p)
        groups.append(PanelGroup(axis, (Panel(f"{axis}: setpoint, recorded and simulated "
                                              f"({batch.mode.value} mode{in_frame})", tuple(paths)),)))
    cmd_panels = []
    for cmd in plant.commands[:4]:
        cmd_paths = []
        for b, run in enumerate(batch.runs):
            p = f"sim/{run.label}/command/{cmd}"
            series.append(Series(p, run.label, t, batch.signals[cmd][b], _RUN_COLORS[b % len(_RUN_COLORS)]))
            cmd_paths.append(p)
        cmd_panels.append(Panel(f"command {cmd}", tuple(cmd_paths)))
    groups.append(PanelGroup("commands", tuple(cmd_panels)))
    bodies = []
    if {"x", "y", "z", "roll", "pitch", "yaw"} <= set(model_batch.signals):
        for b, run in enumerate(model_batch.runs):
            sig = model_batch.run(b)
            pos = np.stack([sig["x"], sig["y"], sig["z"]], axis=1)
            bodies.append(Body3D(f"world/{run.label}", run.label, t, pos,
                                 Body3D.quaternion_of(sig["roll"], sig["pitch"], sig["yaw"]),
                                 _RUN_COLORS[b % len(_RUN_COLORS)]))
        # first where the runs fly a path; in rate mode x, y, z are not controlled (the body drifts at hover
        # thrust), so the rate plots come first and the 3-D view says so
        rate_mode = batch.model.get("setpoint_mode") == "rate"
        view = PanelGroup("3-D", (Panel("trajectory and body of every run (the model's frame: z up, FLU body"
                                        + ("; rate mode: position not controlled" if rate_mode else "") + ")",
                                        tuple(bd.path for bd in bodies), kind="3d"),))
        groups.insert(len(groups) if rate_mode else 0, view)
    kw = {"bodies": bodies, "recording_name": f"replay {name} ({batch.mode.value} mode{in_frame})",
          "properties": properties, "duration": is_relative_clock(int(t[0]) if len(t) else 0), "live": live}
    with recording_target(path) as target:  # a file of the output set, stdout, or a viewer only
        write_recording(target, series, groups, **kw)


def _write_plot(path: Path, plant: Any, batch: SimBatch, named: dict, frame: Frame | None,
                title: str) -> None:
    """Per axis: the setpoint, the recorded state and every run's response, in the log's frame."""
    from ..io.atomic import atomic_output
    from ..io.plot_writer import Line, PlotPanel, write_plot

    batch = batch_in_frame(batch, frame)
    t0 = int(batch.t_ns[0]) if len(batch.t_ns) else 0
    t = (np.asarray(batch.t_ns) - t0) / 1e9
    panels = []
    for axis, pair in named.items():
        sp = pair.setpoint
        lines = [Line("setpoint", (np.asarray(sp.t_ns) - t0) / 1e9, sp.values, (150, 150, 150), step=True)]
        if pair.measured is not None:
            m = pair.measured
            lines.append(Line("recorded", (np.asarray(m.t_ns) - t0) / 1e9, m.values, (230, 170, 0),
                              dashed=True))
        for b, run in enumerate(batch.runs):
            lines.append(Line(run.label, t, batch.run(b)[plant.response(axis)],
                              _RUN_COLORS[b % len(_RUN_COLORS)]))
        where = f", {frame.value} frame" if frame is not None else ""
        panels.append(PlotPanel(f"{axis}: setpoint, recorded and simulated ({batch.mode.value} mode{where})",
                                f"{axis} [{_unit(axis)}]", lines))
    with atomic_output(path) as tmp:
        write_plot(tmp, panels, title=title, suffix=path.suffix)


def _unit(axis: str) -> str:
    """The unit of a plant axis: rad for angles, rad/s for rates, m for positions."""
    if axis.endswith("_rate"):
        return "rad/s"
    return "m" if axis in ("x", "y", "z") else "rad"
