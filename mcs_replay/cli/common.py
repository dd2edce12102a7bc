"""What the commands share: option types, the reading and window options, progress, tables on stdout.

:func:`log_options` adds to a command the options declared once by
:class:`mcs_replay.io.ReadOptions` and :class:`mcs_replay.ticks.Window` (each
field's metadata: flags, help, metavar; its type) and hands the command the
two objects.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import sys
import typing
from collections.abc import Callable, Collection, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, TypeVar

import typer

from ..io import ReadOptions
from ..jobs.preflight import JobLimits
from ..ticks import Window

if TYPE_CHECKING:
    from ..signals import SignalSpec
    from ..sim import CompareMode

__all__ = ["DEFAULT_CONNECT", "CompareOpt", "ConnectOpt", "FilterOpt", "FrameOpt", "KinematicsOpt", "LogArg",
           "LogsArg", "MeasuredOpt", "NoiseOpt", "PlantOpt", "PlantParamsOpt", "PlotOpt", "ProgressBar",
           "QuietOpt", "SeedOpt", "SetpointModeOpt", "SetpointOpt", "SpawnOpt", "Stages", "StepsOpt",
           "compare_mode", "console", "err", "fmt", "live_target", "log_options", "preflight", "signal_specs",
           "step_detection", "take_stdout", "undefined_cell", "with_parameters"]

F = TypeVar("F", bound=Callable[..., Any])


_STDOUT_TAKEN: list[bool] = [False]  # stdout carries data (--rrd -): the tables go to stderr


def take_stdout(taken: bool = True) -> None:
    """Say that stdout carries a recording (``--rrd -``): :func:`console` prints on stderr from now on.

    Parameters
    ----------
    taken : bool
        True: stdout is data; False: stdout is the tables' again.
    """
    _STDOUT_TAKEN[0] = taken


def console() -> Any:
    """A console for stdout: the terminal's width, or a wide page when stdout is a file or a pipe.

    Markup and highlighting are off: every string printed (column names such as ``Roll [rad]``, topics,
    selectors, titles) is shown as it is, never read as rich markup. When stdout carries a recording
    (:func:`take_stdout`), the console is stderr's.
    """
    from rich.console import Console

    if _STDOUT_TAKEN[0]:
        return Console(stderr=True, soft_wrap=True, markup=False, highlight=False)
    return Console(soft_wrap=True, width=None if sys.stdout.isatty() else 160, markup=False, highlight=False)


DEFAULT_CONNECT = "rerun+http://127.0.0.1:9876/proxy"
"""``--connect`` without an address: Rerun's default viewer (io.rerun_writer.DEFAULT_CONNECT, without
importing it at start-up)."""

PlotOpt = Annotated[Path | None, typer.Option(
    "--plot", metavar="OUT.png|OUT.svg|OUT.html", show_default="not drawn",
    help="A picture of the run, for those who do not open a viewer: the setpoints, the measured state and "
    "every generator or run, against time (matplotlib: pip install 'mcs-replay[plot]').")]
SpawnOpt = Annotated[bool, typer.Option(
    "--spawn", show_default="off: no viewer started",
    help="Start a Rerun viewer and stream the recording into it (as Rerun's examples' --spawn).")]
ConnectOpt = Annotated[str | None, typer.Option(
    "--connect", metavar="[ADDR]", show_default="not streamed",
    help="Stream the recording into a running Rerun viewer at ADDR (default, with no ADDR: "
    "rerun+http://127.0.0.1:9876/proxy, the viewer's own).")]


def live_target(spawn: bool, connect: str | None) -> str | None:
    """The viewer to stream into from ``--spawn`` and ``--connect``.

    Parameters
    ----------
    spawn : bool
        ``--spawn``.
    connect : str or None
        ``--connect``'s address.

    Raises
    ------
    SpecError
        If both are given.
    """
    if spawn and connect is not None:
        from ..exceptions import SpecError

        raise SpecError("give --spawn or --connect, not both")
    return "spawn" if spawn else connect


def err(text: str) -> None:
    """Print one line on stderr.

    Parameters
    ----------
    text : str
        The line.
    """
    typer.echo(text, err=True)


def fmt(v: Any, digits: int = 4) -> str:
    """A number for a table: NaN as a dash, floats to ``digits`` significant digits.

    Parameters
    ----------
    v : Any
        The value.
    digits : int
        Significant digits of a float.
    """
    if isinstance(v, float) and v != v:
        return "—"
    return f"{v:.{digits}g}" if isinstance(v, float) else str(v)


def undefined_cell(row: dict, name: str, value: object) -> str:
    """A table cell: ``undefined`` for a NaN whose reason the row gives, else :func:`fmt`.

    Parameters
    ----------
    row : dict
        A scored row (its ``undefined``: metric -> why it is NaN).
    name : str
        The metric.
    value : object
        Its value.

    Returns
    -------
    str
        The cell's text.
    """
    if isinstance(value, float) and value != value and name in (row.get("undefined") or {}):
        return "undefined"
    return fmt(value)


class Stages:
    """Progress on stderr: a spinner on a terminal, plain lines otherwise, nothing with --quiet."""

    def __init__(self, quiet: bool) -> None:
        self.quiet = quiet
        self._live: Any = None  # a rich Status or Progress while one is shown
        if not quiet and sys.stderr.isatty():
            self._live = self._make_live()
            self._live.start()

    def _make_live(self) -> Any:
        from rich.console import Console
        from rich.text import Text

        return Console(stderr=True, markup=False, highlight=False).status(Text("starting"))

    def _show(self, msg: str) -> None:
        from rich.text import Text

        self._live.update(Text(msg))  # a str would be read as markup: "reading Roll [rad].csv"

    def stage(self, msg: str) -> None:
        """Show that a stage starts.

        Parameters
        ----------
        msg : str
            The stage ("reading X").
        """
        if self.quiet:
            return
        if self._live is not None:
            self._show(msg)
        else:
            err(f"mcs-replay: {msg}")

    def info(self, msg: str) -> None:
        """Tell the user a fact, on its own line.

        Parameters
        ----------
        msg : str
            The fact.
        """
        if self.quiet:
            return
        if self._live is not None:
            self._live.console.print(msg, markup=False, highlight=False)
        else:
            err(f"mcs-replay: {msg}")

    def close(self) -> None:
        """Stop the spinner (or bar)."""
        if self._live is not None:
            self._live.stop()
            self._live = None


class ProgressBar(Stages):
    """:class:`Stages` with a bar of ``unit`` items done out of a total (rich's bar on a terminal)."""

    def __init__(self, quiet: bool, unit: str = "items") -> None:
        self.unit = unit
        self._task: Any = None
        self._total = 0
        self._done = 0
        super().__init__(quiet)

    def _make_live(self) -> Any:
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        live = Progress(TextColumn("{task.description}", markup=False), BarColumn(), MofNCompleteColumn(),
                        TextColumn(self.unit, markup=False), TimeElapsedColumn(),
                        console=Console(stderr=True, markup=False, highlight=False), transient=True)
        self._task = live.add_task("starting", total=None)
        return live

    def _show(self, msg: str) -> None:
        self._live.update(self._task, description=msg)

    def start(self, total: int) -> None:
        """Set the bar's length.

        Parameters
        ----------
        total : int
            Items to come.
        """
        self._total = total
        if self._live is not None:
            self._live.update(self._task, total=total, completed=0)

    def advance(self, n: int) -> None:
        """Move the bar on.

        Parameters
        ----------
        n : int
            Items done since the last call.
        """
        self._done += n
        if self.quiet:
            return
        if self._live is not None:
            self._live.update(self._task, advance=n)
        else:
            err(f"mcs-replay: {self._done}/{self._total} {self.unit}")


_SETPOINT_HELP = (
    "A setpoint stream; repeatable. SELECTOR: a CSV column (Roll reference [rad]), an MCAP message "
    "path (/joy.axes[1], /fmu/out/vehicle_rates_setpoint.roll) or a ULog TOPIC[:INSTANCE].FIELD "
    "(vehicle_rates_setpoint.roll, vehicle_angular_velocity.xyz[2], vehicle_attitude:1.q[0]); or a "
    "transform of one: roll(Q), pitch(Q), yaw(Q) of a quaternion Q (vehicle_attitude_setpoint.q_d; w, x, y, "
    "z), unwrap(ANGLE) of an angle that wraps at ±π. SCALE multiplies every sample (e.g. stick [-1, 1] -> "
    "rad). `mcs-replay info LOG` lists the selectors.")
SetpointOpt = Annotated[list[str], typer.Option(
    "-s", "--setpoint", metavar="[NAME=]SELECTOR[*SCALE]", help=_SETPOINT_HELP)]
ReplaySetpointOpt = Annotated[list[str] | None, typer.Option(
    "-s", "--setpoint", metavar="[NAME=]SELECTOR[*SCALE]",
    show_default="quadrotor-rate: the PX4 rate setpoints; else required",
    help=_SETPOINT_HELP + " The twin (--plant quadrotor-rate) finds its streams by their PX4 names when -s "
    "and -m are left out, and replays the flight when --start/--end are.")]
MeasuredOpt = Annotated[list[str] | None, typer.Option(
    "-m", "--measured", metavar="[NAME=]SELECTOR", show_default="none",
    help="The measured state of the setpoint of the same NAME (selectors and transforms as -s); unnamed, "
    "it is the only setpoint's. A NAME that is no setpoint's is an error.")]
FilterOpt = Annotated[list[str], typer.Option(
    "-f", "--filter", metavar="NAME[:key=value,...]",
    help="A reference generator, e.g. mcs:ratio=0.06, mcs:h=0.05, fd:tau=0.02,tau2=0.99, bd; "
    "label=TEXT names its outputs. Repeatable. See `mcs-replay filters`.")]
LogArg = Annotated[Path, typer.Argument(
    help="A log: MCAP (JSON, ROS 2, protobuf), PX4 ULog or a folder of its ulog2csv CSVs, ROS 1 .bag, "
         "rosbag2 .db3 or folder, or CSV.")]
LogsArg = Annotated[list[Path], typer.Argument(
    help="One or more logs (MCAP, ULog, ulog2csv folder, ROS bag or CSV), read with the same selectors.")]
QuietOpt = Annotated[bool, typer.Option("--quiet", "-q", help="No progress on stderr.")]


PlantOpt = Annotated[str, typer.Option(
    "--plant",
    help="helicopter, quadrotor, or quadrotor-rate (your multicopter's rate loop: --plant-params from fit).")]
SetpointModeOpt = Annotated[str | None, typer.Option(
    "--mode", metavar="position|attitude|rate", show_default="position",
    help="Quadrotor: position (setpoints x, y, z, yaw), attitude (roll, pitch, yaw, z) or rate (roll_rate, "
    "pitch_rate, yaw_rate: body rates, PX4's vehicle_rates_setpoint).")]
FrameOpt = Annotated[str | None, typer.Option(
    "--frame", metavar="enu|ned", show_default="from the log",
    help="The frame of the log's signals (quadrotor): ned (PX4: NED world, FRD body) or enu (z up: ENU "
    "world, FLU body, the model's). Default: ned for a ULog or PX4 topics (vehicle_*, /fmu/...), else enu. "
    "NED is turned half a turn about x into the model (y, z, pitch, yaw and the pitch/yaw rates change "
    "sign); every output is written back in the log's frame and says which.")]
KinematicsOpt = Annotated[str | None, typer.Option(
    "--kinematics", metavar="exact|paper", show_default="exact (or the --plant-params file's)",
    help="Quadrotor attitude kinematics: exact (quaternion rigid body, for flown logs) or paper (Euler "
    "rates = body rates, the paper's near-hover model, as reproduce uses).")]
CompareOpt = Annotated[str, typer.Option(
    "--mode-compare", help="fair: every run gets the measured rate the same way (default); paper: the "
    "conventional controller differentiates the whole error, as the paper's Sec. III-A.")]
NoiseOpt = Annotated[str | None, typer.Option(
    "--noise", metavar="sensor=S,process=P", show_default="none",
    help="Closed loop: Gaussian noise std on every measured state "
    "and on the actuator commands (the same sequence for every run).")]
SeedOpt = Annotated[int, typer.Option("--seed", help="Seed of the noise (the same for every run).")]
PlantParamsOpt = Annotated[Path | None, typer.Option(
    "--plant-params", show_default="the plant's defaults",
    help="A TOML file of plant parameters, overriding the defaults (e.g. from mcs-replay "
    "fit).")]


StepsOpt = Annotated[str | None, typer.Option(
    "--steps", metavar="KEY=VALUE,...", show_default="min_amplitude=0.1,min_amplitude_abs=1e-06,"
    "max_rise_s=0.2,min_hold_s=0.5,hold_band=0.02",
    help="What counts as a step of a setpoint, for the step metrics (overshoot, rise and settling time): "
    "min_amplitude (fraction of the setpoint's range), min_amplitude_abs (its unit), max_rise_s (s to reach "
    "the new level), min_hold_s (s both levels are held), hold_band (fraction of the step the levels stay "
    "within). A setpoint without such a step has these metrics undefined, with the reason.")]


def step_detection(text: str | None) -> Any:
    """Parse ``--steps`` (:func:`mcs_replay.metrics.parse_step_detection`).

    Parameters
    ----------
    text : str or None
        ``KEY=VALUE,...``; None: the defaults.

    Returns
    -------
    StepDetection
        The thresholds.
    """
    from ..metrics import parse_step_detection

    return parse_step_detection(text)


def compare_mode(text: str) -> CompareMode:
    """Parse ``--mode-compare``.

    Parameters
    ----------
    text : str
        ``fair`` or ``paper``.

    Raises
    ------
    SpecError
        For anything else.
    """
    from ..exceptions import SpecError
    from ..sim import CompareMode

    try:
        return CompareMode(text)
    except ValueError:
        raise SpecError(f"unknown comparison mode {text!r} (fair or paper)", where="--mode-compare") from None


def signal_specs(texts: Sequence[str] | None) -> list[SignalSpec]:
    """Parse ``-s``/``-m`` arguments (:func:`mcs_replay.signals.parse_signal_spec`).

    Parameters
    ----------
    texts : sequence of str or None
        The arguments; None: none given.
    """
    from ..signals import parse_signal_spec

    return [parse_signal_spec(t) for t in texts or []]


def with_parameters(func: F, params: Sequence[inspect.Parameter], wrapper: Callable[..., Any]) -> F:
    """Give ``wrapper`` the name and docstring of ``func`` and the signature ``params``, for typer.

    Parameters
    ----------
    func : callable
        The command wrapped.
    params : sequence of inspect.Parameter
        The parameters typer is to see (annotated with their ``typer.Option``).
    wrapper : callable
        What typer calls with them.

    Returns
    -------
    callable
        ``wrapper``, ready for ``@app.command()``.
    """
    functools.update_wrapper(wrapper, func)
    wrapper.__signature__ = inspect.signature(func, eval_str=True).replace(parameters=list(params))  # type: ignore[attr-defined]
    wrapper.__annotations__ = {p.name: p.annotation for p in params}
    del wrapper.__wrapped__  # typer must see the new signature, not the wrapped one
    return wrapper  # type: ignore[return-value]


_DECLARED_DEFAULTS: dict[str, str] = {
    "rate_hz": "the plant's control rate, or inferred", "start_s": "the log's start",
    "end_s": "the log's end", "time_column": "t, time or timestamp",
}
"""What a declared option's None default means, for --help (a field's metadata ``show_default`` wins)."""


def _declared_options(cls: type, names: Collection[str] | None) -> list[inspect.Parameter]:
    """One keyword parameter per field of ``cls`` (or of those in ``names``), with its declared option."""
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        if names is None or f.name in names:
            m = f.metadata
            shown = m.get("show_default", _DECLARED_DEFAULTS.get(f.name, True))
            option = typer.Option(*m["flags"], help=m["help"], metavar=m.get("metavar"), show_default=shown)
            out.append(inspect.Parameter(f.name, inspect.Parameter.KEYWORD_ONLY, default=f.default,
                                         annotation=Annotated[hints[f.name], option]))
    return out


def log_options(*, read: Collection[str] | None = None, window: bool = True) -> Callable[[F], F]:
    """Add the reading options and the window to a command, which takes ``read`` and ``window`` instead.

    The options go before ``--quiet`` (or last); the command is called with a
    :class:`~mcs_replay.io.ReadOptions` as ``read`` and, with ``window``, a
    :class:`~mcs_replay.ticks.Window` as ``window``. A command with a ``limits`` parameter also gets
    the preflight's options (``--force``, ``--memory-budget``) as a
    :class:`~mcs_replay.jobs.preflight.JobLimits` there.

    Parameters
    ----------
    read : collection of str, optional
        The ReadOptions fields to offer (the others keep their defaults); None: every one.
    window : bool
        Offer ``--rate``, ``--start`` and ``--end`` too.

    Returns
    -------
    callable
        The decorator.
    """
    def decorate(func: F) -> F:
        groups = [("read", ReadOptions, read), *([("window", Window, None)] if window else []),
                  *([("limits", JobLimits, None)] if "limits" in inspect.signature(func).parameters else [])]
        added = {arg: _declared_options(cls, names) for arg, cls, names in groups}
        own = [p.replace(kind=inspect.Parameter.KEYWORD_ONLY)
               for p in inspect.signature(func, eval_str=True).parameters.values() if p.name not in added]
        at = next((i for i, p in enumerate(own) if p.name == "quiet"), len(own))

        def wrapper(*args: Any, **kwargs: Any) -> Any:
            for arg, cls, _ in groups:
                kwargs[arg] = cls(**{p.name: kwargs.pop(p.name) for p in added[arg]})
            return func(*args, **kwargs)

        new = [p for ps in added.values() for p in ps]
        return with_parameters(func, [*own[:at], *new, *own[at:]], wrapper)

    return decorate


def preflight(logs: Sequence[Path], outputs: Sequence[tuple[str, Path | None, tuple[str, ...]]], *,
              read: ReadOptions, window: Window, limits: JobLimits, signals: int, generators: int,
              runs: int = 0, plant_rate_hz: float | None = None) -> None:
    """The preflight of a command with several logs (sweep, tune, fit): every output path, then each log's
    job size, before any log is read.

    Call it first thing in the command, before the job (the filter and replay jobs run the same checks
    themselves). A log whose duration cannot be had cheaply (ULog, bags) is not size-checked here.

    Parameters
    ----------
    logs : sequence of Path
        The inputs.
    outputs : sequence of (str, Path or None, tuple of str)
        Each output as (its flag, its path or None if not asked for, the suffixes it may end in).
    read : ReadOptions
        How the logs are read.
    window : Window
        The rate and the window.
    limits : JobLimits
        ``--force`` and ``--memory-budget``.
    signals : int
        Setpoints (or the plant's axes).
    generators : int
        Generator settings evaluated per signal (a sweep's grid size; tune: the particles).
    runs : int
        Closed-loop runs per log (0: open loop).
    plant_rate_hz : float, optional
        The plant's control rate, the tick rate when ``--rate`` is not given.

    Raises
    ------
    OutputError
        A bad output path (:func:`mcs_replay.io.atomic.check_outputs`).
    SpecError
        A job refused for its size (:func:`mcs_replay.jobs.preflight.check_job_size`).
    """
    from ..io.atomic import OutputPath, check_outputs
    from ..io.probe import probe_log
    from ..jobs.preflight import check_job_size

    check_outputs([OutputPath(p, flag, suffixes) for flag, p, suffixes in outputs], logs)
    paths = [p for _, p, _ in outputs if p is not None]
    rate = window.rate_hz if window.rate_hz is not None else plant_rate_hz
    for log in logs:
        check_job_size(probe_log(log, read), rate_hz=rate, start_s=window.start_s, end_s=window.end_s,
                       signals=signals, generators=generators, runs=runs, outputs=paths, limits=limits,
                       source=str(log))
