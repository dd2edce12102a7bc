"""The ``mcs-replay`` command line.

Parses arguments, calls the application layer, prints results. Heavy modules
(numpy, numba, mcap, rerun, pandas) are imported inside the commands, so that
``mcs-replay --help`` starts fast. One module per group of commands; each
registers its commands on :data:`app` when imported here.
"""

from __future__ import annotations

from . import export_cmd, filter_cmds, fit_cmd, init_cmd, replay_cmds, sweep_cmds, tune_cmds  # noqa: F401 - importing registers the commands
from .app import app, main

__all__ = ["app", "main"]
