"""The ``mcs-replay`` application object, its global options and the error mapping.

Every :class:`~mcs_replay.exceptions.McsReplayError` becomes one line on stderr
and exit status 2; ``--debug`` adds the traceback. SIGINT, SIGTERM and SIGHUP stop the command the way
Ctrl-C does (so every unfinished output's temporary file is removed), with one line and exit status
128 + the signal's number, whenever they land (:mod:`mcs_replay._hooks`): during the imports, the
reading, the work, the writing, the final renames (which are then undone). Every command's outputs are
one output set (:func:`mcs_replay.io.atomic.output_set`): written to temporary files, renamed together
when the command has succeeded. Once they are renamed, the process (``python -m mcs_replay``) ignores
the stop signals: the work is done, the exit status is the command's.
"""

from __future__ import annotations

import signal
import sys
import traceback
import warnings
from collections.abc import Sequence
from typing import Annotated, Any

import typer

from .. import __version__
from .._hooks import SIGNALS, at_stage, catch_stop_signals, ignore_stop_signals, stop_message
from ..exceptions import McsReplayError
from ..io.atomic import output_set

at_stage("import")

__all__ = ["State", "app", "main"]

app = typer.Typer(
    name="mcs-replay",
    help="Rerun recorded setpoints causally through the Modified Cubic Spline generator and "
    "conventional derivative filters; replay them through plant models; write augmented MCAP, CSV "
    "and Rerun recordings.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # help texts are plain: `mcs-replay[cluster]`, `Roll [rad]` shown as written
    context_settings={"help_option_names": ["-h", "--help"]},
)


class State:
    """What the global options set, for the commands."""

    debug = False
    argv: list[str] = []  # noqa: RUF012 - the arguments main() was called with
    warned: set[str] = set()  # noqa: RUF012 - the warnings shown in this run (each is shown once)
    signal: int | None = None  # the signal that stopped the command, if one did
    process: bool = False  # main() is the process's (python -m mcs_replay), not a caller's in-process


def _version(value: bool) -> None:
    if value:
        typer.echo(f"mcs-replay {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True,
                                          help="Show the version and exit.")] = False,
    debug: Annotated[bool, typer.Option("--debug", help="Show tracebacks on errors.")] = False,
) -> None:
    State.debug = debug


def _err(text: str) -> None:
    typer.echo(text, err=True)


def _show_warning(message: Warning | str, category: type[Warning], filename: str, lineno: int,
                  file: Any = None, line: str | None = None) -> None:
    text = str(message)
    if text in State.warned:  # e.g. one generator's ratio warning from each axis and each run
        return
    State.warned.add(text)
    _err(f"mcs-replay: warning: {text}")


def _on_signal(signum: int, frame: Any) -> None:
    # KeyboardInterrupt, whatever the signal (mcs_replay._hooks.on_stop_signal): every `finally` and every
    # library's Ctrl-C cleanup runs (io/atomic.py removes the temporary files of the outputs). Typer turns
    # it into exit 130; main() then says which signal it was and exits with its own status. During the
    # final renames it waits until they are done and undone.
    State.signal = signum
    from .._hooks import on_stop_signal

    on_stop_signal(signum, frame)


def _catch_signals() -> dict[int, Any]:
    """Route the stop signals to :func:`_on_signal`; return the handlers they had."""
    return catch_stop_signals(_on_signal)


def _stopped(signum: int) -> None:
    if State.process:
        ignore_stop_signals()  # a second Ctrl-C must not cut the message
    _err(stop_message(signum))
    sys.exit(128 + signum)


def main(argv: Sequence[str] | None = None, *, process: bool = False) -> None:
    """Run the CLI; map package errors to one line on stderr and exit status 2.

    Parameters
    ----------
    argv : sequence of str, optional
        The arguments (default ``sys.argv[1:]``).
    process : bool
        The process's own run (``python -m mcs_replay``, the ``mcs-replay`` script): the stop signals
        stay caught to the end, and are ignored once the outputs are renamed. False (a caller's
        in-process run): the caller's handlers are put back at the end.
    """
    from ..exceptions import McsReplayWarning

    warnings.showwarning = _show_warning
    warnings.simplefilter("always", McsReplayWarning)
    args = _global_first(list(sys.argv[1:] if argv is None else argv))
    State.argv = args
    State.signal = None
    SIGNALS.last = None
    State.process = process
    State.warned = set()
    handlers = _catch_signals()
    try:
        _run(args)
    finally:
        if not process:  # main() called in-process (tests): leave the caller's handlers
            for sig, old in handlers.items():
                signal.signal(sig, old if old is not None else signal.SIG_DFL)


def _global_first(args: list[str]) -> list[str]:
    """``--debug`` anywhere before a ``--`` (after the subcommand too) goes first, where the root takes it."""
    end = args.index("--") if "--" in args else len(args)
    if "--debug" not in args[:end]:
        return args
    return ["--debug", *(a for i, a in enumerate(args) if not (i < end and a == "--debug"))]


def _committed() -> None:
    """Every output renamed: a stop signal now finds the work done (the process ignores it)."""
    if State.process:
        ignore_stop_signals()


def _run(args: list[str]) -> None:
    try:
        broken = False
        with output_set(on_commit=_committed):  # every output of the command, renamed together at the end
            try:
                app(args=args, prog_name="mcs-replay")  # Typer handles usage errors itself (exit 2)
            except BrokenPipeError:  # stdout closed while the tables print (| head): the outputs stand
                broken = True
            finally:
                if State.signal is None and SIGNALS.last is not None:
                    State.signal = SIGNALS.last
        at_stage("done")
        if broken:
            sys.exit(0)
    except SystemExit as e:
        if e.code in (0, None):
            at_stage("done")
        if State.signal is not None:
            _stopped(State.signal)
        raise
    except McsReplayError as e:
        if State.debug:
            traceback.print_exc()
        _err(f"mcs-replay: error: {e}")
        sys.exit(2)
    except KeyboardInterrupt:
        _stopped(State.signal or signal.SIGINT)
    except BrokenPipeError:
        sys.exit(0)
    except Exception as e:  # a bug: say so in one line unless --debug
        if State.debug:
            raise
        _err(f"mcs-replay: internal error: {type(e).__name__}: {e} (run with --debug for the traceback)")
        sys.exit(1)


