"""The ``filter`` job from a log to its outputs: read, pair, run the pipeline, write.

This is the application layer between the CLI and the core; ``demo`` and the
tests call it directly.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from .. import __version__
from ..exceptions import InputError
from ..io import LogFormat, LogSignals
from ..pipeline import PipelineResult, run_filters
from ..signals import SignalSpec
from ..spec import FilterSpec
from .preflight import DEFAULT_LIMITS, JobLimits
from .progress import NullProgress, Progress, UnitCounter, measured_stage
from .sampling import Sampling, sample_log

__all__ = ["FilterJob", "FilterReport", "run_filter_job"]



@dataclass(frozen=True)
class FilterJob(Sampling):
    """Everything ``mcs-replay filter`` is asked to do (``read``, ``window``: see
    :class:`~.sampling.Sampling`)."""

    log: Path
    """The input log."""
    setpoints: list[SignalSpec]
    """The ``-s`` arguments: the setpoints."""
    filters: list[FilterSpec]
    """The ``-f`` arguments."""
    measured: list[SignalSpec] = field(default_factory=list)
    """The ``-m`` arguments: the measured states, paired with the setpoints by name."""
    out: Path | None = None
    """``-o``: ``.mcap`` or ``.csv``."""
    rrd: Path | None = None
    """``--rrd``."""
    limits: JobLimits = DEFAULT_LIMITS
    """``--force`` and ``--memory-budget``: how big the job may be (:mod:`~.preflight`)."""
    live: str | None = None
    """Stream the recording into a viewer too: ``spawn`` (``--spawn``) or a gRPC address (``--connect``)."""
    plot: Path | None = None
    """``--plot``: a picture (``.png``, ``.svg``, ``.html``)."""


@dataclass(frozen=True)
class FilterReport:
    """What a job did."""

    result: PipelineResult
    """The pipeline's output."""
    log: LogSignals
    """What was read."""
    written: list[Path]
    """The files written, in order."""




def _check_outputs(job: FilterJob) -> None:
    from ..io.atomic import OutputPath, check_outputs
    from ..io.plot_writer import PLOT_SUFFIXES
    from ..io.rerun_writer import recording_file

    check_outputs([OutputPath(job.out, "-o", (".mcap", ".csv")),
                   OutputPath(recording_file(job.rrd), "--rrd", (".rrd",), "the Rerun recording"),
                   OutputPath(job.plot, "--plot", PLOT_SUFFIXES, "the plot")], [job.log])


def _check_size(job: FilterJob, probe: object, progress: Progress) -> None:
    from ..io.rerun_writer import recording_file
    from .preflight import check_job_size

    outputs = [p for p in (job.out, recording_file(job.rrd)) if p is not None]
    try:
        size = job.log.stat().st_size if job.log.is_file() else 0
    except OSError:
        size = 0
    check_job_size(probe, rate_hz=job.window.rate_hz, start_s=job.window.start_s,  # type: ignore[arg-type]
                   end_s=job.window.end_s, signals=len(job.setpoints), generators=len(job.filters),
                   outputs=outputs, input_bytes=size, limits=job.limits, source=str(job.log))


def run_filter_job(job: FilterJob, *, command_line: Sequence[str] = (),
                   progress: Progress | None = None) -> FilterReport:
    """Run one ``filter`` job: read the log, run the pipeline, write every requested output.

    Parameters
    ----------
    job : FilterJob
        What to do.
    command_line : sequence of str
        Recorded in the MCAP output's ``mcs_replay`` metadata.
    progress : Progress, optional
        Told of each stage and of the rate chosen, notes and files written.

    Returns
    -------
    FilterReport
        The result and the files written.
    """
    from .._hooks import at_stage
    from ..io.probe import probe_log, probe_signals
    from ..io.readers import read_signals
    from ..io.watch import watch_reading

    progress = progress or NullProgress()
    say = progress.stage
    _check_outputs(job)  # the preflight: every output path, then the job's size, before the log is read
    probe = probe_log(job.log, job.read)
    if probe is not None:
        _check_size(job, probe, progress)
    at_stage("read")
    with watch_reading() as watch:  # how far the reading is: the percent done and the time left on a terminal
        measured_stage(progress, f"reading {job.log}", watch.fraction)
        signals = read_signals(job.log, [*job.setpoints, *job.measured], job.read)
    if probe is None:  # ULog, bags, an MCAP without summary: estimated from what was read, before the work
        _check_size(job, probe_signals(signals, len(job.setpoints)), progress)
    sampled = sample_log(job.log, job.setpoints, job.measured, read=job.read, window=job.window, min_ticks=1,
                         signals=signals)
    log = sampled.log
    at_stage("work")
    counter = UnitCounter()
    measured_stage(progress, "filtering", counter.fraction)
    try:
        result = run_filters(sampled, job.filters, done=counter)
    except InputError as e:
        raise e.at(source=str(job.log)) from None
    for note in log.notes:
        progress.info(note)
    progress.info(f"rate: {result.rate.rate_hz:g} Hz ({result.rate.reason}); {len(result.grid)} ticks")
    from ..io.atomic import output_set

    written: list[Path] = []
    with output_set() as outputs:  # every output complete, then renamed together (or none)
        if job.out is not None:
            with outputs.file(job.out) as tmp, watch_reading() as watch:  # an MCAP input is read again
                measured_stage(progress, f"writing {job.out}", watch.fraction)
                _write_out(job, log, result, command_line, tmp)
                at_stage("write")
            written.append(job.out)
        if job.rrd is not None or job.live is not None:
            say(f"writing {job.rrd or 'to the viewer'}")
            from ..io.recovery import RECORD_NAME, recovery_record
            from ..io.rerun_writer import recording_file, recording_target, write_rrd

            record = recovery_record(log)
            with recording_target(job.rrd) as target:  # a file of the set, stdout, or a viewer only
                write_rrd(target, result, recording_name=job.log.name, live=job.live,
                          properties={RECORD_NAME: record} if record else None)
                at_stage("write")
            if recording_file(job.rrd) is not None:
                written.append(job.rrd)  # type: ignore[arg-type]
        if job.plot is not None:
            say(f"drawing {job.plot}")
            from ..io.plot_writer import write_plot

            with outputs.file(job.plot) as tmp:
                write_plot(tmp, _plot_panels(result), title=f"{job.log.name}: {len(result.grid)} ticks at "
                           f"{result.rate.rate_hz:g} Hz", suffix=job.plot.suffix)
                at_stage("write")
            written.append(job.plot)
    for p in written:
        progress.info(f"wrote {p}")
    return FilterReport(result, log, written)


def _plot_panels(result: PipelineResult) -> list:
    """Per signal: the setpoint, the measured state and every generator's q; then every generator's q̇."""
    import numpy as np

    from ..io.plot_writer import Line, PlotPanel
    from ..io.rerun_writer import FILTER_COLORS, MEASURED_COLOR, SETPOINT_COLOR

    t = (np.asarray(result.grid.t_ns) - result.grid.origin_ns) / 1e9
    panels = []
    for s in result.signals:
        lines = [Line("setpoint (held)", t, s.x, SETPOINT_COLOR, step=True)]
        if s.measured is not None:
            lines.append(Line("measured", t, s.measured, MEASURED_COLOR, dashed=True))
        colors = [FILTER_COLORS[k % len(FILTER_COLORS)] for k in range(len(s.runs))]
        lines += [Line(f"{r.label} q", t, r.output.q, c) for r, c in zip(s.runs, colors, strict=True)]
        panels.append(PlotPanel(f"{s.name}: setpoint and every generator's reference q",
                                f"{s.name} [its unit]", lines))
        rates = [Line(f"{r.label} q̇", t, r.output.qd, c) for r, c in zip(s.runs, colors, strict=True)]
        panels.append(PlotPanel(f"{s.name}: the references' rate q̇", f"{s.name} rate [its unit/s]", rates))
    return panels


def _write_out(job: FilterJob, log: LogSignals, result: PipelineResult,
               command_line: Sequence[str], tmp: Path) -> None:
    from ..io.recovery import RECORD_NAME, comment_lines, recovery_record

    assert job.out is not None
    record = recovery_record(log)  # what --recover lost, in every output (an MCAP input's: the writer's own)
    if job.out.suffix.lower() == ".csv":
        from ..io.csv_writer import write_csv

        write_csv(tmp, result, comments=comment_lines(record))
    else:
        from ..io.mcap_writer import write_augmented_mcap

        source, records = [], []
        if log.format in (LogFormat.ULOG, LogFormat.ULOG_CSV):  # the ULog's topics go in as JSON channels
            from ..io.ulog_mcap import ulog_source

            source, records = ulog_source(job.log, recover=job.read.recover)
        elif log.format is LogFormat.ROSBAG:  # the bag's messages go in unchanged (ros1 or cdr)
            from ..io.rosbag_reader import bag_source

            source, records = bag_source(job.log, recover=job.read.recover)
        if record is not None and log.format is not LogFormat.MCAP:
            records = [*records, (RECORD_NAME, record)]
        write_augmented_mcap(
            tmp, result, input_path=job.log if log.format is LogFormat.MCAP else None,
            command_line=list(command_line), version=__version__,
            extra_metadata={"input": str(job.log), "input_format": log.format.value,
                            "time_source": job.read.time_source.value},
            extra_records=records, source_channels=source, recover=job.read.recover)
