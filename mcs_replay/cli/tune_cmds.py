"""The ``tune`` command: controller gains and generator parameters that minimize a metric over logs."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from ..io import ReadOptions
from ..jobs.preflight import DEFAULT_LIMITS, JobLimits
from ..ticks import Window
from .common import (
    CompareOpt,
    FrameOpt,
    KinematicsOpt,
    LogsArg,
    MeasuredOpt,
    NoiseOpt,
    PlantOpt,
    PlantParamsOpt,
    QuietOpt,
    SetpointModeOpt,
    SetpointOpt,
    Stages,
    StepsOpt,
    compare_mode,
    console,
    fmt,
    preflight,
    signal_specs,
    step_detection,
)
from .config import log_command, per_log_options

__all__ = ["tune"]


@log_command()
def tune(
    logs: LogsArg,
    setpoint: SetpointOpt,
    plant: PlantOpt,
    params: Annotated[str, typer.Option(
        "--params", metavar="NAME,...",
        help="The gains and generator parameters to tune, e.g. kp,kd,ratio.")],
    read: ReadOptions,
    window: Window,
    measured: MeasuredOpt = None,
    run: Annotated[str, typer.Option(
        "--run", metavar="FILTER[:params,gains]",
        help="The run to start from and tune (as replay --run; without parameters the paper's "
        "setting).")] = "mcs",
    bounds: Annotated[str | None, typer.Option(
        "--bounds", metavar="NAME=LO:HI,...", show_default="per parameter, below",
        help="Search bounds, e.g. kp=1:100,kd=0:50,ratio=0.005:0.5; a parameter left out takes its default "
        "bounds (kp 1:100, ki 0:20, kd 0:50, kp_* 1:150, kd_* 0:50, tilt_max 0.1:1.5, ratio 0.005:0.5, "
        "h 0.01:1, tau 0:0.1, tau2 0:2, wn 1:200, zeta 0.3:2; else start/5:start*5).")] = None,
    metric: Annotated[str, typer.Option(
        "--metric", help="What to minimize, summed over the logs and axes: istae (the paper's), iae, mse, "
        "cumulative_error, overshoot_pct, rise_time_s, settling_time_s, effort_rms, effort_tv, "
        "saturation_s.")] = "istae",
    budget: Annotated[int, typer.Option(
        "--budget", metavar="N",
        help="Evaluations: N // particles iterations (the paper: 20 x 30 = 600).")] = 600,
    particles: Annotated[int, typer.Option("--particles", metavar="P", help="The swarm's size.")] = 20,
    seed: Annotated[int, typer.Option("--seed", help="Seeds the swarm and the noise.")] = 0,
    restarts: Annotated[int, typer.Option(
        "--restarts", metavar="K", min=1,
        help="Run the swarm K times, from seeds SEED .. SEED+K-1 (each with the whole --budget; the noise "
        "keeps --seed), keep the best and say whether they agree (a convergence check).")] = 1,
    setpoint_mode: SetpointModeOpt = None,
    frame: FrameOpt = None,
    kinematics: KinematicsOpt = None,
    compare: CompareOpt = "fair",
    noise: NoiseOpt = None,
    plant_params: PlantParamsOpt = None,
    steps: StepsOpt = None,
    json_out: Annotated[Path | None, typer.Option(
        "--json", show_default="not written",
        help="Write the result and the history (best per iteration) as JSON.")] = None,
    cluster: Annotated[str | None, typer.Option(
        "--cluster", metavar="tcp://HOST:PORT", show_default="this process",
        help="Split each population across the workers of this Dask "
        "scheduler (pip install 'mcs-replay[cluster]'); the logs' setpoints are sent to them.")] = None,
    limits: JobLimits = DEFAULT_LIMITS,
    quiet: QuietOpt = False,
) -> None:
    """Tune gains and generator parameters with a particle swarm (pymoo PSO) to minimize a metric.

    Example: mcs-replay tune samples/helicopter_telemetry.csv -s setpoint --plant helicopter --run mcs
    --params kp,kd,ratio
    """
    from ..exceptions import OutputError
    from ..frames import parse_frame
    from ..jobs.tune import TuneJob, parse_bounds, parse_param_names, run_tune_job
    from ..sim import parse_noise

    mode = compare_mode(compare)
    if json_out is not None and json_out.suffix.lower() != ".json":
        raise OutputError("the history goes to a .json file", source=str(json_out))
    preflight(list(logs), [("--json", json_out, (".json",))], read=read, window=window, limits=limits,
              signals=len(setpoint or []) or 1, generators=particles, runs=particles)
    job = TuneJob(
        logs=list(logs), setpoints=signal_specs(setpoint), measured=signal_specs(measured), plant=plant,
        params=parse_param_names(params), run=run, bounds=parse_bounds(bounds), metric=metric, budget=budget,
        particles=particles, seed=seed, setpoint_mode=setpoint_mode, frame=parse_frame(frame),
        kinematics=kinematics, mode=mode,
        noise=parse_noise(noise, seed), plant_params=plant_params, read=read, window=window,
        json_out=json_out, cluster=cluster, step_detection=step_detection(steps), restarts=restarts,
        per_log=per_log_options(signal_specs(setpoint), read))
    stages = Stages(quiet)
    try:
        report = run_tune_job(job, progress=stages)
    finally:
        stages.close()
    _print_tune(report)


def _print_tune(report: Any) -> None:
    from rich.table import Table
    from rich.text import Text

    r = report
    model = "".join(f", {r.model[k]} {what}" for k, what in (("setpoint_mode", "setpoints"),
                                                             ("kinematics", "kinematics"), ("frame", "frame"))
                    if r.model.get(k))
    table = Table(title=Text(f"tune — {r.metric}, {r.aggregate}{model}"), title_justify="left")
    for col, just in (("parameter", "left"), ("start", "right"), ("best", "right"), ("bounds", "right")):
        table.add_column(Text(col), justify=just)  # type: ignore[arg-type]
    for n in r.names:
        lo, hi = r.bounds[n]
        table.add_row(Text(n), Text(fmt(r.start[n], 6)), Text(fmt(r.best[n], 6)), Text(f"{lo:g}:{hi:g}"))
    out = console()
    out.print(table)
    change = (r.best_value / r.start_value - 1.0) * 100.0 if r.start_value else float("nan")
    lines = [f"{r.metric} before: {r.start_value:.6g} (the start, {r.start_spec})",
             f"{r.metric} after:  {r.best_value:.6g} ({change:+.1f} %)"]
    if r.recorded_value is not None:
        lines.append(f"{r.metric} of the recorded response: {r.recorded_value:.6g}")
    if len(getattr(r, "restarts", [])) > 1:
        lines.append(f"{r.evaluations} evaluations: {len(r.restarts)} swarms of {r.iterations} iterations "
                     "and the start")
        lines += [f"  seed {x['seed']}: {r.metric} {x['best_value']:.6g}  --run '{x['spec']}'"
                  for x in r.restarts]
        lines.append(r.convergence)
    else:
        lines.append(f"{r.evaluations} evaluations: {r.iterations} iterations of the swarm and the start")
    for line in lines:
        typer.echo(line)
    for line in _tune_notes(r):
        typer.echo(line)
    typer.echo(f"--run '{r.best_spec}'")


def _tune_notes(r: Any) -> list[str]:
    """Where the best setting is an edge case: a parameter at its search bound, MCS's q̈ not usable."""
    from ..pareto import at_bounds

    out = []
    for name, side in at_bounds(r.best, r.bounds).items():
        lo, hi = r.bounds[name]
        out.append(f"at the edge: {name} = {r.best[name]:.6g} is at its {side} bound ({lo:g}:{hi:g}): the "
                   f"optimum may lie beyond it; widen --bounds {name}=LO:HI to see")
    ratio = r.best.get("ratio")
    if r.best_spec.split(":", 1)[0].strip() == "mcs" and ratio is not None and ratio >= 0.5 - 1e-9:
        why = "is identically zero" if abs(ratio - 0.5) <= 1e-9 else "has the wrong sign (h0/h > 0.5)"
        out.append(f"note: at h0/h = {ratio:.6g} MCS's q̈ {why} by construction (the paper's eq. 21), so the "
                   "controller gets no usable acceleration feed-forward from it")
    return out
