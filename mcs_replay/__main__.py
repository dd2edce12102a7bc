"""``python -m mcs_replay`` (and the ``mcs-replay`` script) runs the CLI: :func:`entry`."""

from __future__ import annotations

import sys

__all__ = ["entry", "main"]


def entry() -> None:
    """The process's entry: catch the stop signals first, then import the CLI and run it.

    A SIGINT, SIGTERM or SIGHUP while the CLI's modules are imported gives the same line and exit
    status (128 + the signal's number) as one during the command.
    """
    from ._hooks import SIGNALS, catch_stop_signals, ignore_stop_signals, stop_message

    catch_stop_signals()
    try:
        from .cli.app import main as cli_main

        cli_main(process=True)
    except KeyboardInterrupt:  # during the imports, or outside the command's own handling
        import signal

        ignore_stop_signals()
        sys.stderr.write(stop_message(SIGNALS.last or signal.SIGINT) + "\n")
        sys.exit(128 + (SIGNALS.last or signal.SIGINT))


def main() -> None:
    """The CLI, in process (:func:`mcs_replay.cli.main`)."""
    from .cli import main as cli_main

    cli_main()


if __name__ == "__main__":  # worker processes that import this module must not run the CLI
    entry()
