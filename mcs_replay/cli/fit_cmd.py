"""The ``fit`` command: identify a plant from a log -- the helicopter's free parameters, or the rate-loop
twin of a multicopter from its PX4 log (``--plant quadrotor-rate``)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any

import typer

from ..io import ReadOptions
from ..jobs.preflight import DEFAULT_LIMITS, JobLimits
from ..ticks import Window
from .common import QuietOpt, Stages, console, fmt, preflight, signal_specs
from .config import log_command

__all__ = ["fit"]


def _by_axis(texts: list[str] | None, flag: str) -> dict[str, Any]:
    from ..exceptions import SpecError

    out = {}
    for spec in signal_specs(texts or []):
        if not spec.named:
            raise SpecError(f"name the axis: {flag} roll=SELECTOR (roll, pitch or yaw)", where=flag)
        out[spec.name] = spec
    return out


@log_command()
def fit(
    log: Annotated[Path, typer.Argument(
        help="A log with the command and the response: MCAP, CSV, a PX4 ULog or ulog2csv folder.")],
    read: ReadOptions,
    window: Window,
    measured: Annotated[list[str] | None, typer.Option(
        "-m", "--measured", metavar="[AXIS=]SELECTOR",
        show_default="helicopter: required; quadrotor-rate: PX4's",
        help="The measured response. helicopter: the normalized pot reading (e.g. angle). quadrotor-rate: "
        "the body rate of an axis, AXIS=SELECTOR, repeatable (default vehicle_angular_velocity.xyz[i], or "
        "vehicle_attitude.rollspeed... in old logs).")] = None,
    command: Annotated[list[str] | None, typer.Option(
        "-u", "--command", metavar="[AXIS=]SELECTOR",
        show_default="helicopter: required; quadrotor-rate: PX4's",
        help="The controller's output. helicopter: the command in [-1, 1] (eq. 25 makes it the duty). "
        "quadrotor-rate: the torque command of an axis, AXIS=SELECTOR (default "
        "actuator_controls_0.control[i] or vehicle_torque_setpoint.xyz[i]; without one the rate alone is "
        "fitted).")] = None,
    setpoint: Annotated[list[str] | None, typer.Option(
        "-s", "--setpoint", metavar="AXIS=SELECTOR", show_default="vehicle_rates_setpoint.roll/pitch/yaw",
        help="quadrotor-rate: the rate setpoint of an axis, repeatable.")] = None,
    plant: Annotated[str, typer.Option("--plant", help="helicopter, or quadrotor-rate (the rate loop of "
                                       "your multicopter, from its PX4 log).")] = "helicopter",
    params: Annotated[str | None, typer.Option(
        "--params", metavar="NAME,... | FILE",
        show_default="helicopter: the five below; quadrotor-rate: none",
        help="helicopter: the parameters to fit (default thrust_coefficient, mass_load, viscous_friction, "
        "coulomb_friction, motor_time_constant); the others are held. quadrotor-rate: a PX4 parameter "
        "file (ulog_params csv/octave/qgc) over the log's own parameters (the controller's gains).")] = None,
    axes: Annotated[str, typer.Option("--axes", metavar="AXIS,...",
                                      help="quadrotor-rate: the axes to fit.")] = "roll,pitch,yaw",
    holdout: Annotated[float, typer.Option(
        "--holdout", metavar="FRACTION",
        help="quadrotor-rate: the last part of the flown time held out for validation.")] = 0.3,
    out: Annotated[Path | None, typer.Option(
        "-o", "--out", show_default="not written",
        help="Write the fitted parameters as TOML (for --plant-params).")] = None,
    json_out: Annotated[Path | None, typer.Option(
        "--json", show_default="not written", help="quadrotor-rate: the validation report as JSON.")] = None,
    rrd: Annotated[Path | None, typer.Option(
        "--rrd", show_default="not written",
        help="quadrotor-rate: recorded vs twin rate and command on the held-out part (Rerun).")] = None,
    plant_params: Annotated[Path | None, typer.Option(
        "--plant-params", show_default="the defaults",
        help="A TOML file: the fit's start and the values of the parameters held.")] = None,
    segment: Annotated[float, typer.Option(
        "--segment", metavar="S", help="helicopter: length of a multiple-shooting segment, s.")] = 0.25,
    limits: JobLimits = DEFAULT_LIMITS,
    quiet: QuietOpt = False,
) -> None:
    """Identify a plant from a log: the helicopter's parameters, or your multicopter's rate-loop twin.

    Example: mcs-replay fit samples/helicopter_telemetry.csv --plant helicopter -m angle -u u -o heli.toml

    Example: mcs-replay fit samples/px4_takeoff_sitl.ulg --plant quadrotor-rate -o twin.toml --json twin.json
    """
    from ..exceptions import SpecError

    twin = plant == "quadrotor-rate"
    preflight([log], [("-o", out, (".toml",)), ("--json", json_out if twin else None, (".json",)),
                      ("--rrd", rrd if twin else None, (".rrd",))],
              read=read, window=window, limits=limits, signals=3 if twin else 2, generators=1,
              runs=1, plant_rate_hz=250.0 if twin else None)
    stages = Stages(quiet)
    if twin:
        from ..jobs.twin import TwinFitJob, run_twin_fit_job

        job = TwinFitJob(log=log, axes=tuple(a.strip() for a in axes.split(",") if a.strip()),
                         setpoints=_by_axis(setpoint, "-s"), measured=_by_axis(measured, "-m"),
                         commands=_by_axis(command, "-u"), holdout=holdout,
                         px4_params=Path(params) if params else None, plant_params=plant_params, out=out,
                         json_out=json_out, rrd=rrd, read=read, window=window)
        try:
            result = run_twin_fit_job(job, progress=stages)
        finally:
            stages.close()
        _print_twin(log.name, result)
        return
    from ..jobs.fit import FitJob, run_fit_job
    from ..jobs.tune import parse_param_names

    for name, given in (("--json", json_out), ("--rrd", rrd), ("-s", setpoint)):
        if given:
            raise SpecError(f"{name} is for --plant quadrotor-rate", where=name)
    if not measured or not command or len(measured) != 1 or len(command) != 1:
        raise SpecError(f"the {plant} needs one -m (the reading) and one -u (the command)", where="-m/-u")
    y, u = signal_specs([measured[0], command[0]])
    job = FitJob(log=log, measured=y, command=u, plant=plant,
                 params=parse_param_names(params) if params is not None else [], plant_params=plant_params,
                 segment_s=segment, read=read, window=window, out=out)
    try:
        result = run_fit_job(job, progress=stages)
    finally:
        stages.close()
    _print_fit(log.name, result)


def _print_twin(title: str, r: Any) -> None:
    from rich.table import Table
    from rich.text import Text

    out = console()
    segs = ", ".join(f"{a:.1f}–{b:.1f} s" for a, b in r.segments_s)
    table = Table(title=Text(f"twin — {title}: flown {segs}, held out from {r.split_s:.1f} s, "
                             f"{r.rate_hz:g} Hz"),
                  title_justify="left")
    cols = ("axis", "K rad/s²", "τ_m ms", "T_d ms", "R² held out", "NRMSE", "baseline R²",
            "baseline delay ms", "beats baseline")
    for col in cols:
        table.add_column(Text(col), justify="left" if col == "axis" else "right")
    for a in r.axes:
        table.add_row(Text(a.axis), Text(fmt(a.params["gain"], 4)), Text(fmt(1e3 * a.params["motor_tau"], 3)),
                      Text(fmt(1e3 * a.params["delay"], 3)), Text(fmt(a.r2_holdout, 3)),
                      Text(fmt(a.nrmse_holdout, 3)), Text(fmt(a.baseline_r2_holdout, 3)),
                      Text(fmt(1e3 * a.baseline_delay_s, 3)), Text("yes" if a.beats_baseline else "NO"))
    out.print(table)
    typer.echo(f"controller: {r.params.controller}; flight from {r.segment_reason}; "
               "body frame of the log (FRD)")
    for a in r.axes:
        if not a.command_used:
            typer.echo(f"{a.axis}: fitted on the rate alone (the log has no torque command)")
    for note in r.notes:
        typer.echo(f"note: {note}")
    for problem in r.problems:
        typer.echo(f"POOR FIT: {problem}")


def _print_fit(title: str, r: Any) -> None:
    from rich.table import Table
    from rich.text import Text

    out = console()
    table = Table(title=Text(f"fit — {title}: {r.n_ticks} ticks, {r.n_segments} segments"),
                  title_justify="left")
    for col in ("parameter", "fitted", "± std. error", "start", "default"):
        table.add_column(Text(col), justify="left" if col == "parameter" else "right")
    for n in r.names:
        se = "unavailable" if n in r.stderr_notes else fmt(r.stderr[n], 2)
        table.add_row(Text(n), Text(_to_its_error(r.fitted[n], r.stderr.get(n))), Text(se),
                      Text(fmt(r.start[n], 6)),
                      Text(fmt(r.default[n], 6)))
    out.print(table)
    combos = Table(title=Text("identifiable combinations"), title_justify="left")
    for col in ("combination", "start", "fitted"):
        combos.add_column(Text(col), justify="left" if col == "combination" else "right")
    for name, (before, after) in r.combinations.items():
        combos.add_row(Text(name), Text(fmt(before, 6)), Text(fmt(after, 6)))
    out.print(combos)
    typer.echo(f"residual RMS {r.rms:.4g} ({r.rms_lsb:.3g} LSB), R² {r.r2:.6f}; "
               f"initial motor speed {r.initial_motor_speed:.4g} rad/s; {r.nfev} evaluations; {r.message}")
    for a, b, c in r.correlated:
        typer.echo(f"warning: {a} and {b} are not told apart (correlation {c:+.4f}); hold one of them")
    for n, note in r.stderr_notes.items():
        typer.echo(f"{n}: standard error unavailable: {note}")
    for problem in r.problems:
        typer.echo(f"POOR FIT: {problem}")


def _to_its_error(value: float, se: float | None) -> str:
    """A fitted value to the digit of its standard error's second significant digit (the digits below it
    are noise, and they differ between machines and library versions); 6 significant digits without one."""
    if se is None or not (math.isfinite(se) and se > 0) or not math.isfinite(value) or value == 0:
        return fmt(value, 6)
    digits = math.floor(math.log10(abs(value))) - math.floor(math.log10(se)) + 2
    return fmt(value, min(6, max(2, digits)))

