"""Grid specs for ``sweep``: a filter spec whose values may be grids, expanded into labelled settings.

A grid spec is a filter spec (:mod:`mcs_replay.spec`) in which every value may be

- a plain value, as in a filter spec: ``ratio=0.06``, ``ratio=d1``;
- ``START:STOP:COUNT``: COUNT values evenly spaced from START to STOP, both included;
- ``START:STOP:COUNT:log``: COUNT values evenly spaced in log from START to STOP (both > 0);
- ``A|B|C``: a list of values, each plain or a range as above.

Several gridded keys of one spec make their Cartesian product, the first key
varying slowest: ``mcs:ratio=0.01:0.5:50`` is 50 settings, ``cf2:wn=10|20,zeta=0.7|1``
four. Every setting is labelled ``NAME[key=value,...]`` with every key the spec
gives (``mcs[ratio=0.0112]``), or just ``NAME`` when it gives none; ``label=TEXT``
replaces ``NAME``. A range's values are shown with the fewest significant digits
(at least 3) that tell them apart; listed values as written. Repeated values of
one key are dropped, and an integer parameter's range (``sg:window=5:50:10``) is
rounded to whole numbers first. Run grid specs (``--plant``) also take the
plant's controller gains (``mcs:ratio=0.01:0.2:10,kp=40|45``) and ``outer_<param>``
keys, as ``--run`` does.

Parsing only: the values are checked against the filter with
:func:`check_settings`, which needs the tick period.
"""

from __future__ import annotations

import itertools
import math
import re
import warnings
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..exceptions import McsReplayError, McsReplayWarning, SpecError
from ..filters import FilterDef, get_filter
from ..filters._base import parse_int
from ..spec import FilterSpec

__all__ = [
    "MAX_SETTINGS",
    "GridAxis",
    "GridSpec",
    "Setting",
    "check_settings",
    "expand_grids",
    "parse_gains",
    "parse_grid_spec",
    "parse_grid_values",
    "parse_run_grid_spec",
    "per_tick_settings",
]

MAX_SETTINGS = 100_000
"""The most settings one grid spec may expand to."""

_NUMBER_RE = re.compile(r"[-+]?\d+(\.\d*)?([eE][-+]?\d+)?")

@dataclass(frozen=True)
class GridAxis:
    """The values one key of a grid spec takes."""

    key: str
    """The key as written: a filter parameter, ``outer_<param>`` or a gain."""
    kind: str
    """``"filter"``, ``"outer"`` (the outer loop's generator) or ``"gain"``."""
    values: tuple[Any, ...]
    """The parsed values, in order, without repeats."""
    texts: tuple[str, ...]
    """How each value is shown in labels."""

    @property
    def swept(self) -> bool:
        """Whether the key takes more than one value."""
        return len(self.values) > 1

    @property
    def param(self) -> str:
        """The parameter or gain name (``outer_ratio`` -> ``ratio``)."""
        return self.key[len("outer_"):] if self.kind == "outer" else self.key


@dataclass(frozen=True)
class Setting:
    """One point of a grid: a generator's parameters, and for a closed loop its gains."""

    label: str
    """Unique among the settings of a sweep, e.g. ``mcs[ratio=0.0112]``."""
    filter: FilterSpec
    """The generator (its ``label`` is :attr:`label`)."""
    gains: dict[str, float]
    """Gain name -> value given by the grid (empty: the plant's defaults)."""
    outer: FilterSpec | None
    """The outer loop's generator, when the grid gives ``outer_`` keys."""
    values: dict[str, Any]
    """Key as written -> value, for every key of the grid (the table's parameter columns)."""
    grid: int
    """The index of the grid spec it comes from."""
    index: tuple[int, ...]
    """Its position along each axis of its grid."""


@dataclass(frozen=True)
class GridSpec:
    """A parsed grid spec."""

    name: str
    """The registered filter's name."""
    axes: tuple[GridAxis, ...]
    """One per key given, in the order written."""
    label: str | None
    """``label=`` (replaces the filter name in the settings' labels)."""
    text: str
    """The spec as written."""

    @property
    def size(self) -> int:
        """The number of settings (the product of the axes' lengths)."""
        return math.prod(len(a.values) for a in self.axes)

    @property
    def swept(self) -> tuple[GridAxis, ...]:
        """The axes with more than one value."""
        return tuple(a for a in self.axes if a.swept)

    @property
    def base(self) -> str:
        """The start of every setting's label: ``label=`` or the filter's name."""
        return self.label or self.name

    def settings(self, grid: int = 0) -> list[Setting]:
        """Every setting of the grid, the first axis varying slowest.

        Parameters
        ----------
        grid : int
            The grid's index among the sweep's, recorded in each setting.

        Returns
        -------
        list of Setting
            Labels ``NAME[key=value,...]`` (not yet unique across grids: see :func:`expand_grids`).
        """
        out = []
        for index in itertools.product(*(range(len(a.values)) for a in self.axes)):
            params: dict[str, Any] = {}
            outer: dict[str, Any] = {}
            gains: dict[str, float] = {}
            values: dict[str, Any] = {}
            shown = []
            for a, i in zip(self.axes, index, strict=True):
                v = a.values[i]
                values[a.key] = v
                shown.append(f"{a.key}={a.texts[i]}")
                {"filter": params, "outer": outer, "gain": gains}[a.kind][a.param] = v
            label = f"{self.base}[{','.join(shown)}]" if shown else self.base
            text = f"{self.name}:{','.join(shown)}" if shown else self.name
            fspec = FilterSpec(name=self.name, params=params, label=label, text=text)
            ospec = FilterSpec(name=self.name, params=outer, label=label, text=text) if outer else None
            out.append(Setting(label, fspec, gains, ospec, values, grid, tuple(index)))
        return out


def _number(text: str, what: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise SpecError(f"{what} {text!r} is not a number") from None
    if not math.isfinite(v):
        raise SpecError(f"{what} {text!r} is not finite")
    return v


def _range(text: str) -> np.ndarray:
    parts = [p.strip() for p in text.split(":")]
    if len(parts) not in (3, 4) or not all(parts):
        raise SpecError(f"{text!r} is not a grid (START:STOP:COUNT, START:STOP:COUNT:log or A|B|C)")
    start, stop = _number(parts[0], "start"), _number(parts[1], "stop")
    try:
        count_f = float(parts[2])
    except ValueError:
        raise SpecError(f"count {parts[2]!r} of {text!r} is not a whole number") from None
    if not (math.isfinite(count_f) and count_f == int(count_f)):
        raise SpecError(f"count {parts[2]!r} of {text!r} is not a whole number")
    count = int(count_f)
    if count < 1:
        raise SpecError(f"grid {text!r} is empty (count {count}; give at least 1)")
    if count > MAX_SETTINGS:
        raise SpecError(f"grid {text!r} has {count} values, more than {MAX_SETTINGS}")
    scale = parts[3].lower() if len(parts) == 4 else "lin"
    if scale not in ("lin", "log"):
        raise SpecError(f"{parts[3]!r} in {text!r} is not a scale (write log, or nothing for linear)")
    if stop < start:
        raise SpecError(f"grid {text!r} is empty: stop {parts[1]} < start {parts[0]} "
                        "(write it from low to high)")
    if count > 1 and stop == start:
        raise SpecError(f"grid {text!r} gives one value {count} times (start = stop)")
    if count == 1 and stop != start:
        raise SpecError(f"grid {text!r} has one value but start != stop (write the value alone)")
    if scale == "log":
        if start <= 0.0:
            raise SpecError(f"log grid {text!r} is empty: it needs start > 0 and stop > 0")
        return np.geomspace(start, stop, count)
    return np.linspace(start, stop, count)


def _num_text(v: float) -> str:
    """A range value as text for the parameter's parser: whole numbers without a decimal point."""
    return str(int(v)) if v == int(v) and abs(v) < 1e15 else repr(v)


def _distinct_texts(values: Sequence[float]) -> list[str]:
    for digits in range(3, 18):
        texts = [f"{v:.{digits}g}" for v in values]
        if len(set(texts)) == len(texts):
            return texts
    return [repr(float(v)) for v in values]


def parse_grid_values(text: str, parse: Callable[[str], Any] = float, *,
                      integer: bool = False) -> tuple[list[Any], list[str]]:
    """Parse one key's value: a plain value, ``START:STOP:COUNT[:log]`` or ``A|B|C``.

    Parameters
    ----------
    text : str
        The value as written.
    parse : callable
        Turns one value's text into the value (the filter parameter's own
        parser): called on every listed value and on every range value
        (as ``repr(float)``, a whole number without its decimal point).
    integer : bool
        The key takes whole numbers: a range's values are rounded to them.

    Returns
    -------
    values : list
        The parsed values, in order, repeats dropped.
    texts : list of str
        How each value is shown: a listed value as written, a range's with the
        fewest significant digits (>= 3) that tell the range's values apart.

    Raises
    ------
    SpecError
        If the grid is malformed or empty, or ``parse`` refuses a value.
    """
    items = [t.strip() for t in text.split("|")]
    if not text.strip() or not all(items):
        raise SpecError(f"{text!r} has an empty value (write A|B|C)")
    values: list[Any] = []
    texts: list[str] = []
    seen: set[Any] = set()

    def add(value: Any, shown: str) -> None:
        key = value if isinstance(value, (int, float, str)) else repr(value)
        if key in seen:
            return
        seen.add(key)
        values.append(value)
        texts.append(shown)

    for item in items:
        if ":" not in item:
            add(parse(item), item)
            continue
        grid = _range(item)
        if integer:
            whole = [round(float(v)) for v in grid]
            for w in whole:
                add(parse(str(w)), str(w))
        else:
            for v, shown in zip(grid, _distinct_texts(grid), strict=True):
                add(parse(_num_text(float(v))), shown)
        if len(values) > MAX_SETTINGS:
            raise SpecError(f"{text!r} has more than {MAX_SETTINGS} values")
    return values, texts


def _gain_value(text: str) -> float:
    return _number(text, "gain")


def _split_spec(text: str) -> tuple[str, list[tuple[str, str]]]:
    name, sep, rest = text.strip().partition(":")
    name = name.strip()
    if not name:
        raise SpecError("missing filter name (NAME[:key=GRID,...])")
    if sep and not rest.strip():
        raise SpecError("nothing after ':' (write NAME or NAME:key=GRID,...)")
    items = []
    for item in rest.split(",") if rest.strip() else []:
        key, eq, value = (p.strip() for p in item.partition("="))
        if not eq or not key or not value:
            raise SpecError(f"{item.strip()!r} is not key=value")
        if any(k == key for k, _ in items):
            raise SpecError(f"{key!r} given twice")
        items.append((key, value))
    return name, items


def _parse(text: str, gain_names: Iterable[str] | None) -> GridSpec:
    where = f"{'run' if gain_names is not None else 'filter'} {text!r}"
    gains_ok = set(gain_names or ())
    try:
        name, items = _split_spec(text)
        fdef = get_filter(name)
        axes: list[GridAxis] = []
        label = None
        for key, value in items:
            if key == "label":
                label = value
                continue
            if key in fdef.param_names:
                kind, p = "filter", fdef.param(key)
            elif gain_names is not None and key.startswith("outer_") and key[6:] in fdef.param_names:
                kind, p = "outer", fdef.param(key[6:])
            elif key in gains_ok:
                kind, p = "gain", None
            else:
                takes = sorted(fdef.param_names) + sorted(gains_ok)
                extra = ", outer_<filter parameter>" if gain_names is not None else ""
                raise SpecError(f"{name!r} takes no {key!r} (it takes: {', '.join(takes) or 'nothing'}"
                                f"{extra}, label)")
            if p is None:
                vals, shown = parse_grid_values(value, _gain_value)
            else:
                try:
                    vals, shown = parse_grid_values(value, p.parse, integer=p.parse is parse_int)
                except McsReplayError as e:
                    raise SpecError(f"{key}: {e.message}") from None
            axes.append(GridAxis(key, kind, tuple(vals), tuple(shown)))
        spec = GridSpec(name, tuple(axes), label, text)
        if spec.size > MAX_SETTINGS:
            raise SpecError(f"{spec.size} settings, more than {MAX_SETTINGS}")
    except McsReplayError as e:
        raise SpecError(e.message, where=where) from None
    return spec


def parse_grid_spec(text: str) -> GridSpec:
    """Parse a ``-f`` grid spec: ``NAME[:key=GRID,...]`` with the filter's parameters and ``label=``.

    Parameters
    ----------
    text : str
        The spec, e.g. ``mcs:ratio=0.01:0.5:50`` or ``fd:tau=0.002|0.005|0.01``.

    Returns
    -------
    GridSpec
        The filter and one axis per key.

    Raises
    ------
    SpecError
        If the name is unknown, a key is not one of the filter's parameters or
        is repeated, a grid is malformed or empty, or a value does not parse;
        the message names the spec.
    """
    return _parse(text, None)


def parse_run_grid_spec(text: str, gain_names: Iterable[str]) -> GridSpec:
    """Parse a ``-f`` grid spec of a closed-loop sweep: filter parameters, gains and ``outer_`` keys.

    Parameters
    ----------
    text : str
        The spec, e.g. ``mcs:ratio=0.01:0.2:10,kp=40|45``.
    gain_names : iterable of str
        The gains the plant's controller takes.

    Returns
    -------
    GridSpec
        As :func:`parse_grid_spec`'s, with axes of kind ``"gain"`` and ``"outer"`` too.

    Raises
    ------
    SpecError
        As :func:`parse_grid_spec`; a key that is none of the filter's
        parameters, the gains, an ``outer_`` parameter or ``label`` is named
        with what the run takes.
    """
    return _parse(text, list(gain_names))


def parse_gains(text: str | None, gain_names: Iterable[str]) -> dict[str, float]:
    """Parse ``--gains kp=45,ki=4.5,...``: gains that every setting of a sweep uses unless its grid sets them.

    Parameters
    ----------
    text : str or None
        The argument; None or empty gives no gains.
    gain_names : iterable of str
        The gains the plant's controller takes.

    Returns
    -------
    dict
        Gain name -> value.

    Raises
    ------
    SpecError
        On a key that is not a gain (the valid ones are listed), a repeated key,
        or a value that is not a finite number.
    """
    ok = list(gain_names)
    out: dict[str, float] = {}
    for item in (text or "").split(","):
        if not item.strip():
            continue
        key, eq, value = (p.strip() for p in item.partition("="))
        if not eq or not key or not value:
            raise SpecError(f"{item.strip()!r} is not gain=value", where="--gains")
        if key not in ok:
            raise SpecError(f"{key!r} is not a gain (gains: {', '.join(ok)})", where="--gains")
        if key in out:
            raise SpecError(f"{key!r} given twice", where="--gains")
        try:
            out[key] = _gain_value(value)
        except SpecError as e:
            raise e.at(where="--gains") from None
    return out


def expand_grids(grids: Sequence[GridSpec]) -> list[Setting]:
    """Every setting of every grid, in order, with labels made unique (``_2``, ``_3`` ... on repeats).

    Parameters
    ----------
    grids : sequence of GridSpec
        The ``-f`` grid specs in command-line order.

    Returns
    -------
    list of Setting
        Grid by grid, each in :meth:`GridSpec.settings` order.

    Raises
    ------
    SpecError
        If there is no grid.
    """
    if not grids:
        raise SpecError("no filter grid given (give -f NAME:key=GRID)", where="-f/--filter")
    out: list[Setting] = []
    used: set[str] = set()
    for g, grid in enumerate(grids):
        for s in grid.settings(g):
            label, n = s.label, 1
            while label in used:
                n += 1
                label = f"{s.label}_{n}"
            used.add(label)
            if label != s.label:
                s = Setting(label, FilterSpec(s.filter.name, s.filter.params, label, s.filter.text), s.gains,
                            s.outer, s.values, s.grid, s.index)
            out.append(s)
    return out


def check_settings(settings: Sequence[Setting], h0: float, grids: Sequence[GridSpec] = (),
                   *, warn: bool = True) -> list[dict[str, float]]:
    """Resolve every setting's parameters for tick period ``h0`` (:meth:`FilterDef.describe`).

    Parameters
    ----------
    settings : sequence of Setting
        The settings.
    h0 : float
        The tick period, s.
    grids : sequence of GridSpec
        The grids the settings come from (to name the spec in errors and warnings).
    warn : bool
        Re-issue the filters' warnings, one per grid and message, with the
        number of settings they concern (False: drop them).

    Returns
    -------
    list of dict
        Every setting's effective parameters (the filter's ``describe``), in order.

    Raises
    ------
    SpecError
        If a filter refuses a setting's values (an unstable MCS ratio, ``ratio``
        and ``h`` together, ...); the message names the spec and the setting.
    """
    out = []
    found: dict[tuple[int, str], list[str]] = {}  # (grid, message with numbers masked) -> [first, labels...]
    for s in settings:
        fdef: FilterDef = get_filter(s.filter.name)
        spec_text = grids[s.grid].text if s.grid < len(grids) else s.filter.text
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", McsReplayWarning)
            try:
                out.append(fdef.describe(h0, s.filter.params))
                if s.outer is not None:
                    fdef.describe(h0, s.outer.params)
            except McsReplayError as e:
                raise type(e)(f"setting {s.label}: {e.message}", where=f"filter {spec_text!r}") from None
        for w in caught:
            if issubclass(w.category, McsReplayWarning):
                msg = str(w.message)
                found.setdefault((s.grid, _NUMBER_RE.sub("#", msg)), [msg]).append(s.label)
    if warn:
        for (g, _), (msg, *labels) in found.items():
            text = grids[g].text if g < len(grids) else labels[0]
            more = f" (and {len(labels) - 1} more setting{'s' if len(labels) > 2 else ''} like it)" \
                if len(labels) > 1 else ""
            warnings.warn(McsReplayWarning(f"filter {text!r}: {labels[0]}: {msg}{more}"), stacklevel=2)
    return out


def per_tick_settings(filters: Sequence[tuple[str, FilterSpec]], rates_hz: Sequence[float]) -> dict[str, str]:
    """The settings that are not the same filter on logs of different tick rates, and why.

    A setting whose generator is given per tick (:meth:`~mcs_replay.filters.FilterDef.per_tick`: MCS's
    ``ratio`` = h0/h, Savitzky–Golay's ``window`` of samples; given or by default) means a different filter
    at each rate: ``mcs:ratio=0.02`` is h = 1 s at 50 Hz and 0.1 s at 500 Hz. Given in seconds
    (``mcs:h=0.1``, ``fd:tau=0.02``) or in other physical units (``cf2:wn=20``) it is the same filter.

    Parameters
    ----------
    filters : sequence of (str, FilterSpec)
        Per setting, its label and the generator it runs (closed loop: with the plant's paper
        parameters filled in where the grid gives none).
    rates_hz : sequence of float
        The logs' tick rates, Hz.

    Returns
    -------
    dict
        Label -> reason, for the settings given per tick; empty when the logs share one rate.
    """
    rates = sorted({float(r) for r in rates_hz})
    if len(rates) < 2:
        return {}
    out: dict[str, str] = {}
    for label, spec in filters:
        names = get_filter(spec.name).per_tick(spec.params)
        if not names:
            continue
        what = ", ".join(names)
        example = {"mcs": " (mcs:h=SECONDS, the spline horizon)",
                   "sg": " (sg:span=SECONDS)"}.get(spec.name, "")
        if spec.name == "mcs" and "h" not in spec.params:
            from ..filters._mcs import resolve_ratio

            with warnings.catch_warnings():
                warnings.simplefilter("ignore", McsReplayWarning)
                try:
                    r = resolve_ratio(1.0, spec.params.get("ratio"))
                    what += (f": h = h0/ratio is {1.0 / (rates[0] * r):.4g} s at {rates[0]:g} Hz, "
                             f"{1.0 / (rates[-1] * r):.4g} s at {rates[-1]:g} Hz")
                except McsReplayError:
                    pass
        out[label] = (f"given per tick ({what}), so it is a different filter on logs of different tick "
                      f"rates; give it in seconds{example} or one --rate")
    return out
