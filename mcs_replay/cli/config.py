"""``--config SESSION.toml`` for every command that processes a log, in one place.

:func:`with_session` adds the option to a command. The option is eager: click
reads it before the command's other parameters and its callback loads the file
(:func:`mcs_replay.cli.session.load_session`) into ``ctx.default_map``, so each key
becomes the default of the option of the same long name. A flag on the command
line therefore wins, and a list option given on the command line (``-s``,
``-m``, ``-f``, ``--run``) replaces the file's list as a whole. Keys a command
has no option for are left alone, so one file serves every command.

``[gains]`` is not a plain default: in closed loop (``--plant`` set) the gains
fill in what each ``--run`` (replay, tune's start) or sweep grid (``-f``) does
not set itself -- ``[gains.NAME]`` for the runs of filter NAME, the numbers at
the top of ``[gains]`` for every run (sweep: as ``--gains``). ``--gains`` on the
command line replaces the file's ``[gains]`` as a whole.

What an output records as its command line is the equivalent one without the
file: the session's keys written out as flags.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from contextvars import ContextVar
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer

from .common import log_options, with_parameters

__all__ = ["ConfigOpt", "log_command", "log_entries", "per_log_options", "with_session"]

F = TypeVar("F", bound=Callable[..., Any])


@dataclass
class _Use:
    """The loaded session of one command call and the single-valued options it gave a list to."""

    session: Any
    ctx: typer.Context
    lists: dict[str, tuple[str, int]] = field(default_factory=dict)  # param name -> (key, entries)


# The session of the command being parsed: set by the --config callback (which click runs, eagerly, for
# every call, given or not), read by the command's wrapper. A context variable rather than a typer.Context
# parameter, so that the commands' signatures gain only --config.
_ACTIVE: ContextVar[_Use | None] = ContextVar("mcs_replay_session", default=None)
# The session's [[logs]] entries the running command takes its logs from (empty: the command line named them)
_ENTRIES: ContextVar[tuple[Any, ...]] = ContextVar("mcs_replay_log_entries", default=())


def log_entries() -> tuple[Any, ...]:
    """The ``[[logs]]`` entries (:class:`~mcs_replay.cli.session.LogEntry`) of the running command's session,
    when its logs come from them; empty when the command line names the logs (which replaces the list)."""
    return _ENTRIES.get()


def _long_options(command: Any) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for p in command.params:
        for o in p.opts:
            if o.startswith("--"):
                out[o[2:]] = p
    return out


def _load(ctx: typer.Context, param: typer.CallbackParam, value: Path | None) -> Path | None:
    _ACTIVE.set(None)
    if value is None:
        return None
    from .session import load_session

    session = load_session(value)
    use = _Use(session, ctx)
    options = _long_options(ctx.command)
    defaults: dict[str, Any] = {}
    for name, v in session.options().items():
        p = options.get(name)
        if p is None or p.name == param.name or name == "gains" or p.name is None:
            continue
        if isinstance(v, list) and not getattr(p, "multiple", False):
            if len(v) > 1:
                use.lists[p.name] = (name, len(v))
            v = v[0]
        defaults[p.name] = v
    logs = next((p for p in ctx.command.params if p.name == "logs"), None)
    if session.logs and logs is not None:  # [[logs]]: the logs when the command line names none
        defaults["logs"] = [str(e.path) for e in session.logs]
    ctx.default_map = {**(ctx.default_map or {}), **defaults}
    _ACTIVE.set(use)
    return value


ConfigOpt = Annotated[Path | None, typer.Option(
    "--config", metavar="SESSION.toml", is_eager=True, callback=_load, show_default="none",
    help="A session file (TOML; see `mcs-replay init`): its keys are this command's long options, and "
    "flags given here override them.")]


def _source(ctx: typer.Context, name: str) -> str:
    """Where a parameter's value came from (COMMANDLINE, DEFAULT_MAP, DEFAULT...), by the enum's name:
    typer may bundle its own click, whose ParameterSource is not click's."""
    src = ctx.get_parameter_source(name)
    return getattr(src, "name", "")


def _apply(use: _Use, kwargs: dict[str, Any]) -> set[str]:
    """Check the single-valued options and fill in the session's gains; return the parameters changed."""
    from ..exceptions import SpecError
    from .session import spec_filter_name, spec_with_gains

    session, ctx = use.session, use.ctx
    for pname, (key, n) in use.lists.items():
        if _source(ctx, pname) == "DEFAULT_MAP":
            raise SpecError(f"this command takes one --{key}; the file lists {n} (give --{key} on the "
                            "command line)", source=str(session.path), where=f"key {key!r}")
    options = _long_options(ctx.command)
    plant, gains_opt = options.get("plant"), options.get("gains")
    if not session.has_gains or plant is None or kwargs.get(plant.name or "") is None:
        return set()
    if gains_opt is not None and gains_opt.name is not None:
        if _source(ctx, gains_opt.name) == "COMMANDLINE":
            return set()  # --gains replaces the file's [gains]
        changed = set()
        if session.gains:
            kwargs[gains_opt.name] = ",".join(f"{k}={v!r}" for k, v in session.gains.items())
            changed.add(gains_opt.name)
        per_filter = session.filter_gains
        grids = options.get("filter")
        if grids is not None and grids.name and per_filter:
            kwargs[grids.name] = [spec_with_gains(s, per_filter.get(spec_filter_name(s), {}))
                                  for s in kwargs.get(grids.name) or []]
            changed.add(grids.name)
        return changed
    runs = options.get("run")
    if runs is None or not runs.name:
        return set()
    value = kwargs.get(runs.name)
    if isinstance(value, str):
        kwargs[runs.name] = spec_with_gains(value, session.gains_for(spec_filter_name(value)))
    elif value:
        kwargs[runs.name] = [spec_with_gains(s, session.gains_for(spec_filter_name(s))) for s in value]
    return {runs.name}


def _text(v: Any) -> str:
    return str(v.value) if isinstance(v, Enum) else str(v)


def _equivalent_argv(ctx: typer.Context, kwargs: dict[str, Any], changed: set[str]) -> list[str]:
    """The command's arguments with the session's keys written out as flags (and no --config): what an
    output records as the command line, so that it reproduces the run without the file."""
    positional: list[str] = []
    flags: list[str] = []
    for p in ctx.command.params:
        if p.name is None or p.name == "config" or p.name not in kwargs:
            continue
        if _source(ctx, p.name) not in ("COMMANDLINE", "DEFAULT_MAP") and p.name not in changed:
            continue
        v = kwargs[p.name]
        if getattr(p, "param_type_name", "") == "argument":
            positional += [_text(x) for x in v] if isinstance(v, (list, tuple)) else [_text(v)]
            continue
        opt = next((o for o in p.opts if o.startswith("--")), p.opts[0])
        if getattr(p, "is_flag", False):
            if v:
                flags.append(opt)
            elif getattr(p, "secondary_opts", None):
                flags.append(p.secondary_opts[0])
        elif isinstance(v, (list, tuple)):
            for x in v:
                flags += [opt, _text(x)]
        elif v is not None:
            flags += [opt, _text(v)]
    return [*positional, *flags]


def _record_command_line(ctx: typer.Context, kwargs: dict[str, Any], changed: set[str]) -> None:
    from .app import State

    argv = list(State.argv)
    name = ctx.info_name
    head = argv[: argv.index(name) + 1] if name in argv else [str(name)]
    State.argv = [*head, *_equivalent_argv(ctx, kwargs, changed)]


def with_session(func: F) -> F:
    """Give a typer command ``--config SESSION.toml`` (put it under ``@app.command()``).

    Parameters
    ----------
    func : callable
        The command; its parameters are unchanged, the wrapper takes ``config`` too.

    Returns
    -------
    callable
        The command with the option added; it runs ``func`` with the session's defaults and gains applied.
    """
    params = [*inspect.signature(func, eval_str=True).parameters.values(),
              inspect.Parameter("config", inspect.Parameter.KEYWORD_ONLY, default=None, annotation=ConfigOpt)]

    def wrapper(*args: Any, config: Path | None = None, **kwargs: Any) -> Any:
        use = _ACTIVE.get()
        _ACTIVE.set(None)
        entries: tuple[Any, ...] = ()
        if config is not None and use is not None:
            changed = _apply(use, kwargs)
            _record_command_line(use.ctx, kwargs, changed)
            if use.session.logs and "logs" in kwargs and _source(use.ctx, "logs") == "DEFAULT_MAP":
                entries = tuple(use.session.logs)
        token = _ENTRIES.set(entries)
        try:
            return func(*args, **kwargs)
        finally:
            _ENTRIES.reset(token)

    return with_parameters(func, params, wrapper)


def log_command(name: str | None = None) -> Callable[[F], F]:
    """Register a command that processes logs: ``app.command``, ``--config`` (:func:`with_session`) and the
    reading and window options (:func:`~mcs_replay.cli.common.log_options`).

    Parameters
    ----------
    name : str, optional
        The command's name; default the function's.

    Returns
    -------
    callable
        The decorator.
    """
    from .app import app

    def decorate(func: F) -> F:
        return app.command(name)(with_session(log_options()(func)))

    return decorate


def per_log_options(setpoints: Any, read: Any) -> tuple[Any, ...]:
    """The running command's ``[[logs]]`` entries as jobs take them (:class:`~.jobs.sampling.LogOptions`).

    Parameters
    ----------
    setpoints : list of SignalSpec
        The command's ``-s`` (a log's own must give the same names: its rows line up with the others').
    read : ReadOptions
        The command's reading options; a log's own keys replace the ones they name.

    Returns
    -------
    tuple of LogOptions
        One per entry that sets anything (empty without ``[[logs]]`` or when the command line names the logs).

    Raises
    ------
    SpecError
        If an entry's setpoints are named otherwise than the command's; the message names the file and entry.
    """
    from dataclasses import fields, replace

    from ..exceptions import SpecError
    from ..jobs.sampling import LogOptions
    from .common import signal_specs

    attrs = {next(f for f in fl.metadata["flags"] if f.startswith("--"))[2:]: fl.name for fl in fields(read)}
    out = []
    use = _ENTRIES.get()
    for i, entry in enumerate(use):
        opts = entry.options
        sp = signal_specs(opts["setpoint"]) if "setpoint" in opts else None
        if sp is not None and [s.name for s in sp] != [s.name for s in setpoints]:
            raise SpecError(f"the log's setpoints ({', '.join(s.name for s in sp)}) must be named as the "
                            f"command's ({', '.join(s.name for s in setpoints)}), in the same order: write "
                            "NAME=SELECTOR", where=f"key 'logs[{i}].setpoint'")
        me = signal_specs(opts["measured"]) if "measured" in opts else None
        changes = {attrs[k]: v for k, v in opts.items() if k in attrs}
        if sp is None and me is None and not changes:
            continue
        out.append(LogOptions(Path(entry.path), None if sp is None else tuple(sp),
                              None if me is None else tuple(me),
                              replace(read, **changes) if changes else None))
    return tuple(out)
