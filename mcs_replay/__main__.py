"""``python -m mcs_replay`` (and the ``mcs-replay`` script) runs the CLI: :func:`entry`."""

from __future__ import annotations

import sys

__all__ = ["entry", "main"]


def entry() -> None:
    """The process's entry: catch the stop signals first, then import the CLI and run it.

    A SIGINT, SIGTERM or SIGHUP while the CLI's modules are imported gives the same line and exit status
    (128 + the signal's number) as one during the command. Once the exit status is decided, the stop
    signals are ignored (Python's own shutdown would otherwise restore their default action: killed,
    whatever the status).
    """
    import signal

    from ._hooks import SIGNALS, catch_stop_signals, ignore_stop_signals, stop_message

    catch_stop_signals()
    code: object = 0
    try:
        from .cli.app import main as cli_main

        cli_main(process=True)
    except SystemExit as e:
        code = e.code
    except KeyboardInterrupt:  # during the imports
        SIGNALS.raising = False
        sig = SIGNALS.last or signal.SIGINT
        sys.stderr.write(stop_message(sig) + "\n")
        code = 128 + sig
    ignore_stop_signals()
    sys.exit(code)


def main() -> None:
    """The CLI, in process (:func:`mcs_replay.cli.main`)."""
    from .cli import main as cli_main

    cli_main()


if __name__ == "__main__":  # worker processes that import this module must not run the CLI
    entry()
