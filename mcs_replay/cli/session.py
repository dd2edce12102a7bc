"""Session files: a command's options kept in a TOML file (``--config session.toml``).

A session file names, once, how to read a log and what to do with it: the
setpoints and measured states, the rate, the time column, the filters, the
plant and its runs, the gains, the metric, the outputs. Its keys are the long
options of the commands (``setpoint``, ``time-column``, ``plant-params``...;
``_`` may stand for ``-``), so one file serves ``filter``, ``replay``,
``sweep``, ``tune`` and ``fit``: each command takes the keys it has an option
for and leaves the others. A flag on the command line overrides the key of
the same name; a list (``setpoint``, ``measured``, ``filter``, ``run``) is
replaced as a whole, never merged. Relative paths in the file are relative
to the file's folder.

The file is parsed with :mod:`tomllib` and checked here -- every key known,
every value of its type -- and nothing in it is evaluated: specs stay strings
that the commands parse as they parse their flags. ``[gains]`` holds gains
for every run (``kp = 45``) and, in sub-tables, for the runs of one filter
(``[gains.mcs]``); they fill in the gains a run or a sweep grid does not set.

This module does no CLI work: :func:`load_session` gives a :class:`Session`,
whose :meth:`Session.options` are the commands' defaults.
"""

from __future__ import annotations

import difflib
import math
import re
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from enum import Enum
from pathlib import Path
from typing import Any, get_args, get_type_hints

from ..exceptions import InputError, SpecError

__all__ = ["KEYS", "LogEntry", "Session", "closed_loop_choice", "load_session", "replayable_pairs",
           "spec_with_gains", "starter_text"]

_IDENT_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_TOML_POS_RE = re.compile(r"\s*\(at line (\d+), column (\d+)\)\s*$")
_TOML_EOF_RE = re.compile(r"\s*\(at end of document\)\s*$")


class Kind(Enum):
    """How a key's value is written and checked."""

    SIGNALS = "signals"  # list of [NAME=]SELECTOR[*SCALE] strings or {name, selector, scale} tables
    SPECS = "specs"  # list of NAME[:key=value,...] strings or {name = ..., key = value} tables
    STR = "str"
    FLOAT = "float"
    INT = "int"
    BOOL = "bool"
    PATH = "path"
    NAMES = "names"  # "a,b" or ["a", "b"]
    NOISE = "noise"  # "sensor=S,process=P" or {sensor = S, process = P}
    BOUNDS = "bounds"  # "kp=1:100" or {kp = "1:100"} or {kp = [1, 100]}
    GAINS = "gains"  # "kp=45,ki=4.5" or {kp = 45, mcs = {kp = 40}}
    CHOICE = "choice"  # one of Key.choices (an enum's values)
    STEPS = "steps"  # "min_hold_s=0.3,hold_band=0.1" or {min_hold_s = 0.3}: StepDetection's fields
    LOGS = "logs"  # [[logs]] tables: path, and the log's own setpoint, measured and reading options


@dataclass(frozen=True)
class Key:
    """One session key: the option it stands for and how its value is checked."""

    name: str
    """The key, the same as the command's long option without ``--``."""
    kind: Kind
    """The value's form."""
    doc: str
    """What it sets."""
    choices: tuple[str, ...] = ()
    """The values a ``CHOICE`` takes."""

    @property
    def attr(self) -> str:
        """The :class:`Session` field that holds the value."""
        return self.name.replace("-", "_")


def _declared_keys() -> list[Key]:
    """The keys of the options declared by :class:`~mcs_replay.ticks.Window` and
    :class:`~mcs_replay.io.ReadOptions`: each the field's long flag, its kind the field's type."""
    from ..io import ReadOptions
    from ..jobs.preflight import JobLimits
    from ..ticks import Window

    kinds = {str: Kind.STR, float: Kind.FLOAT, int: Kind.INT, bool: Kind.BOOL, Path: Kind.PATH}
    keys = []
    for cls in (Window, ReadOptions, JobLimits):
        hints = get_type_hints(cls)
        for f in fields(cls):
            t = next(a for a in (get_args(hints[f.name]) or (hints[f.name],)) if a is not type(None))
            name = next(flag for flag in f.metadata["flags"] if flag.startswith("--"))[2:]
            if isinstance(t, type) and issubclass(t, Enum):
                keys.append(Key(name, Kind.CHOICE, f.metadata["help"], tuple(str(e.value) for e in t)))
            else:
                keys.append(Key(name, kinds[t], f.metadata["help"]))
    return keys


KEYS: dict[str, Key] = {k.name: k for k in (
    Key("setpoint", Kind.SIGNALS, "the setpoint streams (-s)"),
    Key("measured", Kind.SIGNALS, "the measured states (-m)"),
    Key("command", Kind.SIGNALS, "fit: the controller output sent (-u)"),
    Key("filter", Kind.SPECS, "filter: reference generators; sweep: grids (-f)"),
    Key("run", Kind.SPECS, "replay/tune: runs of a generator plus gains (--run)"),
    *_declared_keys(),
    Key("plant", Kind.STR, "the plant model (helicopter, quadrotor, quadrotor-rate)"),
    Key("mode", Kind.STR, "quadrotor: position, attitude or rate"),
    Key("frame", Kind.STR, "the log's frame: enu or ned (default: from the log)"),
    Key("kinematics", Kind.STR, "quadrotor: exact or paper"),
    Key("mode-compare", Kind.STR, "fair or paper"),
    Key("noise", Kind.NOISE, "noise std: sensor, process"),
    Key("seed", Kind.INT, "the noise's (and the swarm's) seed"),
    Key("steps", Kind.STEPS, "replay/sweep/tune: what counts as a step (min_amplitude, min_amplitude_abs, "
        "max_rise_s, min_hold_s, hold_band)"),
    Key("plant-params", Kind.PATH, "a TOML file of plant parameters"),
    Key("gains", Kind.GAINS, "controller gains: for every run, or per filter in sub-tables"),
    Key("metric", Kind.STR, "the metric to rank by or minimize"),
    Key("params", Kind.NAMES, "tune/fit: the parameters to tune or fit"),
    Key("bounds", Kind.BOUNDS, "tune: search bounds"),
    Key("budget", Kind.INT, "tune: evaluations"),
    Key("particles", Kind.INT, "tune: the swarm's size"),
    Key("jobs", Kind.INT, "sweep: worker processes"),
    Key("cluster", Kind.STR, "sweep/tune: a Dask scheduler address"),
    Key("keep-going", Kind.BOOL, "sweep: skip the logs that fail, list why"),
    Key("resume", Kind.PATH, "sweep: the results dataset to keep and resume from"),
    Key("segment", Kind.FLOAT, "fit: multiple-shooting segment, s"),
    Key("axes", Kind.STR, "fit --plant quadrotor-rate: the axes to fit (roll,pitch,yaw)"),
    Key("holdout", Kind.FLOAT, "fit --plant quadrotor-rate: the last part of the flown time held out"),
    Key("out", Kind.PATH, "the output file (-o)"),
    Key("rrd", Kind.PATH, "a Rerun recording to write"),
    Key("spawn", Kind.BOOL, "filter/replay/sweep/fit: start a Rerun viewer and stream the recording into it"),
    Key("connect", Kind.STR, "filter/replay/sweep/fit: stream the recording into the Rerun viewer at this "
        "address"),
    Key("plot", Kind.PATH, "filter/replay/sweep/fit: a picture to draw (.png, .svg, .html): the runs, the "
        "Pareto front (sweep), recorded against fitted (fit)"),
    Key("table", Kind.PATH, "a metrics table to write"),
    Key("summary", Kind.PATH, "sweep: a summary table to write"),
    Key("pareto", Kind.STR, "sweep: the Pareto front's two metrics, X,Y (a lag, a noise gain)"),
    Key("baseline", Kind.STR, "sweep: the setting every log's values are divided by (none: no baseline)"),
    Key("show-logs", Kind.INT, "sweep: on how many logs the recording overlays responses"),
    Key("show-settings", Kind.INT, "sweep: how many of the best settings the recording overlays"),
    Key("restarts", Kind.INT, "tune: searches from seeds seed..seed+K-1, to check they agree"),
    Key("json", Kind.PATH, "tune: the history as JSON; fit --plant quadrotor-rate: the validation report"),
    Key("quiet", Kind.BOOL, "no progress on stderr"),
    Key("logs", Kind.LOGS, "sweep/tune: the logs when none is named on the command line, each a [[logs]] "
        "table: path, and its own setpoint, measured and reading options"),
)}
"""Every key a session file may hold, by name: the reading options and the window's
(:func:`_declared_keys`) and the other options of the commands."""

_ATTRS = frozenset(k.attr for k in KEYS.values() if k.kind is not Kind.GAINS)

_LOG_KEYS = ("setpoint", "measured", "time-column", "time-unit", "time-source", "recover", "skip-bad")
"""What a ``[[logs]]`` entry may set for its log besides ``path``."""


@dataclass(frozen=True)
class LogEntry:
    """One ``[[logs]]`` table: a log and what it reads differently from the file's and the command's keys."""

    path: Path
    """The log, resolved against the session file's folder."""
    options: dict[str, Any] = field(default_factory=dict)
    """Its own keys (``setpoint``, ``measured``: tuples of str; the reading options), by long option name."""


@dataclass(frozen=True)
class Session:
    """A checked session file: each key's value in the form the command line takes, or None if not set.

    Every key of :data:`KEYS` but ``gains`` is an attribute named as the key with ``_`` for ``-``
    (``time_column``): a tuple of str for the lists (``setpoint``, ``filter``...), a Path resolved
    against the file's folder, a float, int, bool or str (as the flag takes it), or None.
    """

    path: Path
    """The file."""
    values: dict[str, Any] = field(default_factory=dict)
    """The keys set, by attribute name."""
    gains: dict[str, float] = field(default_factory=dict)
    """Gains for every run or grid (the numbers at the top of ``[gains]``)."""
    filter_gains: dict[str, dict[str, float]] = field(default_factory=dict)
    """Gains per filter name (the sub-tables of ``[gains]``); they win over :attr:`gains`."""

    def __getattr__(self, name: str) -> Any:
        if name in _ATTRS:
            return self.__dict__.get("values", {}).get(name)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    @property
    def has_gains(self) -> bool:
        """Whether ``[gains]`` sets any gain."""
        return bool(self.gains or self.filter_gains)

    def gains_for(self, filter_name: str) -> dict[str, float]:
        """The session's gains for the runs of one filter: ``[gains.NAME]`` over ``[gains]``.

        Parameters
        ----------
        filter_name : str
            The filter (``mcs``, ``fd``...).
        """
        return {**self.gains, **self.filter_gains.get(filter_name, {})}

    def options(self) -> dict[str, Any]:
        """The keys set, by long option name, in the command line's form.

        Lists stay lists (of str); paths become str; ``gains`` is the ``--gains`` text of the gains for
        every run (the per-filter ones are in :attr:`filter_gains`).
        """
        out: dict[str, Any] = {}
        for key in KEYS.values():
            if key.kind is Kind.LOGS:
                continue  # not an option: the logs (sweep, tune) when the command line names none
            if key.kind is Kind.GAINS:
                if self.gains:
                    out[key.name] = _gains_text(self.gains)
                continue
            v = self.values.get(key.attr)
            if v is None:
                continue
            out[key.name] = list(v) if isinstance(v, tuple) else str(v) if isinstance(v, Path) else v
        return out


def _num(v: float) -> str:
    """A number as a spec takes it: integers without a point, floats in the shortest exact form."""
    if isinstance(v, int):
        return str(v)
    return str(int(v)) if float(v).is_integer() and abs(v) < 1e15 else repr(float(v))


def _gains_text(gains: Mapping[str, float]) -> str:
    return ",".join(f"{k}={_num(v)}" for k, v in gains.items())


def spec_with_gains(spec: str, gains: Mapping[str, float]) -> str:
    """Add to a run or grid spec the gains it does not set itself.

    Parameters
    ----------
    spec : str
        ``NAME[:key=value,...]`` (a ``--run`` or a sweep ``-f`` grid).
    gains : mapping of str to float
        The gains to fill in.

    Returns
    -------
    str
        The spec, with ``,key=value`` appended for every gain it lacks (``NAME:`` added if it had no
        parameters); the spec unchanged when it sets them all.
    """
    name, _, rest = spec.partition(":")
    have = {item.partition("=")[0].strip() for item in rest.split(",") if item.strip()}
    extra = {k: v for k, v in gains.items() if k not in have}
    if not extra:
        return spec
    body = rest.strip().rstrip(",")
    return f"{name.strip()}:{body + ',' if body else ''}{_gains_text(extra)}"


def spec_filter_name(spec: str) -> str:
    """The filter name of a run or grid spec (the text before ``:``).

    Parameters
    ----------
    spec : str
        ``NAME[:key=value,...]``.
    """
    return spec.partition(":")[0].strip()


class _Checker:
    def __init__(self, path: Path) -> None:
        self.path = path
        self.base = path.parent

    def fail(self, where: str, message: str) -> SpecError:
        return SpecError(message, source=str(self.path), where=f"key {where!r}")

    @staticmethod
    def _what(v: Any) -> str:
        t = {bool: "a boolean", int: "an integer", float: "a number", str: "a string", list: "an array",
             dict: "a table"}.get(type(v), type(v).__name__)
        shown = repr(v)
        return f"{t} ({shown if len(shown) <= 40 else shown[:37] + '...'})"

    def number(self, where: str, v: Any) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.fail(where, f"expected a number, got {self._what(v)}")
        if not math.isfinite(v):
            raise self.fail(where, f"expected a finite number, got {v!r}")
        return float(v)

    def integer(self, where: str, v: Any) -> int:
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(where, f"expected an integer, got {self._what(v)}")
        return v

    def string(self, where: str, v: Any) -> str:
        if not isinstance(v, str):
            raise self.fail(where, f"expected a string, got {self._what(v)}")
        if not v.strip():
            raise self.fail(where, "expected a non-empty string")
        return v

    def ident(self, where: str, v: Any) -> str:
        s = self.string(where, v)
        if not _IDENT_RE.match(s):
            raise self.fail(where, f"{s!r} is not a name (letters, digits, _)")
        return s

    def listed(self, where: str, v: Any) -> list[Any]:
        if isinstance(v, (str, dict)):
            return [v]
        if not isinstance(v, list):
            raise self.fail(where, f"expected a string, a table or an array of them, got {self._what(v)}")
        if not v:
            raise self.fail(where, "expected at least one entry")
        return v

    def signal(self, where: str, v: Any) -> str:
        if isinstance(v, str):
            return self.string(where, v)
        if not isinstance(v, dict):
            raise self.fail(where, f"expected a spec string or a table {{name, selector, scale}}, got "
                                   f"{self._what(v)}")
        unknown = set(v) - {"name", "selector", "scale"}
        if unknown:
            raise self.fail(f"{where}.{sorted(unknown)[0]}", "unknown key (a signal takes name, selector, "
                                                            "scale)")
        if "selector" not in v:
            raise self.fail(where, "a signal table needs selector")
        sel = self.string(f"{where}.selector", v["selector"]).strip()
        name = self.ident(f"{where}.name", v["name"]) if "name" in v else None
        text = f"{name}={sel}" if name else sel
        if "scale" in v:
            scale = self.number(f"{where}.scale", v["scale"])
            if scale == 0.0:
                raise self.fail(f"{where}.scale", "the scale must not be 0")
            text += f"*{_num(scale)}"
        return text

    def spec(self, where: str, v: Any) -> str:
        if isinstance(v, str):
            return self.string(where, v)
        if not isinstance(v, dict):
            raise self.fail(where, f"expected a spec string or a table {{name = ..., key = value}}, got "
                                   f"{self._what(v)}")
        if "name" not in v:
            raise self.fail(where, "a spec table needs name (the filter)")
        name = self.ident(f"{where}.name", v["name"])
        items = []
        for k, val in v.items():
            if k == "name":
                continue
            self.ident(f"{where}.{k}", k)
            if isinstance(val, str):
                text = self.string(f"{where}.{k}", val).strip()
                if "," in text or "=" in text:
                    raise self.fail(f"{where}.{k}", f"{text!r} holds ',' or '=' (one value per key)")
            else:
                text = _num(self.number(f"{where}.{k}", val))
            items.append(f"{k}={text}")
        return f"{name}:{','.join(items)}" if items else name

    def pairs_text(self, where: str, v: Any, value: Any) -> str:
        """A ``key=value,...`` flag from a table, each value checked by ``value(where, v) -> str``."""
        if isinstance(v, str):
            return self.string(where, v)
        if not isinstance(v, dict):
            raise self.fail(where, f"expected a string or a table, got {self._what(v)}")
        items = []
        for k, val in v.items():
            self.ident(f"{where}.{k}", k)
            items.append(f"{k}={value(f'{where}.{k}', val)}")
        return ",".join(items)

    def bound(self, where: str, v: Any) -> str:
        if isinstance(v, list):
            if len(v) != 2:
                raise self.fail(where, "expected [low, high]")
            return f"{_num(self.number(where, v[0]))}:{_num(self.number(where, v[1]))}"
        return self.string(where, v).strip()

    def gains(self, where: str, v: Any) -> tuple[dict[str, float], dict[str, dict[str, float]]]:
        flat: dict[str, float] = {}
        per: dict[str, dict[str, float]] = {}
        if isinstance(v, str):
            for item in v.split(","):
                if not item.strip():
                    continue
                k, eq, val = (p.strip() for p in item.partition("="))
                if not eq:
                    raise self.fail(where, f"{item.strip()!r} is not gain=value")
                self.ident(where, k)
                try:
                    flat[k] = self.number(f"{where}.{k}", float(val))
                except ValueError:
                    raise self.fail(f"{where}.{k}", f"expected a number, got {val!r}") from None
            return flat, per
        if not isinstance(v, dict):
            raise self.fail(where, f"expected a table (kp = 45; [gains.mcs] kp = 40) or a string "
                                   f"'kp=45,ki=4.5', got {self._what(v)}")
        for k, val in v.items():
            self.ident(f"{where}.{k}", k)
            if isinstance(val, dict):
                per[k] = {}
                for g, gv in val.items():
                    per[k][self.ident(f"{where}.{k}.{g}", g)] = self.number(f"{where}.{k}.{g}", gv)
            else:
                flat[k] = self.number(f"{where}.{k}", val)
        return flat, per

    def logs(self, where: str, v: Any) -> tuple[LogEntry, ...]:
        if not isinstance(v, list) or not v:
            raise self.fail(where, "expected [[logs]] tables (path = ..., setpoint = [...]), got "
                                   f"{self._what(v)}")
        out = []
        for i, entry in enumerate(v):
            w = f"{where}[{i}]"
            if not isinstance(entry, dict):
                raise self.fail(w, "expected a table (path = ..., setpoint = [...]), got "
                                   f"{self._what(entry)}")
            if "path" not in entry:
                raise self.fail(w, "a [[logs]] table needs path")
            options: dict[str, Any] = {}
            for raw, x in entry.items():
                name = raw.replace("_", "-")
                if name == "path":
                    continue
                if name not in _LOG_KEYS:
                    raise self.fail(f"{w}.{raw}", f"unknown key of a log (a [[logs]] table takes path, "
                                                  f"{', '.join(_LOG_KEYS)})")
                key = KEYS[name]
                if key.kind is Kind.SIGNALS:
                    options[name] = tuple(self.signal(f"{w}.{raw}[{j}]", y)
                                          for j, y in enumerate(self.listed(f"{w}.{raw}", x)))
                elif key.kind is Kind.BOOL:
                    if not isinstance(x, bool):
                        raise self.fail(f"{w}.{raw}", f"expected true or false, got {self._what(x)}")
                    options[name] = x
                else:
                    options[name] = self.string(f"{w}.{raw}", x)
                    if key.kind is Kind.CHOICE and options[name] not in key.choices:
                        raise self.fail(f"{w}.{raw}", f"unknown {name.rpartition('-')[2]} {x!r} "
                                                      f"({', '.join(key.choices)})")
            out.append(LogEntry(self.file(f"{w}.path", entry["path"]), options))
        return tuple(out)

    def file(self, where: str, v: Any) -> Path:
        p = Path(self.string(where, v)).expanduser()
        return p if p.is_absolute() else self.base / p


def _read(path: Path) -> dict[str, Any]:
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise InputError("no such session file", source=str(path)) from None
    except IsADirectoryError:
        raise InputError("is a directory, not a session file", source=str(path)) from None
    except OSError as e:
        raise InputError(f"cannot read: {e.strerror}", source=str(path)) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise InputError(f"not UTF-8 text (byte {e.start})", source=str(path)) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        msg = str(e)
        m = _TOML_POS_RE.search(msg)
        if m:
            raise InputError(f"not TOML: {msg[: m.start()]} (column {m.group(2)})", source=str(path),
                             where=f"line {m.group(1)}") from None
        m = _TOML_EOF_RE.search(msg)
        if m:
            last = len(text.rstrip("\n").split("\n"))
            raise InputError(f"not TOML: {msg[: m.start()]} (at the end of the file)", source=str(path),
                             where=f"line {last}") from None
        raise InputError(f"not TOML: {msg}", source=str(path)) from None


def load_session(path: Path) -> Session:
    """Read and check a session file; nothing in it is evaluated.

    Parameters
    ----------
    path : Path
        The TOML file.

    Returns
    -------
    Session
        Every key's value in the command line's form; relative paths joined to the file's folder.

    Raises
    ------
    InputError
        If the file is missing, unreadable, not UTF-8 or not TOML (naming the line).
    SpecError
        On an unknown key (with the closest known one) or a value of the wrong type (naming the key).
    """
    path = Path(path)
    data = _read(path)
    c = _Checker(path)
    values: dict[str, Any] = {}
    for raw_key, v in data.items():
        name = raw_key.replace("_", "-")
        key = KEYS.get(name)
        if key is None:
            close = difflib.get_close_matches(name, list(KEYS), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else f" (keys: {', '.join(KEYS)})"
            if name == "log":
                hint = " (the log is named on the command line; sweep and tune take [[logs]] tables)"
            raise c.fail(raw_key, f"unknown key{hint}")
        if key.attr in values or (key.kind is Kind.GAINS and "filter_gains" in values):
            raise c.fail(raw_key, "given twice (as - and _)")
        k = raw_key
        if key.kind is Kind.SIGNALS:
            values[key.attr] = tuple(c.signal(f"{k}[{i}]", x) for i, x in enumerate(c.listed(k, v)))
        elif key.kind is Kind.SPECS:
            values[key.attr] = tuple(c.spec(f"{k}[{i}]", x) for i, x in enumerate(c.listed(k, v)))
        elif key.kind is Kind.STR:
            values[key.attr] = c.string(k, v)
        elif key.kind is Kind.FLOAT:
            values[key.attr] = c.number(k, v)
        elif key.kind is Kind.INT:
            values[key.attr] = c.integer(k, v)
        elif key.kind is Kind.BOOL:
            if not isinstance(v, bool):
                raise c.fail(k, f"expected true or false, got {c._what(v)}")
            values[key.attr] = v
        elif key.kind is Kind.PATH:
            values[key.attr] = c.file(k, v)
        elif key.kind is Kind.NAMES:
            names = c.listed(k, v) if isinstance(v, list) else [v]
            values[key.attr] = ",".join(c.string(f"{k}[{i}]", x).strip() for i, x in enumerate(names))
        elif key.kind is Kind.NOISE:
            values[key.attr] = c.pairs_text(k, v, lambda w, x: _num(c.number(w, x)))
        elif key.kind is Kind.STEPS:
            values[key.attr] = c.pairs_text(k, v, lambda w, x: _num(c.number(w, x)))
            from ..metrics import parse_step_detection

            try:
                parse_step_detection(values[key.attr])
            except SpecError as e:
                raise c.fail(k, e.message) from None
        elif key.kind is Kind.BOUNDS:
            values[key.attr] = c.pairs_text(k, v, c.bound)
        elif key.kind is Kind.GAINS:
            values["gains"], values["filter_gains"] = c.gains(k, v)
        elif key.kind is Kind.LOGS:
            values[key.attr] = c.logs(k, v)
        elif key.kind is Kind.CHOICE:
            values[key.attr] = c.string(k, v)
            if values[key.attr] not in key.choices:  # "unknown unit 'min'" for time-unit
                raise c.fail(k, f"unknown {key.name.rpartition('-')[2]} {v!r} ({', '.join(key.choices)})")
    gains, filter_gains = values.pop("gains", {}), values.pop("filter_gains", {})
    return Session(path=path, values=values, gains=gains, filter_gains=filter_gains)


DEFAULT_FILTERS = ("mcs", "fd:tau=0.02,tau2=0.99,label=conventional")
"""What ``init`` writes as ``filter``: MCS at its default ratio, the paper's conventional filter (eq. 23)."""


def _timing(info: Mapping[str, Any], name: str, selector: str) -> Any:
    """The :class:`~mcs_replay.ticks.StreamTiming` of a selector's stream, from the log's info (None:
    unknown)."""
    from ..ticks import StreamTiming

    if info.get("format") == "csv" or info.get("rate_hz"):
        rate, rows, span = info.get("rate_hz"), info.get("rows") or 0, info.get("duration_s")
        if not rate or rows < 2 or not span:
            return None
        return StreamTiming(name, 1e9 / float(rate), float(span) * 1e9 / (rows - 1))
    inner = selector[selector.find("(") + 1:] if "(" in selector else selector
    for ch in info.get("channels") or []:
        topic = str(ch.get("topic", ""))
        if topic and (inner == topic or inner.startswith(topic + ".") or inner.startswith(topic + "[")):
            rate, n = ch.get("median_rate_hz"), int(ch.get("message_count") or 0)
            first, last = ch.get("first_log_time_ns"), ch.get("last_log_time_ns")
            if not rate or n < 2 or first is None or last is None or last <= first:
                return None
            return StreamTiming(name, 1e9 / float(rate), (float(last) - float(first)) / (n - 1))
    return None


def _rate_of(info: Mapping[str, Any], setpoints: Sequence[tuple[str, str]]) -> tuple[float | None, str]:
    """The rate ``filter`` infers for these setpoints (:func:`mcs_replay.ticks.choose_rate`, the one rule),
    from the streams' timing in the log's info, and why; None if no stream's timing is known.

    Parameters
    ----------
    info : mapping
        The log's info dict.
    setpoints : sequence of (str, str)
        The setpoints' names and selectors, as the session file writes them.
    """
    from ..exceptions import InputError
    from ..ticks import choose_rate

    if not setpoints and info.get("format") == "csv":
        setpoints = [("the time column", "")]
    try:
        choice = choose_rate([_timing(info, name, sel) for name, sel in setpoints])
    except InputError:
        return None, ""
    return choice.rate_hz, choice.reason


QUADROTOR_MODES: dict[str, tuple[str, ...]] = {
    "position": ("x", "y", "z", "yaw"),
    "attitude": ("roll", "pitch", "yaw", "z"),
    "rate": ("roll_rate", "pitch_rate", "yaw_rate"),
}
"""The quadrotor's setpoint modes and their axes (the registry's, without importing the simulator;
tests/test_real_logs_cli.py holds them equal)."""


def replayable_pairs(info: Mapping[str, Any]) -> list[Mapping[str, Any]]:
    """``info``'s pairs whose setpoint has a stream to replay (two samples or more).

    PX4 logs often carry one lone ``vehicle_local_position_setpoint`` message, all NaN, in flights
    that never commanded a position: a quadrotor mode is chosen only among the others.

    Parameters
    ----------
    info : mapping
        The log's info dict, with ``pairs``.
    """
    pairs = list(info.get("pairs") or [])
    if info.get("format") == "csv":
        return pairs
    return [p for p in pairs if _timing(info, str(p["name"]), str(p["setpoint"])) is not None]


def closed_loop_choice(pairs: Sequence[Mapping[str, Any]]) -> tuple[str, list[Mapping[str, Any]]] | None:
    """The quadrotor mode a log's setpoint/state pairs fly, and the pairs that are its axes.

    A mode qualifies when the pairs name every one of its axes, each with a known state (so that
    ``replay`` scores the recorded response too); of those, the one with the most axes wins
    (position over attitude over rate: the outermost loop the log commands).

    Parameters
    ----------
    pairs : sequence of mapping
        ``info``'s pairs (``name``, ``setpoint``, ``state``, ``why``).

    Returns
    -------
    tuple or None
        The mode and its pairs in axis order; None when no mode's axes are all there.
    """
    by_name: dict[str, Mapping[str, Any]] = {}
    for p in pairs:
        if p.get("state") and p["name"] not in by_name:
            by_name[str(p["name"])] = p
    for mode in ("position", "attitude", "rate"):
        axes = QUADROTOR_MODES[mode]
        if all(a in by_name for a in axes):
            return mode, [by_name[a] for a in axes]
    return None


def starter_text(info: Mapping[str, Any], log: str, *, time_column: str | None = None,
                 time_unit: str = "s") -> str:
    """A commented session file for a log, from what ``info`` found in it.

    Parameters
    ----------
    info : mapping
        The log's info dict (:func:`mcs_replay.io.readers.log_info`, with ``pairs``).
    log : str
        The log's name, for the header comment.
    time_column : str, optional
        CSV: the time column given to ``info`` (default: the one it found).
    time_unit : str
        CSV: the time column's unit.

    Returns
    -------
    str
        TOML that :func:`load_session` reads back: the likely setpoint/state pairs as ``setpoint`` and
        ``measured``, the inferred ``rate``, the CSV time column, a default ``filter`` list, and a
        commented closed-loop section.
    """
    import tomlkit

    pairs = list(info.get("pairs") or [])
    choice = closed_loop_choice(replayable_pairs(info))
    others: list[Mapping[str, Any]] = []
    if choice is not None:  # the setpoints replay takes, named by the quadrotor's axes; the rest commented
        others = [p for p in pairs if p not in choice[1]]
        pairs = list(choice[1])
    doc = tomlkit.document()
    for line in (
        f"mcs-replay session file, written by `mcs-replay init {log}`.",
        "Use it with --config on filter, replay, sweep, tune and fit: each key is the long option of the",
        "same name, and a flag on the command line overrides it (a list such as setpoint is replaced as a",
        "whole). Each command takes the keys it has an option for. Relative paths are relative to this",
        "file's folder. Nothing here is evaluated.",
    ):
        doc.add(tomlkit.comment(line))
    doc.add(tomlkit.nl())
    if pairs:
        doc.add(tomlkit.comment("The setpoints (-s): name, selector and, optionally, scale (e.g. 0.5"))
        doc.add(tomlkit.comment("turns a stick's [-1, 1] into rad). Found by their names: check them"))
        doc.add(tomlkit.comment("(mcs-replay info)."))
        sp = tomlkit.array()
        for p in pairs:
            t = tomlkit.inline_table()
            t.update({"name": p["name"], "selector": p["setpoint"]})
            sp.add_line(t, comment=p["why"])
        sp.add_line(indent="")
        doc.add("setpoint", sp)
        known = [p for p in pairs if p.get("state")]
        if known:
            doc.add(tomlkit.comment("The measured state of each setpoint of the same name (-m)."))
            ms = tomlkit.array()
            for p in known:
                t = tomlkit.inline_table()
                t.update({"name": p["name"], "selector": p["state"]})
                ms.add_line(t)
            ms.add_line(indent="")
            doc.add("measured", ms)
        if len(known) < len(pairs):
            taken = {p["setpoint"] for p in pairs} | {p["state"] for p in known}
            from ..io.readers import numeric_fields

            candidates = [f for fields_ in numeric_fields(dict(info)).values() for f in fields_
                          if f not in taken and not re.search(r"(stamp|\.sec|nanosec|buttons)", f)][:8]
            free = next(p["name"] for p in pairs if not p.get("state"))
            doc.add(tomlkit.comment("No state is known for some setpoints (joystick axes: the pilot's"))
            doc.add(tomlkit.comment("mapping decides). Name one per setpoint, e.g.:"))
            doc.add(tomlkit.comment(f'measured = [{{name = "{free}", selector = "'
                                    f'{candidates[0] if candidates else "STATE"}"}}]'))
            if candidates:
                doc.add(tomlkit.comment("candidates: " + ", ".join(candidates)))
        if others:
            doc.add(tomlkit.comment(f"The setpoints above are the quadrotor's {choice[0]} axes (replay"))
            doc.add(tomlkit.comment("takes the axes of one mode). Other setpoints found, for filter (add"))
            doc.add(tomlkit.comment("them to the lists, or give -s/-m on the command line):"))
            for p in others:
                state = f', measured {p["state"]!r}' if p.get("state") else ""
                doc.add(tomlkit.comment(f'  {{name = "{p["name"]}", selector = "{p["setpoint"]}"}}{state}'))
    else:
        doc.add(tomlkit.comment("No setpoint/state pair was found by name: name them (see mcs-replay info):"))
        doc.add(tomlkit.comment('setpoint = [{name = "x", selector = "SETPOINT"}]'))
        doc.add(tomlkit.comment('measured = [{name = "x", selector = "STATE"}]'))
    doc.add(tomlkit.nl())
    rate, origin = _rate_of(info, [(str(p["name"]), str(p["setpoint"])) for p in pairs])
    if rate is not None and choice is not None:  # replay would tick the plant at the log's rate
        doc.add(tomlkit.comment(f"rate = {rate:g}   # Hz, inferred: {origin}; without it filter infers it "
                                "and replay ticks at the plant's control rate"))
    elif rate is not None:
        item = tomlkit.item(rate)
        item.comment(f"Hz, inferred: {origin}; delete to infer it on each run")
        doc.add("rate", item)
    if info.get("format") == "csv" or info.get("time_column"):
        col = time_column or info.get("time_column")
        if col:
            doc.add("time-column", str(col))
        doc.add("time-unit", str(time_unit))
    doc.add(tomlkit.comment("Reference generators (-f; see mcs-replay filters): MCS and the paper's"))
    doc.add(tomlkit.comment("conventional filter. For sweep these are grids, e.g. mcs:ratio=0.01:0.5:50."))
    doc.add("filter", list(DEFAULT_FILTERS))
    doc.add(tomlkit.comment('out = "filtered.mcap"   # -o; or give -o on the command line'))
    doc.add(tomlkit.comment('rrd = "filtered.rrd"'))
    doc.add(tomlkit.nl())
    if choice is not None:
        from ..frames import default_frame

        frame, why = default_frame(str(info.get("format", "")), [p["setpoint"] for p in pairs])
        doc.add(tomlkit.comment("--- closed loop: replay, sweep --plant, tune ---"))
        doc.add("plant", "quadrotor")
        item = tomlkit.item(choice[0])
        item.comment(f"the setpoints' axes: {', '.join(QUADROTOR_MODES[choice[0]])}")
        doc.add("mode", item)
        doc.add(tomlkit.comment(f'frame = "{frame.value}"   # the default for this log ({why}); enu or ned'))
        doc.add(tomlkit.comment('kinematics = "exact"   # or "paper" (the paper\'s near-hover model)'))
    for line in (
        *(() if choice is not None else (
            "--- closed loop: replay, sweep --plant, tune (uncomment and edit) ---",
            'plant = "quadrotor"            # or "helicopter"',
            'mode = "attitude"              # quadrotor: attitude (roll, pitch, yaw, z), position (x, y, z, '
            'yaw) or rate (roll_rate, pitch_rate, yaw_rate)')),
        'plant-params = "plant.toml"    # e.g. from `mcs-replay fit ... -o plant.toml`',
        'run = ["mcs:ratio=0.1", "fd"]  # replay/tune; default: the paper\'s two runs',
        'metric = "istae"',
        "",
        "[gains]        # gains of every run or sweep grid that does not set them (default: the paper's)",
        "kp = 45",
        "[gains.mcs]    # gains of the runs of one filter only",
        "kd = 20",
    ):
        doc.add(tomlkit.comment(line) if line else tomlkit.nl())
    return tomlkit.dumps(doc)
