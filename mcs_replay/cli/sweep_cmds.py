"""The ``sweep`` command: grids of generator settings over many logs, the best ones, the Pareto front."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from ..io import ReadOptions
from ..jobs.preflight import DEFAULT_LIMITS, JobLimits
from ..ticks import Window
from .common import (
    CompareOpt,
    ConnectOpt,
    FrameOpt,
    KinematicsOpt,
    LogsArg,
    MeasuredOpt,
    NoiseOpt,
    PlantParamsOpt,
    ProgressBar,
    SeedOpt,
    SetpointModeOpt,
    SetpointOpt,
    SpawnOpt,
    StepsOpt,
    compare_mode,
    console,
    fmt,
    live_target,
    plot_option,
    preflight,
    signal_specs,
    step_detection,
)
from .config import log_command, per_log_options

__all__ = ["sweep"]

_TOP = 10
_STAT_COLUMNS = ("mean", "median", "p90", "worst")
_FRONT_ROWS = 20
"""The most front settings listed in the terminal (evenly along the front, both ends included)."""

_PlotOpt = plot_option("the Pareto front of lag against smoothness (the --pareto metrics), every setting a "
                       "point, one panel per axis")


@log_command()
def sweep(
    logs: LogsArg,
    setpoint: SetpointOpt,
    read: ReadOptions,
    window: Window,
    grids: Annotated[list[str], typer.Option(
        "-f", "--filter", metavar="NAME:key=GRID,...",
        help="A grid of generator settings; GRID is a value, START:STOP:COUNT (linear), START:STOP:COUNT:log "
        "or A|B|C; several gridded keys make their product, e.g. mcs:ratio=0.01:0.5:50, "
        "'fd:tau=0.002|0.005|0.01'. With --plant also gains and outer_<param>: "
        "mcs:ratio=0.01:0.2:10,kp=40|45. Repeatable.")],
    measured: MeasuredOpt = None,
    plant: Annotated[str | None, typer.Option(
        "--plant", show_default="none: open loop",
        help="helicopter or quadrotor: score each setting in closed loop (the metrics of replay) "
        "instead of open loop.")] = None,
    setpoint_mode: SetpointModeOpt = None,
    frame: FrameOpt = None,
    kinematics: KinematicsOpt = None,
    gains: Annotated[str | None, typer.Option(
        "--gains", metavar="kp=…,ki=…", show_default="the paper's",
        help="Controller gains of every setting whose grid does not set them "
        "(default: the paper's for the filter: its MCS gains for mcs, its conventional ones for the others).")
    ] = None,
    compare: CompareOpt = "fair",
    noise: NoiseOpt = None,
    seed: SeedOpt = 0,
    plant_params: PlantParamsOpt = None,
    steps: StepsOpt = None,
    metric: Annotated[str | None, typer.Option(
        "--metric", show_default="rms_error_qd open loop, istae_per_s closed loop",
        help="Rank every setting by this metric and print the top 10 (default ranking: rms_error_qd, the "
        "error of q̇ against the reference derivative, open loop; istae_per_s closed loop). A setting the "
        "metric is not meaningful for is left out of the ranking, with the reason.")] = None,
    pareto: Annotated[str | None, typer.Option(
        "--pareto", metavar="X,Y", show_default="lag_qd_s,noise_gain_qd open loop, "
        "iae_per_s,effort_tv_per_s closed loop",
        help="The two metrics of the Pareto front (both lower is better): a lag (x) against a noise gain or "
        "roughness (y); default open loop lag_qd_s (the delay of q̇ behind the reference derivative, s) "
        "against noise_gain_qd (white noise on the setpoint passed to q̇, 1/s), closed loop iae_per_s "
        "against effort_tv_per_s; e.g. also lag_s,rms_d2q or rise_time_s,effort_tv.")] = None,
    baseline: Annotated[str | None, typer.Option(
        "--baseline", metavar="SPEC", show_default="fd, the paper's conventional filter",
        help="Divide every log's values by this setting's on the same log (the summary's <metric>_vs_baseline"
        ", the median of the ratios); one filter (with --plant: run) spec, added to the settings unless a "
        "grid has it; 'none': no baseline.")] = None,
    show_logs: Annotated[int, typer.Option(
        "--show-logs", min=0, help="--rrd: on how many logs (the first) to overlay the responses.")] = 4,
    show_settings: Annotated[int, typer.Option(
        "--show-settings", min=0, help="--rrd: how many of the best settings (by the ranking metric) to "
        "overlay, besides the paper's default.")] = 3,
    jobs: Annotated[int | None, typer.Option(
        "--jobs", "-j", show_default="one per CPU",
        help="Worker processes over the logs (default: one per CPU, at most one per log).")
    ] = None,
    cluster: Annotated[str | None, typer.Option(
        "--cluster", metavar="tcp://HOST:PORT", show_default="local processes",
        help="Run on the workers of this Dask scheduler instead of "
        "local processes (pip install 'mcs-replay[cluster]'), or local[:N] for a cluster of N local workers; "
        "the workers read the logs themselves: paths they share, or http(s):// and s3:// URLs.")] = None,
    resume: Annotated[Path | None, typer.Option(
        "--resume", metavar="DIR", show_default="not kept",
        help="Keep every finished log × setting result in DIR (a Parquet dataset keyed by the log's content "
        "hash and the setting) as it arrives, and compute only what is not there yet. Without it the results "
        "stream into TABLE.results beside the table while the sweep runs, left there if it is interrupted "
        "(resume with --resume TABLE.results).")] = None,
    keep_going: Annotated[bool, typer.Option(
        "--keep-going", show_default="off", help="Skip a log that fails (each listed with why at the end) "
        "instead of stopping at the first.")] = False,
    table: Annotated[Path | None, typer.Option(
        "--table", show_default="not written",
        help="Write one row per log × setting × axis: OUT.csv or OUT.parquet.")] = None,
    summary: Annotated[Path | None, typer.Option(
        "--summary", show_default="not written",
        help="Write the mean, median, p90 and worst over the logs per setting (NaN-safe; with the count of "
        "logs where each metric is undefined and the ratio to the baseline): .csv or .parquet.")
    ] = None,
    rrd: Annotated[Path | None, typer.Option(
        "--rrd", show_default="not written",
        help="A Rerun recording: the Pareto front (a scatter of every setting, the front highlighted), each "
        "metric against each swept parameter, and the responses of the best settings and of the paper's "
        "default; - streams it to stdout (| rerun -).")] = None,
    spawn: SpawnOpt = False,
    connect: ConnectOpt = None,
    plot: _PlotOpt = None,
    limits: JobLimits = DEFAULT_LIMITS,
    quiet: Annotated[bool, typer.Option(
        "--quiet", "-q", help="No progress on stderr (there is a progress bar when stderr is a terminal, "
        "plain lines otherwise).")] = False,
) -> None:
    """Evaluate grids of generator settings on many logs; print the best per metric and the Pareto front.

    Example: mcs-replay sweep samples/helicopter_telemetry.csv -s setpoint -m angle -f mcs:ratio=0.01:0.5:50
    """
    from ..frames import parse_frame
    from ..io.plot_writer import PLOT_SUFFIXES
    from ..io.remote import as_location, is_url
    from ..jobs.sweep import SweepJob, parse_pareto, run_sweep_job
    from ..sim import parse_noise

    logs = [as_location(p) for p in logs]  # type: ignore[misc]  # a URL stays a URL
    n_settings = _grid_size(grids)
    live = live_target(spawn, connect, rrd)
    preflight([p for p in logs if not is_url(p)], [("--table", table, (".csv", ".parquet")),
                           ("--summary", summary, (".csv", ".parquet")),
                           ("--rrd", rrd, (".rrd",)), ("--plot", plot, PLOT_SUFFIXES)],
              read=read, window=window, limits=limits, signals=len(setpoint or []) or 1,
              generators=n_settings, runs=n_settings if plant is not None else 0)
    job = SweepJob(
        logs=list(logs), setpoints=signal_specs(setpoint), measured=signal_specs(measured), grids=list(grids),
        plant=plant, setpoint_mode=setpoint_mode, frame=parse_frame(frame), kinematics=kinematics,
        gains=gains, compare=compare_mode(compare),
        noise=parse_noise(noise, seed), plant_params=plant_params, read=read, window=window, metric=metric,
        pareto=parse_pareto(pareto, plant is not None) if pareto else None,
        jobs=jobs, cluster=cluster, keep_going=keep_going, resume=resume, table=table, summary=summary,
        rrd=rrd, plot=plot, live=live, step_detection=step_detection(steps), baseline=baseline,
        overlays=show_settings, overlay_logs=show_logs, per_log=per_log_options(signal_specs(setpoint), read))
    bar = ProgressBar(quiet, unit="log × setting")
    try:
        report = run_sweep_job(job, bar)
    finally:
        bar.close()
    _print_best(report)
    _print_left_out(report)
    _print_excluded(report)
    _print_front(report)
    if metric is not None:
        _print_ranking(report)
    if report.closed_loop:
        from rich.text import Text

        console().print(Text(job.step_detection.describe()))
    for _, why in report.skipped:  # the error names the log; the exit status stays 0 (the outputs are kept)
        typer.echo(f"mcs-replay: skipped: {why}", err=True)
    if report.skipped:
        n = len(report.skipped) + len(report.logs)
        typer.echo(f"mcs-replay: warning: {len(report.skipped)} of {n} logs skipped (--keep-going)", err=True)


def _grid_size(grids: list[str]) -> int:
    """The number of settings the grids expand to (1 if they do not parse: the job says why)."""
    from ..exceptions import McsReplayError
    from ..jobs.sweep_grid import expand_grids, parse_grid_spec

    try:
        return max(1, len(expand_grids([parse_grid_spec(g) for g in grids])))
    except McsReplayError:
        return 1


def _print_best(report: Any) -> None:
    from rich.table import Table
    from rich.text import Text

    n_logs = len(report.logs)
    axes = list(dict.fromkeys(b["axis"] for b in report.best))
    out = console()
    model = _model_text(report)
    for axis in axes:
        title = (f"best setting per metric — {axis}, {len(report.settings)} settings, {n_logs} log"
                 f"{'s' if n_logs > 1 else ''} ({'closed' if report.closed_loop else 'open'} loop{model}; "
                 f"{'mean over the logs, ' if n_logs > 1 else ''}lower is better)")
        table = Table(title=Text(title), title_justify="left")
        table.add_column(Text("metric"))
        table.add_column(Text("best setting"))
        for col in (_STAT_COLUMNS if n_logs > 1 else ("value",)):
            table.add_column(Text(col), justify="right")
        mine = [b for b in report.best if b["axis"] == axis]
        nan_col = n_logs > 1 and any(b.get("n_undefined") for b in mine)
        if nan_col:
            table.add_column(Text("NaN on"), justify="right")
        if report.baseline is not None:
            table.add_column(Text("vs baseline"), justify="right")
        if report.closed_loop:
            table.add_column(Text("gains"))
        table.add_column(Text("on front"), justify="center")
        notes = []
        edges: dict[str, list[str]] = {}
        for b in (b for b in report.best if b["axis"] == axis):
            unit = f" [{b['unit']}]" if b["unit"] and b["unit"] != "-" else ""
            why = b.get("undefined") or ""
            cells = [f"{b['metric']}{unit}",
                     b["setting"] or f"— ({'undefined' if why else 'NaN'} for every setting)"]
            cells += ["undefined" if why and b[k] != b[k] else fmt(b[k])
                      for k in (_STAT_COLUMNS if n_logs > 1 else ("mean",))]
            if nan_col:
                cells.append(_logs(b.get("n_undefined", 0)))
            if report.baseline is not None:
                cells.append(_ratio(b.get("vs_baseline")))
            if report.closed_loop:
                cells.append(b["gains"])
            cells.append("yes" if b["on_front"] else "")
            table.add_row(*(Text(c) for c in cells))
            if why:
                notes.append(f"{b['metric']} undefined: {why}")
            elif b["edge"]:
                edges.setdefault(f"{b['setting']} ({b['edge']})", []).append(b["metric"])
        out.print(table)
        if edges:
            notes.append("best picks at the grid's edge (the optimum may lie beyond it: extend the grid; the "
                         "trade-off between the metrics is the Pareto front below):")
            notes += [f"  {', '.join(names)}: {where}" for where, names in edges.items()]
        for line in notes:
            out.print(Text(line))


def _logs(n: int) -> str:
    """``3 logs`` (``""`` for none): where a metric is undefined, left out of the summaries."""
    return f"{n} log{'s' if n > 1 else ''}" if n else ""


def _ratio(v: Any) -> str:
    """A value divided by the baseline's, as ``0.52x`` (``—`` when undefined: the baseline's is 0 or NaN)."""
    return f"{v:.3g}x" if isinstance(v, (int, float)) and v == v else "—"


def _print_left_out(report: Any) -> None:
    """The logs given twice, the logs and axes left out (a quiet setpoint), and the baseline."""
    from rich.text import Text

    out = console()
    for later, first in report.duplicates:
        out.print(Text(f"given twice: {later} has the same content as {first} (it weighs twice)"))
    for q in report.quiet:
        out.print(Text(f"left out of the aggregates: {q['log']} {q['axis']}: the setpoint is {q['why']}"))
    if report.baseline is not None:
        out.print(Text(f"vs baseline: each log's value divided by {report.baseline}'s on that log, the "
                       "median over the logs"))


def _print_excluded(report: Any) -> None:
    """Which metrics rank which settings not, and why (the rule of :mod:`mcs_replay.pareto`)."""
    from rich.text import Text

    if not report.excluded:
        return
    out = console()
    groups: dict[tuple[str, str, tuple[str, ...]], list[str]] = {}
    for e in report.excluded:
        groups.setdefault((e["axis"], e["reason"], tuple(e["metrics"])), []).append(e["setting"])
    for (axis, reason, names), settings in groups.items():
        shown = ", ".join(settings[:5]) + (f" and {len(settings) - 5} more" if len(settings) > 5 else "")
        out.print(Text(f"not ranked by {', '.join(names)} ({axis}): {shown}: {reason}"))


def _print_front(report: Any) -> None:
    """The Pareto front per axis, sorted by its x metric (the lag)."""
    from rich.table import Table
    from rich.text import Text

    xm, ym = report.pareto_metrics
    units = {m.name: m.unit for m in report.metrics}

    def head(name: str) -> str:
        u = units.get(name, "")
        return f"{name} [{u}]" if u and u != "-" else name

    n_logs = len(report.logs)
    out = console()
    for note in report.pareto_notes:
        axis = note["axis"]
        front = [f for f in report.pareto if f["axis"] == axis]
        shown = front
        if len(front) > _FRONT_ROWS:
            picks = sorted({round(i * (len(front) - 1) / (_FRONT_ROWS - 1)) for i in range(_FRONT_ROWS)})
            shown = [front[i] for i in picks]
        title = (f"Pareto front — {axis}: {xm} against {ym}, {len(front)} of {note['n_settings']} settings "
                 f"({'mean over the logs, ' if n_logs > 1 else ''}lower is better in both; sorted by {xm})")
        table = Table(title=Text(title), title_justify="left")
        table.add_column(Text("setting"))
        table.add_column(Text(head(xm)), justify="right")
        table.add_column(Text(head(ym)), justify="right")
        if report.closed_loop:
            table.add_column(Text("gains"))
        for f in shown:
            cells = [f["setting"], fmt(f["x"]), fmt(f["y"])]
            if report.closed_loop:
                cells.append(f["gains"])
            table.add_row(*(Text(c) for c in cells))
        if front:
            out.print(table)
        else:
            out.print(Text(f"Pareto front — {axis}: no setting has both {xm} and {ym} defined"))
        if len(shown) < len(front):
            out.print(Text(f"{len(shown)} of the {len(front)} front settings shown, evenly along it; every "
                           "one is marked in the table's pareto column (--table, --summary)"))
        if note["why"]:
            out.print(Text(f"never on the front: {note['why']}"))
        for end, f in (("low", front[0]), ("high", front[-1])) if front else ():
            if f["edge"]:
                out.print(Text(f"the front's {end}-{xm} end {f['setting']} is at the grid's edge "
                               f"({f['edge']}): the trade-off may go on beyond it; extend the grid to see"))
            if len(front) == 1:
                break


def _model_text(report: Any) -> str:
    """``, position setpoints, exact kinematics, ned frame`` of a closed-loop sweep's rows ("" open loop)."""
    if not report.closed_loop or not report.rows:
        return ""
    parts = []
    for key, what in (("setpoint_mode", "setpoints"), ("kinematics", "kinematics"), ("frame", "frame")):
        values = sorted({str(r.get(key, "")) for r in report.rows} - {""})
        if values:
            parts.append(f"{'/'.join(values)} {what}")
    return "".join(f", {p}" for p in parts)


def _print_ranking(report: Any) -> None:
    from rich.table import Table
    from rich.text import Text

    n_logs = len(report.logs)
    unit = next((m.unit for m in report.metrics if m.name == report.ranked_by), "")
    out = console()
    for axis in dict.fromkeys(r["axis"] for r in report.ranking):
        mine = [r for r in report.ranking if r["axis"] == axis]
        table = Table(title=Text(f"top {min(_TOP, len(mine))} of {len(mine)} by {report.ranked_by}"
                                 f"{f' [{unit}]' if unit and unit != '-' else ''} — {axis}"),
                      title_justify="left")
        table.add_column(Text("rank"), justify="right")
        table.add_column(Text("setting"))
        for col in (_STAT_COLUMNS if n_logs > 1 else (report.ranked_by,)):
            table.add_column(Text(col), justify="right")
        nan_col = n_logs > 1 and any(r.get("n_undefined") for r in mine)
        if nan_col:
            table.add_column(Text("NaN on"), justify="right")
        if report.baseline is not None:
            table.add_column(Text("vs baseline"), justify="right")
        if report.closed_loop:
            table.add_column(Text("gains"))
        table.add_column(Text("on front"), justify="center")
        for r in mine[:_TOP]:
            cells = [str(r["rank"]), r["setting"]]
            cells += [fmt(r[k]) for k in (_STAT_COLUMNS if n_logs > 1 else ("mean",))]
            if nan_col:
                cells.append(_logs(r.get("n_undefined", 0)))
            if report.baseline is not None:
                cells.append(_ratio(r.get("vs_baseline")))
            if report.closed_loop:
                cells.append(r["gains"])
            cells.append("yes" if r["on_front"] else "")
            table.add_row(*(Text(c) for c in cells))
        out.print(table)
        left = sum(1 for e in report.excluded if e["axis"] == axis and report.ranked_by in e["metrics"])
        if left:
            out.print(Text(f"{left} setting{'s' if left > 1 else ''} not ranked by {report.ranked_by}: it is "
                           "not meaningful for them (above)"))
