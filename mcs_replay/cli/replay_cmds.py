"""The closed-loop commands: ``replay`` and ``reproduce``."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from ..io import ReadOptions
from ..jobs.preflight import DEFAULT_LIMITS, JobLimits
from ..ticks import Window
from .app import State, app
from .common import (
    CompareOpt,
    ConnectOpt,
    FrameOpt,
    KinematicsOpt,
    LogArg,
    MeasuredOpt,
    NoiseOpt,
    PlantOpt,
    PlantParamsOpt,
    PlotOpt,
    QuietOpt,
    ReplaySetpointOpt,
    SeedOpt,
    SetpointModeOpt,
    SpawnOpt,
    Stages,
    StepsOpt,
    compare_mode,
    console,
    fmt,
    live_target,
    signal_specs,
    step_detection,
    take_stdout,
    undefined_cell,
)
from .config import log_command

if TYPE_CHECKING:
    from ..metrics import StepDetection

__all__ = ["replay", "reproduce"]


@log_command()
def replay(
    log: LogArg,
    plant: PlantOpt,
    read: ReadOptions,
    window: Window,
    setpoint: ReplaySetpointOpt = None,
    measured: MeasuredOpt = None,
    setpoint_mode: SetpointModeOpt = None,
    frame: FrameOpt = None,
    kinematics: KinematicsOpt = None,
    runs: Annotated[list[str] | None, typer.Option(
        "--run", metavar="FILTER[:params,gains]", show_default="the paper's two runs",
        help="A reference generator plus gains, e.g. mcs:ratio=0.1,kp=45,ki=4.5,kd=20 "
        "(helicopter: kp, ki, kd; "
        "quadrotor: kp_att, kd_att, kp_xy, kd_xy, kp_z, kd_z, per-axis kp_roll …, tilt_max; outer_<param> "
        "sets the position loop's generator). Default: the paper's two runs.")] = None,
    compare: CompareOpt = "fair",
    noise: NoiseOpt = None,
    seed: SeedOpt = 0,
    plant_params: PlantParamsOpt = None,
    steps: StepsOpt = None,
    table: Annotated[Path | None, typer.Option("--table", show_default="not written",
                                                         help="Write the metrics as CSV.")] = None,
    rrd: Annotated[Path | None, typer.Option(
        "--rrd", show_default="not written",
        help="A Rerun recording to write; - streams it to stdout (| rerun -).")] = None,
    out: Annotated[Path | None, typer.Option("-o", "--out", show_default="not written",
                                                             help="An augmented MCAP to write.")] = None,
    spawn: SpawnOpt = False,
    connect: ConnectOpt = None,
    plot: PlotOpt = None,
    limits: JobLimits = DEFAULT_LIMITS,
    quiet: QuietOpt = False,
) -> None:
    """Replay a log's setpoints through a plant model and controllers; score every run.

    Example: mcs-replay replay samples/helicopter_telemetry.csv -s setpoint -m angle --plant helicopter
    """
    from ..frames import parse_frame
    from ..jobs.replay import ReplayJob, run_replay_job
    from ..sim import parse_noise

    live = live_target(spawn, connect)
    if rrd is not None and str(rrd) == "-":
        take_stdout()
    job = ReplayJob(log=log, setpoints=signal_specs(setpoint or []), measured=signal_specs(measured),
                    plant=plant,
                    setpoint_mode=setpoint_mode, frame=parse_frame(frame), kinematics=kinematics,
                    runs=list(runs or []), mode=compare_mode(compare),
                    noise=parse_noise(noise, seed), plant_params=plant_params, read=read, window=window,
                    out=out, rrd=rrd, table=table, step_detection=step_detection(steps), limits=limits,
                    live=live, plot=plot)
    stages = Stages(quiet)
    try:
        report = run_replay_job(job, command_line=["mcs-replay", *State.argv], progress=stages)
    finally:
        stages.close()
    _print_replay(log.name, report.rows, job.step_detection)


def _print_replay(title: str, rows: list[dict], detection: StepDetection | None = None) -> None:
    """One table per axis: a row per metric, a column per run (and the recorded response).

    A NaN metric with a reason (the row's ``undefined``) is shown as ``undefined``, and the reasons
    follow each table, one line per metric and reason; then the step thresholds used.
    """
    from rich.table import Table
    from rich.text import Text

    from ..metrics import DEFAULT_DETECTION, METRICS, undefined_notes

    out = console()
    for axis in dict.fromkeys(r["axis"] for r in rows):
        mine = [r for r in rows if r["axis"] == axis]
        table = Table(title=Text(f"{title} — {axis} ({_model_text(mine[0])})"), title_justify="left")
        table.add_column(Text("metric"))
        for r in mine:
            table.add_column(Text(r["run"]), justify="right")
        for m in METRICS:
            cells = []
            for r in mine:
                v = r.get(m.name, float("nan"))
                cells.append("yes" if (m.name == "diverged" and v == 1.0) else
                             "no" if m.name == "diverged" and v == 0.0 else undefined_cell(r, m.name, v))
            unit = f" [{m.unit}]" if m.unit else ""
            table.add_row(Text(f"{m.name}{unit}"), *(Text(c) for c in cells))
        # how close each run is to the flight
        if any(math.isfinite(r.get("r2_recorded", float("nan"))) for r in mine):
            table.add_row(Text("r2_recorded [-]"), *(Text("—" if r["source"] == "recorded" else
                                                          fmt(r.get("r2_recorded", float("nan")), 4))
                                                     for r in mine))
        out.print(table)
        for line in undefined_notes(mine):
            out.print(Text(line))
    out.print(Text((detection or DEFAULT_DETECTION).describe()))


def _model_text(row: dict) -> str:
    """``fair mode, position setpoints, exact kinematics, ned frame`` from a row's fields."""
    parts = [f"{row['mode'] or 'recorded'} mode"]
    if row.get("setpoint_mode"):
        parts.append(f"{row['setpoint_mode']} setpoints")
    if row.get("kinematics"):
        parts.append(f"{row['kinematics']} kinematics")
    if row.get("frame"):
        parts.append(f"{row['frame']} frame")
    return ", ".join(parts)


@app.command()
def reproduce(
    experiments: Annotated[list[str] | None, typer.Argument(
        help="quad-attitude-step, quad-position-step, quad-noise, quad-tracking, heli-steps, heli-sine "
        "(default: all).")] = None,
    json_out: Annotated[Path | None, typer.Option("--json", show_default="not written",
                                                  help="Write every row as JSON.")] = None,
    rrd_dir: Annotated[Path | None, typer.Option(
        "--rrd", show_default="not written", help="Write one Rerun recording per experiment into this "
        "directory.")] = None,
    quiet: QuietOpt = False,
) -> None:
    """Run the paper's experiments (Secs. III-IV) from built-in scenarios; show ours beside the paper's."""
    import json

    from rich.table import Table
    from rich.text import Text

    from ..exceptions import OutputError
    from ..io.atomic import OutputPath, atomic_output, check_outputs
    from ..jobs.reproduce import TABLE_HEADERS, format_rows, rows_to_json, run_reproduce

    if json_out is not None and json_out.suffix.lower() != ".json":
        raise OutputError("the rows go to a .json file", source=str(json_out))
    check_outputs([OutputPath(json_out, "--json", (".json",), "the rows"),  # before any work
                   OutputPath(rrd_dir, "--rrd", (), "the recordings' folder", directory=True)])
    stages = Stages(quiet)
    try:
        rows = run_reproduce(experiments or None, rrd_dir=rrd_dir, progress=stages)
    finally:
        stages.close()
    if json_out is not None:
        with atomic_output(json_out) as tmp:
            tmp.write_text(json.dumps(rows_to_json(rows), indent=1, allow_nan=False))
        stages.info(f"wrote {json_out}")
    table = Table(title=Text("the paper reproduced — ours beside the paper's"), title_justify="left")
    for h in TABLE_HEADERS:
        table.add_column(Text(h))
    for r in format_rows(rows):
        table.add_row(*(Text(c) for c in r))
    console().print(table)


