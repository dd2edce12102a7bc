"""What the commands share: option types, progress on stderr, tables on stdout."""

from __future__ import annotations

import sys
from typing import Annotated, Any

import typer

from ..io import TimeSource, TimeUnit

__all__ = ["FilterOpt", "MeasuredOpt", "ProgressBar", "RateOpt", "RecoverOpt", "SetpointOpt", "SkipBadOpt",
           "Stages", "TimeColumnOpt", "TimeSourceOpt", "TimeUnitOpt",
           "console", "err", "fmt"]


def console() -> Any:
    """A console for stdout: the terminal's width, or a wide page when stdout is a file or a pipe."""
    from rich.console import Console

    return Console(soft_wrap=True, width=None if sys.stdout.isatty() else 160)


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

        return Console(stderr=True).status("starting")

    def _show(self, msg: str) -> None:
        self._live.update(msg)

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

        live = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                        TextColumn(self.unit), TimeElapsedColumn(), console=Console(stderr=True),
                        transient=True)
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


SetpointOpt = Annotated[list[str], typer.Option(
    "-s", "--setpoint", metavar="[NAME=]SELECTOR[*SCALE]",
    help="A setpoint stream: a CSV column or an MCAP message path such as /joy.axes[1]; "
    "repeatable. SCALE multiplies every sample (e.g. stick [-1, 1] -> rad).")]
MeasuredOpt = Annotated[list[str] | None, typer.Option(
    "-m", "--measured", metavar="[NAME=]SELECTOR",
    help="The measured state of the setpoint of the same NAME (or of the only setpoint).")]
FilterOpt = Annotated[list[str], typer.Option(
    "-f", "--filter", metavar="NAME[:key=value,...]",
    help="A reference generator, e.g. mcs:ratio=0.06, mcs:h=0.05, fd:tau=0.02,tau2=0.99, bd; "
    "label=TEXT names its outputs. Repeatable. See `mcs-replay filters`.")]
RateOpt = Annotated[float | None, typer.Option(
    "--rate", metavar="HZ", help="Control rate; default: the setpoints' median sample interval.")]
TimeColumnOpt = Annotated[str | None, typer.Option(
    "--time-column", help="CSV: the time column (default: t, time or timestamp).")]
TimeUnitOpt = Annotated[TimeUnit, typer.Option("--time-unit", help="CSV: the time column's unit.")]
TimeSourceOpt = Annotated[TimeSource, typer.Option(
    "--time-source", help="MCAP: time each sample by the record's log_time, or by the message's own "
    "header stamp (ROS 2 header.stamp, protobuf timestamp).")]


RecoverOpt = Annotated[bool, typer.Option(
    "--recover", help="MCAP and ULog: if the log is damaged (truncated, corrupt), process the intact "
    "part -- every message before the damage -- and say what was lost, instead of stopping.")]
SkipBadOpt = Annotated[bool, typer.Option(
    "--skip-bad", help="Drop non-finite samples (NaN, inf, empty cells, JSON null) and count them, instead "
    "of stopping at the first.")]
