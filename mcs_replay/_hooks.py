"""Stop signals, handled the same at every moment of a process; and named stages where a test makes the
process signal itself (no sleeps, no races).

:func:`catch_stop_signals` routes SIGINT, SIGTERM and SIGHUP to :func:`on_stop_signal`, which raises
KeyboardInterrupt (so every ``finally`` and every library's Ctrl-C cleanup runs) -- except while
:data:`SIGNALS` is held (the final renames of a command's outputs, :mod:`mcs_replay.io.atomic`): then
the signal waits in ``SIGNALS.pending`` until they are done or undone. ``python -m mcs_replay``
installs it before it imports anything else, so a signal during the imports is handled too. Python
runs a signal handler between two bytecodes of the main thread: during compiled code (a numba kernel,
pandas' C parser) it runs when that returns, so the exit status is the same, only later.

``MCS_REPLAY_SIGNAL_AT=STAGE=SIGNAME`` (e.g. ``write=SIGTERM``; ``STAGE:N=SIGNAME`` for the N-th time the
stage is reached, from 1) makes the process send itself SIGNAME when it reaches STAGE, as a user's
``kill`` or Ctrl-C at that moment would. Unset (always, outside the tests), :func:`at_stage` does
nothing. The stages: ``import`` (the CLI's modules are being imported), ``read`` (the log is about to be
read), ``work`` (about to run the generators or the plant), ``write`` (an output is written into its
temporary file, not yet renamed), ``commit`` (after each rename of the final renames), ``done`` (every
output renamed, the command about to return), ``stored`` (a sweep wrote a finished piece into its results
dataset, :mod:`mcs_replay.jobs.results_store`).
"""

from __future__ import annotations

import os
import signal
from typing import Any

__all__ = ["ENV", "SIGNALS", "STOP_SIGNALS", "at_stage", "catch_stop_signals", "ignore_stop_signals",
           "on_stop_signal", "stop_message"]

ENV = "MCS_REPLAY_SIGNAL_AT"
"""The environment variable read by :func:`at_stage`."""

STOP_SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP")
"""The signals that stop a command: one line, exit status 128 + the signal's number."""


class _SignalState:
    """The last stop signal, and whether one must wait (the final renames run)."""

    def __init__(self) -> None:
        self.depth = 0
        self.pending: int | None = None
        self.last: int | None = None
        self.raising = True

    @property
    def held(self) -> bool:
        """True while a commit's renames run."""
        return self.depth > 0


SIGNALS = _SignalState()
"""``last``: the last stop signal received (None: none); ``held``/``pending``: see the module's text;
``raising``: whether the handler raises KeyboardInterrupt (True: the command's work runs) or only records
the signal in ``last`` (False: the CLI's own bookkeeping -- error lines, the final renames, the exit --
which checks ``last`` when it is done, so that no KeyboardInterrupt lands in the middle of it)."""

_seen: dict[str, int] = {}


def on_stop_signal(signum: int, _frame: Any) -> None:
    """The handler of the stop signals: KeyboardInterrupt, or wait while :data:`SIGNALS` is held.

    Parameters
    ----------
    signum : int
        The signal.
    _frame : frame
        Where the main thread was (unused).
    """
    SIGNALS.last = signum
    if SIGNALS.held:
        SIGNALS.pending = signum
        return
    if SIGNALS.raising:
        raise KeyboardInterrupt


def catch_stop_signals(handler: Any = on_stop_signal) -> dict[int, Any]:
    """Route the stop signals to ``handler``; return the handlers they had (a signal ignored, as under
    ``nohup``, stays ignored).

    Parameters
    ----------
    handler : callable
        The new handler.
    """
    before: dict[int, Any] = {}
    for name in STOP_SIGNALS:
        sig = getattr(signal, name, None)
        if sig is None:
            continue
        try:
            old = signal.getsignal(sig)
            if old is not signal.SIG_IGN:
                signal.signal(sig, handler)
                before[sig] = old
        except ValueError:  # not the main thread (called from a library user's thread)
            break
    return before


def ignore_stop_signals() -> None:
    """Ignore the stop signals from now on (the work is done and written: the exit status is decided)."""
    for name in STOP_SIGNALS:
        sig = getattr(signal, name, None)
        if sig is not None:
            try:
                signal.signal(sig, signal.SIG_IGN)
            except ValueError:
                return


def stop_message(signum: int, written: bool = False) -> str:
    """The line a stopped command ends with.

    Parameters
    ----------
    signum : int
        The signal.
    written : bool
        Whether every output had been written (renamed) when it came.
    """
    name = signal.Signals(signum).name
    if written:
        return f"mcs-replay: interrupted by {name} after every output was written"
    return f"mcs-replay: interrupted by {name}; unfinished outputs were not written"


def at_stage(name: str) -> None:
    """Send this process the signal ``MCS_REPLAY_SIGNAL_AT`` names, if it names this stage.

    Parameters
    ----------
    name : str
        The stage reached.
    """
    spec = os.environ.get(ENV)
    if not spec:
        return
    stage, _, sig = spec.partition("=")
    stage, _, nth = stage.partition(":")
    if stage != name:
        return
    _seen[name] = _seen.get(name, 0) + 1
    if _seen[name] != (int(nth) if nth else 1):
        return
    signal.raise_signal(getattr(signal, sig))
