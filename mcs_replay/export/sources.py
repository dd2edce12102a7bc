"""``export --from FILE``: the setting to export, read from what chose it.

- a ``sweep --table`` (CSV or Parquet): the setting whose mean of the metric over its rows (logs and
  axes) is best, ties broken by the worst, as ``sweep`` ranks (a NaN counting as +inf, a row whose
  ``not_applicable`` names the metric left out, a setting whose ``not_meaningful`` names it not
  ranked); the spec is
  rebuilt from the row's ``filter`` and its parameter columns, or read from a ``spec`` column where
  the table has one;
- a ``tune --json`` result: its ``best.spec`` (the gains in it are the controller's and stay out);
- a session file's ``filter``/``run`` keys (exactly one generator) and its ``rate``: read by the
  command (:func:`spec_from_session` takes the keys).
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..exceptions import InputError, McsReplayError, SpecError
from ..filters import FILTERS
from ..metrics import METRICS
from ..spec import FilterSpec, parse_filter_spec

__all__ = ["Chosen", "best_of_table", "from_tune_json", "run_filter_part", "spec_from_session"]

_SPEC_COLUMNS = ("spec", "filter_spec", "run_spec")


@dataclass(frozen=True)
class Chosen:
    """The setting ``--from`` found."""

    spec: FilterSpec
    """The generator and its parameters."""
    rate_hz: float | None
    """The rate the file says it was measured at (None: it does not say)."""
    notes: tuple[str, ...] = field(default=())
    """Lines for the header: where it came from, its score, the gains measured with it."""


def _num_text(v: float) -> str:
    return str(int(v)) if v == int(v) and abs(v) < 1e15 else repr(v)


def run_filter_part(text: str) -> tuple[FilterSpec, list[str]]:
    """Split a ``--run`` spec into the generator's spec and the other keys (gains, ``outer_``, label).

    Parameters
    ----------
    text : str
        ``NAME[:key=value,...]``.

    Returns
    -------
    tuple
        The generator's spec and the ``key=value`` items left out.
    """
    name, _, rest = text.strip().partition(":")
    fdef = FILTERS.get(name.strip())
    if fdef is None:
        return parse_filter_spec(text), []  # the parser's message names the known filters
    keep, left = [], []
    for item in (p.strip() for p in rest.split(",") if p.strip()):
        key = item.partition("=")[0].strip()
        (keep if key in fdef.param_names else left).append(item)
    spec = parse_filter_spec(name.strip() + (":" + ",".join(keep) if keep else ""))
    return spec, left


def _read_table(path: Path) -> list[dict[str, Any]]:
    if path.suffix.lower() == ".parquet":
        try:
            import pandas as pd

            return pd.read_parquet(path).to_dict("records")
        except ImportError:
            raise InputError("reading a Parquet table needs pandas and pyarrow", source=str(path)) from None
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def _float(v: Any) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return math.nan
    return f


def _empty(v: Any) -> bool:
    return v is None or (isinstance(v, str) and not v.strip()) or (isinstance(v, float) and math.isnan(v))


def _not_meaningful(row: Mapping[str, Any]) -> dict[str, str]:
    """A row's ``not_meaningful`` (JSON: metric -> why it does not rank the setting); {} if none."""
    text = row.get("not_meaningful")
    if _empty(text):
        return {}
    if isinstance(text, Mapping):
        return {str(k): str(v) for k, v in text.items()}
    try:
        data = json.loads(str(text))
    except ValueError:
        return {}
    return {str(k): str(v) for k, v in data.items()} if isinstance(data, dict) else {}


def best_of_table(path: Path, metric: str | None = None, axis: str | None = None) -> Chosen:
    """The best setting of a sweep's table.

    Parameters
    ----------
    path : Path
        A ``sweep --table`` CSV or Parquet file.
    metric : str, optional
        The metric to rank by (a column); default ``istae`` in a closed-loop table, ``rms_error`` in an
        open-loop one (as ``sweep``).
    axis : str, optional
        Rank on this axis's rows only; default all of them.

    Raises
    ------
    InputError
        If the file is not a sweep table, has no such metric or axis, or no setting has a finite value.
    """
    src = str(path)
    try:
        rows = _read_table(path)
    except OSError as e:
        raise InputError(f"cannot read: {e.strerror or e}", source=src) from None
    except (ValueError, csv.Error, UnicodeDecodeError) as e:
        raise InputError(f"not a sweep table: {e}", source=src) from None
    if not rows or not {"setting", "filter"} <= set(rows[0]):
        raise InputError(
            "not a sweep table (no 'setting' and 'filter' columns; write one with sweep --table)", source=src
        )
    cols = set(rows[0])
    if metric is None:
        metric = "istae" if "istae" in cols else "rms_error"
    if metric not in cols:
        known = [m.name for m in METRICS if m.name in cols] or sorted(cols)
        raise InputError(
            f"no column {metric!r} to rank by (--metric; this table has {', '.join(known)})", source=src
        )
    if axis is not None:
        axes = sorted({str(r.get("axis")) for r in rows})
        rows = [r for r in rows if str(r.get("axis")) == axis]
        if not rows:
            raise InputError(f"no rows of axis {axis!r} (the table's axes: {', '.join(axes)})", source=src)
    higher = next((m.lower_is_better is False for m in METRICS if m.name == metric), False)
    groups: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault(str(r["setting"]), []).append(r)

    def scored(rs: Sequence[Mapping[str, Any]]) -> list[float]:
        vals = []
        for r in rs:
            if metric in (s.strip() for s in str(r.get("not_applicable") or "").split(",")):
                continue  # as sweep: a NaN that is not the setting's is left out
            v = _float(r[metric])
            v = -v if higher else v
            vals.append(math.inf if math.isnan(v) else v)
        return vals

    excluded: dict[str, str] = {}  # as sweep: a setting the metric does not rank is not ranked
    for label_, rs in groups.items():
        for r in rs:
            why = _not_meaningful(r).get(metric)
            if why:
                excluded.setdefault(label_, why)
    if excluded and len(excluded) == len(groups):
        raise InputError(f"{metric} is not meaningful for any setting: {next(iter(excluded.values()))}",
                         source=src)
    groups = {k: v for k, v in groups.items() if k not in excluded}

    def score(rs: Sequence[Mapping[str, Any]]) -> tuple[float, float]:
        vals = scored(rs)
        return (sum(vals) / len(vals), max(vals)) if vals else (math.inf, math.inf)

    label, best_rows = min(groups.items(), key=lambda kv: score(kv[1]))
    mean, _ = score(best_rows)
    n_scored = len(scored(best_rows))
    if not math.isfinite(mean):
        raise InputError(f"no setting has a finite {metric} in this table", source=src)
    first = best_rows[0]
    spec_text = next((str(first[c]) for c in _SPEC_COLUMNS if c in first and not _empty(first[c])), None)
    try:
        if spec_text is not None:
            spec, _ = run_filter_part(spec_text)
        else:
            name = str(first["filter"])
            fdef = FILTERS.get(name)
            if fdef is None:
                raise SpecError(f"unknown filter {name!r}")
            items = []
            for p in fdef.params:
                cell = first.get(p.name)
                if _empty(cell):
                    continue
                f = _float(cell)
                items.append(f"{p.name}={_num_text(f) if math.isfinite(f) else str(cell).strip()}")
            spec = parse_filter_spec(name + (":" + ",".join(items) if items else ""))
    except McsReplayError as e:
        raise e.at(source=src, where=f"setting {label!r}") from None
    rates = {_float(r.get("rate_hz")) for r in best_rows}
    rate = rates.pop() if len(rates) == 1 else None
    if rate is not None and not math.isfinite(rate):
        rate = None
    shown = -mean if higher else mean
    notes = [
        f"Chosen by --from {path.name}: setting {label}, best mean {metric} = {shown:.6g} over "
        f"{n_scored} row(s)" + (f" of axis {axis}" if axis else "") + "."
    ]
    if excluded:
        notes.append(f"({len(excluded)} setting(s) {metric} does not rank left out, as sweep does.)")
    gains = str(first.get("gains") or "").strip()
    if gains:
        notes.append(f"Measured with the controller gains {gains} (not in this file).")
    return Chosen(spec, rate, tuple(notes))


def from_tune_json(path: Path) -> Chosen:
    """The best setting of a ``tune --json`` result.

    Parameters
    ----------
    path : Path
        The JSON file.

    Raises
    ------
    InputError
        If it is not a tune result.
    """
    src = str(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise InputError(f"cannot read: {e.strerror or e}", source=src) from None
    except (ValueError, UnicodeDecodeError) as e:
        raise InputError(f"not JSON: {e}", source=src) from None
    best = data.get("best") if isinstance(data, dict) else None
    if not isinstance(best, dict) or not isinstance(best.get("spec"), str):
        raise InputError("not a tune result (no best.spec; write one with tune --json)", source=src)
    try:
        spec, left = run_filter_part(best["spec"])
    except McsReplayError as e:
        raise e.at(source=src, where="best.spec") from None
    notes = [
        f"Chosen by --from {path.name}: tune's best --run {best['spec']!r}"
        + (f", {data.get('metric')} = {best.get('value')!r}" if data.get("metric") else "")
        + "."
    ]
    if left:
        notes.append(f"Measured with {', '.join(left)} (the controller's, not in this file).")
    return Chosen(spec, None, tuple(notes))


def spec_from_session(options: Mapping[str, Any], path: Path) -> Chosen:
    """The one generator of a session file.

    Parameters
    ----------
    options : Mapping
        :meth:`~mcs_replay.cli.session.Session.options` of the file.
    path : Path
        The file, for messages.

    Raises
    ------
    SpecError
        If the file names no generator or more than one.
    """
    texts = [*(options.get("filter") or []), *(options.get("run") or [])]
    if len(texts) != 1:
        what = (
            "no generator (no filter or run key)"
            if not texts
            else f"{len(texts)} generators ({', '.join(texts)}); give the one to export as SPEC"
        )
        raise SpecError(f"the session names {what}", source=str(path))
    try:
        spec, left = run_filter_part(texts[0])
    except McsReplayError as e:
        raise e.at(source=str(path)) from None
    notes = [f"Chosen by --from {path.name}: {texts[0]!r}."]
    if left:
        notes.append(f"Measured with {', '.join(left)} (the controller's, not in this file).")
    rate = options.get("rate")
    return Chosen(spec, float(rate) if rate is not None else None, tuple(notes))
