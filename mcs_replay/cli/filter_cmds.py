"""The filter pipeline's commands: ``info``, ``filter``, ``filters``, ``demo``."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any

import typer

from ..io import ReadOptions
from ..jobs.preflight import DEFAULT_LIMITS, JobLimits
from ..ticks import Window
from .app import State, app
from .common import (
    ConnectOpt,
    FilterOpt,
    LogArg,
    MeasuredOpt,
    PlotOpt,
    QuietOpt,
    SetpointOpt,
    SpawnOpt,
    Stages,
    console,
    live_target,
    log_options,
    signal_specs,
)
from .config import log_command

__all__ = ["demo", "filter_", "filters_cmd", "info"]


def _filter_summary_rows(result: Any, notes: list[str] | None = None) -> list[tuple[str, str, str, str, str]]:
    """One row per setpoint and generator; with ``notes``, why an overshoot is undefined goes there
    (one line per setpoint and reason)."""
    from ..metrics import open_loop_summary

    rows = []
    t_s = (result.grid.t_ns - result.grid.t_ns[0]) / 1e9
    seen: set[str] = set()
    for s in result.signals:
        for run in s.runs:
            o = run.output
            m = open_loop_summary(t_s, s.x, o.q, o.qd, result.grid.h0)
            over = m["overshoot_pct"]
            why = m.get("undefined", {}).get("overshoot_pct")
            if over != over and why and notes is not None:
                line = f"overshoot undefined for {s.name}: {why}"
                if line not in seen:
                    seen.add(line)
                    notes.append(line)
            rows.append((
                s.name, run.label, f"{m['lag_s'] * 1e3:.1f}",
                ("— (no step)" if int(m["n_steps"]) == 0 else "—") if over != over
                else f"{over:.1f} ({int(m['n_steps'])} steps)",
                f"{m['rms_qd']:.4g}",
            ))
    return rows


def _print_table(title: str, rows: Sequence[Sequence[str]], notes: Sequence[str] = ()) -> None:
    from rich.table import Table
    from rich.text import Text

    table = Table(title=Text(title), title_justify="left")
    for col, just in (("signal", "left"), ("filter", "left"), ("lag [ms]", "right"),
                      ("overshoot of q [%]", "right"), ("RMS of q̇ [unit/s]", "right")):
        table.add_column(Text(col), justify=just)  # type: ignore[arg-type]
    for r in rows:
        table.add_row(*(Text(c) for c in r))
    out = console()
    out.print(table)
    for line in notes:
        out.print(Text(line))


@app.command()
@log_options(read=("time_column", "time_unit", "recover"), window=False)
def info(
    log: LogArg,
    read: ReadOptions,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON document.")] = False,
) -> None:
    """List a log's channels or columns, counts, duration, rates and numeric selectors."""
    import json

    from ..io.readers import log_info

    data = log_info(log, read)
    if as_json:
        typer.echo(json.dumps(data, indent=2, default=str))
        return
    _print_info(data)
    if data.get("recovery"):
        typer.echo(f"mcs-replay: damaged log (--recover): {data['recovery']['note']}", err=True)


def _print_info(data: dict) -> None:
    from rich.table import Table
    from rich.text import Text

    out = console()
    if data.get("format") == "csv":
        if data.get("time_column") is None:
            cands = data.get("time_candidates") or []
            time_text = ("no time column (give --time-column; candidates: "
                         f"{', '.join(repr(c) for c in cands) if cands else 'none'})")
        else:
            time_text = f"time column {data['time_column']!r}"
        out.print(f"{data['path']}: CSV, {data['rows']} rows, {time_text}"
                      + (f", {data['duration_s']:.3f} s, {data['rate_hz']:.4g} Hz"
                         if data.get("rate_hz") else ""), markup=False, highlight=False)
        table = Table()
        for head in ("column (selector)", "numeric"):
            table.add_column(Text(head))
        for c in data["columns"]:
            table.add_row(Text(str(c["selector"])), Text("yes" if c["numeric"] else "no"))
        out.print(table)
        _print_pairs(out, data)
        return
    dur = data.get("duration_s")
    kind = {"ulog": "ULog", "ulog-csv": "ulog2csv folder",
            "rosbag": str(data.get("bag") or "ROS bag")}.get(str(data.get("format")), "MCAP")
    out.print(f"{data['path']}: {kind}, {data.get('message_count', 0)} messages"
              + (f", {dur:.3f} s" if dur is not None else ""), markup=False, highlight=False)
    table = Table()
    for head in ("topic", "encoding", "schema", "messages", "rate [Hz]"):
        table.add_column(Text(head))
    for ch in data.get("channels", []):
        rate = ch.get("median_rate_hz")
        table.add_row(Text(ch.get("topic", "")), Text(str(ch.get("message_encoding", ""))),
                      Text(str(ch.get("schema_name") or "")), Text(str(ch.get("message_count", 0))),
                      Text(f"{rate:.4g}" if rate else ""))
    out.print(table)
    out.print("numeric fields usable as selectors (-s / -m):", markup=False, highlight=False)
    for ch in data.get("channels", []):
        fields = ch.get("fields") or []
        if fields:
            out.print("  " + "  ".join(fields), markup=False, highlight=False)
        quats = ch.get("quaternions") or []
        if quats:
            out.print("  quaternions, for roll()/pitch()/yaw(): " + "  ".join(quats), markup=False,
                      highlight=False)
        for note in ch.get("notes") or []:
            out.print(f"  ({ch.get('topic')}: {note})", markup=False, highlight=False)
    for note in data.get("notes") or []:  # about the log as a whole (a ulog2csv folder's)
        out.print(f"({note})", markup=False, highlight=False)
    _print_pairs(out, data)


def _print_pairs(out: Any, data: dict) -> None:
    from rich.table import Table
    from rich.text import Text

    pairs = data.get("pairs") or []
    if not pairs:
        out.print("no likely setpoint/state pairs found by name", markup=False, highlight=False)
        return
    title = "likely setpoint/state pairs (-s NAME=SETPOINT -m NAME=STATE; guesses from names)"
    table = Table(title=Text(title), title_justify="left")
    for head in ("name", "setpoint (-s)", "state (-m)", "why"):
        table.add_column(Text(head))
    for p in pairs:
        table.add_row(Text(p["name"]), Text(p["setpoint"]), Text(p["state"] or "— (none known)"),
                      Text(p["why"]))
    out.print(table)


@log_command("filter")
def filter_(
    log: LogArg,
    setpoint: SetpointOpt,
    filters: FilterOpt,
    read: ReadOptions,
    window: Window,
    measured: MeasuredOpt = None,
    out: Annotated[Path | None, typer.Option(
        "-o", "--out", show_default="not written",
        help="OUT.mcap (the input plus new channels) or OUT.csv (one row per tick).")] = None,
    rrd: Annotated[Path | None, typer.Option(
        "--rrd", show_default="not written",
        help="A Rerun recording to write; - streams it to stdout (| rerun -).")] = None,
    spawn: SpawnOpt = False,
    connect: ConnectOpt = None,
    plot: PlotOpt = None,
    limits: JobLimits = DEFAULT_LIMITS,
    quiet: QuietOpt = False,
) -> None:
    """Sample setpoints causally onto the control grid and run reference generators on them.

    Example: mcs-replay filter samples/joystick_session.mcap -s 'roll=/joy.axes[0]*0.5'
    -m roll=/attitude.roll -f mcs:ratio=0.06 -f fd -o out.mcap --rrd out.rrd
    """
    from ..exceptions import OutputError
    from ..jobs.filter import FilterJob, run_filter_job
    from ..spec import parse_filter_specs

    live = live_target(spawn, connect, rrd)
    if out is None and rrd is None and live is None and plot is None:
        raise OutputError("nothing to write: give -o OUT.mcap|OUT.csv and/or --rrd OUT.rrd (or --spawn, "
                          "--connect, --plot)")
    job = FilterJob(log=log, setpoints=signal_specs(setpoint), measured=signal_specs(measured),
                    filters=parse_filter_specs(filters), read=read, window=window, out=out, rrd=rrd,
                    limits=limits, live=live, plot=plot)
    stages = Stages(quiet)
    try:
        report = run_filter_job(job, command_line=["mcs-replay", *State.argv], progress=stages)
    finally:
        stages.close()
    r = report.result
    notes: list[str] = []
    rows = _filter_summary_rows(r, notes)
    _print_table(f"{log.name} — {len(r.grid)} ticks at {r.rate.rate_hz:g} Hz", rows, notes)


@app.command("filters")
def filters_cmd() -> None:
    """List the registered reference generators and their parameters."""
    from rich.table import Table
    from rich.text import Text

    from ..filters import FILTERS

    table = Table()
    for head in ("filter", "parameters", "what", "reference"):
        table.add_column(Text(head))
    for f in FILTERS.values():
        params = "\n".join(f"{p.name}" + (f" = {p.default:.4g}" if p.default is not None else "")
                           + f": {p.doc}" for p in f.params) or "—"
        table.add_row(*(Text(str(c)) for c in (f.name, params, f.summary, f.reference)))
    console().print(table)


@app.command()
def demo(
    out_dir: Annotated[Path, typer.Argument(help="Where to write the outputs.")] = Path("mcs-replay-demo"),
    spawn: SpawnOpt = False,
    connect: ConnectOpt = None,
) -> None:
    """Run the filter pipeline on the bundled samples and show how each filter did."""
    from .demo import run_demo

    live = live_target(spawn, connect)
    stages = Stages(quiet=False)
    try:
        outcome = run_demo(out_dir, live=live, progress=stages)
    finally:
        stages.close()
    for title, report in outcome.reports:
        notes: list[str] = []
        rows = _filter_summary_rows(report.result, notes)
        _print_table(title, rows, notes)
    typer.echo("\nOpen the results:")
    for p in outcome.written:
        if p.suffix == ".rrd":
            typer.echo(f"  rerun {p}")
    mcaps = ", ".join(str(p) for p in outcome.written if p.suffix == ".mcap")
    typer.echo(f"  Foxglove or PlotJuggler: open {mcaps}")


