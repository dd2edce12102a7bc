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

import re
import signal
import sys
import traceback
import warnings
from collections.abc import Sequence
from typing import Annotated, Any

import typer

from .. import __version__
from .._hooks import SIGNALS, at_stage, catch_stop_signals, on_stop_signal, stop_message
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
    committed: bool = False  # every output of the command renamed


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
    # mcs_replay._hooks.on_stop_signal: while the command's work runs, KeyboardInterrupt whatever the
    # signal (every `finally` and every library's Ctrl-C cleanup runs; io/atomic.py removes the temporary
    # files of the outputs; Typer turns it into an exit, which _command turns back). Outside it (error
    # lines, the final renames, the exit) the signal is only recorded, and _run stops when it is done.
    State.signal = signum
    on_stop_signal(signum, frame)


def _catch_signals() -> dict[int, Any]:
    """Route the stop signals to :func:`_on_signal`; return the handlers they had."""
    return catch_stop_signals(_on_signal)


def _stopped(signum: int) -> None:
    SIGNALS.raising = False  # a second Ctrl-C must not cut the message
    _err(stop_message(signum, written=State.committed))
    sys.exit(128 + signum)


def main(argv: Sequence[str] | None = None, *, process: bool = False) -> None:
    """Run the CLI; map package errors to one line on stderr and exit status 2.

    Parameters
    ----------
    argv : sequence of str, optional
        The arguments (default ``sys.argv[1:]``).
    process : bool
        The process's own run (``python -m mcs_replay``, the ``mcs-replay`` script): the stop signals
        stay caught to the end (:func:`mcs_replay.__main__.entry` ignores them once the exit status is
        decided). False (a caller's in-process run): the caller's handlers are put back at the end.
    """
    SIGNALS.raising = False  # until the command's work starts (_command): a signal is recorded, not raised
    from ..exceptions import McsReplayWarning

    warnings.showwarning = _show_warning
    warnings.simplefilter("always", McsReplayWarning)
    args = _global_first(list(sys.argv[1:] if argv is None else argv))
    State.argv = args
    State.signal = SIGNALS.last if process else None  # a signal during the imports counts
    if not process:
        SIGNALS.last = None
    State.committed = False
    State.process = process
    from .common import take_stdout

    take_stdout(False)
    State.warned = set()
    handlers = _catch_signals()
    try:
        _run(args)
    finally:
        if not process:  # main() called in-process (tests): leave the caller's handlers
            SIGNALS.raising = True
            for sig, old in handlers.items():
                signal.signal(sig, old if old is not None else signal.SIG_DFL)


_ADDRESS_RE = re.compile(r"^([a-z][a-z0-9+.-]*://|[\w.-]+:\d+(/.*)?$)", re.IGNORECASE)


def _connect_default(args: list[str]) -> list[str]:
    """``--connect`` with no address (last, or before another option or a path) gets Rerun's default."""
    from .common import DEFAULT_CONNECT

    end = args.index("--") if "--" in args else len(args)
    out = []
    for i, a in enumerate(args):
        out.append(a)
        if i < end and a == "--connect" and (i + 1 >= end or not _ADDRESS_RE.match(args[i + 1])):
            out.append(DEFAULT_CONNECT)
    return out


def _global_first(args: list[str]) -> list[str]:
    """``--debug`` anywhere before a ``--`` (after the subcommand too) goes first, where the root takes it."""
    args = _connect_default(args)
    end = args.index("--") if "--" in args else len(args)
    if "--debug" not in args[:end]:
        return args
    return ["--debug", *(a for i, a in enumerate(args) if not (i < end and a == "--debug"))]


def _committed() -> None:
    """Every output renamed (called while the stop signals are still held)."""
    State.committed = True


def _command(args: list[str]) -> None:
    """Run the typer app with the stop signals raising KeyboardInterrupt; return on exit status 0.

    Typer turns a KeyboardInterrupt into an exit: back into KeyboardInterrupt here, so that the output set
    around discards every output.
    """
    if SIGNALS.last is not None:  # stopped before the work began (during the imports)
        raise KeyboardInterrupt
    SIGNALS.raising = True
    try:
        app(args=args, prog_name="mcs-replay")  # Typer handles usage errors itself (exit 2)
    except SystemExit as e:
        SIGNALS.raising = False
        if SIGNALS.last is not None:
            raise KeyboardInterrupt from None
        if e.code not in (0, None):
            raise
    except BrokenPipeError:  # stdout closed while the tables print (| head): the outputs stand
        pass
    finally:
        SIGNALS.raising = False


def _run(args: list[str]) -> None:
    try:
        with output_set(on_commit=_committed):  # every output of the command, renamed together at the end
            _command(args)
        SIGNALS.raising = True  # the test hook's "done": as a signal landing between the renames and exit
        at_stage("done")
        SIGNALS.raising = False
    except SystemExit:  # a usage error (typer's exit 2), --help, --version
        SIGNALS.raising = False
        if SIGNALS.last is not None:
            _stopped(SIGNALS.last)
        raise
    except McsReplayError as e:
        if SIGNALS.last is not None:
            _stopped(SIGNALS.last)
        if State.debug:
            traceback.print_exc()
        _err(f"mcs-replay: error: {e}")
        sys.exit(2)
    except KeyboardInterrupt:
        SIGNALS.raising = False
        _stopped(SIGNALS.last or signal.SIGINT)
    except BrokenPipeError:
        sys.exit(0)
    except Exception as e:  # a bug: say so in one line unless --debug
        if SIGNALS.last is not None:
            _stopped(SIGNALS.last)
        if State.debug:
            raise
        _err(f"mcs-replay: internal error: {type(e).__name__}: {e} (run with --debug for the traceback)")
        sys.exit(1)
    if SIGNALS.last is not None:  # came while the outputs were renamed or after: stop all the same
        _stopped(SIGNALS.last)
    sys.exit(0)
