"""The ``init`` command: a starter session file for a log."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ..io import ReadOptions
from .app import app
from .common import LogArg, err, log_options

__all__ = ["init"]


@app.command()
@log_options(read=("time_column", "time_unit"), window=False)
def init(
    log: LogArg,
    out: Annotated[Path, typer.Option("-o", "--out", help="The session file to write (.toml).")],
    read: ReadOptions,
    force: Annotated[bool, typer.Option("--force", help="Overwrite the file if it exists.")] = False,
) -> None:
    """Write a commented session file from what `info` finds: likely setpoint/state pairs, rate, filters.

    Example: mcs-replay init samples/joystick_session.mcap -o session.toml, then
    mcs-replay filter samples/joystick_session.mcap --config session.toml -o out.mcap
    """
    from ..exceptions import OutputError
    from ..io.atomic import OutputPath, atomic_output, check_outputs
    from ..io.readers import log_info
    from .session import closed_loop_choice, load_session, replayable_pairs, starter_text

    if out.suffix.lower() != ".toml":
        raise OutputError("a session file is .toml", source=str(out))
    if out.exists() and not force:
        raise OutputError("exists (give --force to overwrite it)", source=str(out))
    check_outputs([OutputPath(out, "-o", (".toml",), "the session file")], [log])  # before reading
    data = log_info(log, read)
    text = starter_text(data, str(log), time_column=read.time_column, time_unit=read.time_unit.value)
    with atomic_output(out) as tmp:
        tmp.write_text(text, encoding="utf-8")
        load_session(tmp)  # what init writes must load back
    pairs = data.get("pairs") or []
    choice = closed_loop_choice(replayable_pairs(data))
    if choice is not None:
        pairs = choice[1]
    err(f"mcs-replay: wrote {out}: {len(pairs)} setpoint{'s' if len(pairs) != 1 else ''}"
        + (f" ({', '.join(p['name'] for p in pairs)})" if pairs else " (none found: edit the file)")
        + (f", the quadrotor's {choice[0]} mode" if choice is not None else "")
        + f"; use it with --config {out}")
