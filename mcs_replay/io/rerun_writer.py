"""Write a pipeline's signals and generator outputs to a Rerun recording (.rrd) with a ready-made layout.

The recording has one timeline, ``log_time`` (timestamps: integer nanoseconds on
the log's clock; for a log whose clock is relative -- a CSV from 0 s, a ULog's time since boot:
before :data:`RELATIVE_BEFORE_NS` -- durations on that clock, so that the viewer shows ``+12.5 s``
rather than a date in 1970), and these entities per signal ``<signal>``:

- ``<signal>/setpoint``: the raw setpoint samples, as logged (drawn as a zero-order hold);
- ``<signal>/measured``: the raw measured samples, if the log has them;
- ``<signal>/<label>/q``, ``.../qd``, ``.../qdd``: each generator's outputs at the ticks.

Every series is sent column-wise (one ``send_columns`` per entity) and styled
once, statically. The default blueprint is built from plain descriptions --
:class:`Series` (the data and its style), :class:`Panel` (one time-series view)
and :class:`PanelGroup` (a column of panels, one tab) -- so other outputs
(closed-loop runs under ``/sim/<run>/...``, commands, a 3-D view) can add theirs
and call :func:`write_recording`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..exceptions import OutputError

if TYPE_CHECKING:
    import rerun as rr
    import rerun.blueprint as rrb

    from ..pipeline import PipelineResult, SignalResult

__all__ = [
    "CLIP_RATIO",
    "DEFAULT_CONNECT",
    "FILTER_COLORS",
    "MEASURED_COLOR",
    "RELATIVE_BEFORE_NS",
    "SETPOINT_COLOR",
    "SPAWN",
    "SPIKE_RATIO",
    "STDOUT",
    "SUSTAIN",
    "TIMELINE",
    "Body3D",
    "Panel",
    "PanelGroup",
    "Scatter",
    "Series",
    "build_blueprint",
    "entity_path",
    "is_relative_clock",
    "robust_range",
    "send_series",
    "signal_panels",
    "write_recording",
    "write_rrd",
]

TIMELINE = "log_time"
"""The timeline of every recording: timestamps on the log's clock (a :class:`Series` may use its own)."""

STDOUT = "-"
"""``--rrd -``: the recording goes to stdout."""
SPAWN = "spawn"
"""``live`` of ``--spawn``: start a viewer and stream into it."""
DEFAULT_CONNECT = "rerun+http://127.0.0.1:9876/proxy"
"""Where ``--connect`` streams without an address: Rerun's default viewer."""

RELATIVE_BEFORE_NS = 315_532_800_000_000_000
"""1980-01-01 in ns since the Unix epoch: a log that starts before is on a relative clock (no wall-clock
log is that old), and its recording's timeline is a duration."""


def is_relative_clock(start_ns: int) -> bool:
    """Whether a log starting at ``start_ns`` (ns on its clock) is on a relative clock.

    Parameters
    ----------
    start_ns : int
        The log's first time, ns.
    """
    return int(start_ns) < RELATIVE_BEFORE_NS


def _time_column(name: str, t_ns: np.ndarray, duration: bool) -> Any:
    import rerun as rr

    if duration:
        return rr.TimeColumn(name, duration=np.asarray(t_ns, dtype=np.int64).astype("timedelta64[ns]"))
    return rr.TimeColumn(name, timestamp=np.asarray(t_ns, dtype=np.int64).astype("datetime64[ns]"))

Color = tuple[int, int, int]

SETPOINT_COLOR: Color = (170, 170, 170)
"""Neutral grey: the setpoint as logged."""

MEASURED_COLOR: Color = (235, 200, 70)
"""Gold: the measured state."""

FILTER_COLORS: tuple[Color, ...] = (
    (70, 160, 255),   # blue
    (255, 120, 60),   # orange
    (90, 210, 120),   # green
    (235, 85, 160),   # magenta
    (160, 120, 255),  # violet
    (60, 215, 215),   # cyan
    (230, 70, 70),    # red
    (180, 140, 100),  # brown
)
"""One color per generator, by its position on the command line (cycled); the same in every panel."""

SUSTAIN = 2
"""A series's sustained range is what it holds (or goes beyond) for this many consecutive samples."""

SPIKE_RATIO = 10.0
"""A series whose full range is more than this many times its sustained range is a spike train."""

CLIP_RATIO = 3.0
"""A spike train is cut off (at its sustained range) if its full range is over this many times the panel's."""


@dataclass(frozen=True, eq=False)
class Series:
    """One scalar series to log, and its style."""

    path: str
    """The entity path, e.g. ``"roll/mcs/qd"`` (parts separated by ``/``, each a plain name)."""
    name: str
    """The legend name."""
    t_ns: np.ndarray
    """Shape (n,), int64: on :data:`TIMELINE`, timestamps, ns on the log's clock; on any other ``timeline``,
    the sequence index of each value on it (e.g. a swept parameter's index)."""
    values: np.ndarray
    """Shape (n,), float64: the values, in the series' unit (on a sequence timeline a non-finite value is
    logged as NaN: a gap)."""
    color: Color
    """RGB, 0-255."""
    width: float = 1.5
    """Line width, UI points (the marker size with ``points``)."""
    step: bool = False
    """Draw as a zero-order hold (each value held until the next sample) instead of straight segments."""
    timeline: str = TIMELINE
    """The timeline the values are on: :data:`TIMELINE` (timestamps) or the name of a sequence timeline."""
    points: bool = False
    """Draw markers at the values instead of a line."""


@dataclass(frozen=True, eq=False)
class Body3D:
    """A rigid body moving in 3-D: its trajectory (drawn whole) and its pose over time."""

    path: str
    """The entity path, e.g. ``"world/mcs"``."""
    name: str
    """The label shown on the body."""
    t_ns: np.ndarray
    """Shape (n,), int64: timestamps, ns."""
    position: np.ndarray
    """Shape (n, 3), m: the body's origin in the world frame."""
    quaternion: np.ndarray
    """Shape (n, 4): its attitude, body to world, as (x, y, z, w)."""
    color: Color
    """RGB, 0-255."""
    arm: float = 0.04
    """Half the span of the drawn body, m."""

    @staticmethod
    def quaternion_of(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
        """The attitude of Z-Y-X Euler angles as :attr:`quaternion` takes it (body to world, x, y, z, w).

        Parameters
        ----------
        roll, pitch, yaw : numpy.ndarray
            Shape (n,), rad.

        Returns
        -------
        numpy.ndarray
            Shape (n, 4).
        """
        from ..orientation import euler_to_quaternion

        return euler_to_quaternion(roll, pitch, yaw)[:, [1, 2, 3, 0]]


@dataclass(frozen=True, eq=False)
class Scatter:
    """A scatter of two metrics, lower is better in both, with some points highlighted (a Pareto front).

    Drawn in a 2-D view (static: it shows whatever the timeline) inside a frame with
    ticks: x to the right, y upward, each on a log scale when its values span more
    than :data:`mcs_replay.io.pareto_plot.LOG_SPAN`.
    """

    path: str
    """The entity path under which the points, the front's line and the frame are logged."""
    x: np.ndarray
    """Shape (n,), float64: each point's x, in :attr:`x_label`'s unit (non-finite: not drawn)."""
    y: np.ndarray
    """Shape (n,), float64: each point's y."""
    highlight: np.ndarray
    """Shape (n,), bool: the front's points (drawn in color, labelled, joined in order of x)."""
    labels: tuple[str, ...]
    """Each point's label (shown on hover; on the highlighted points also their values)."""
    x_label: str
    """The x metric and unit."""
    y_label: str
    """The y metric and unit."""
    color: Color = (230, 70, 70)
    """The highlighted points' color."""


_SCATTER_SIZE = 100.0
"""The side of the square the scatter is drawn in, in view units."""


def _scale(v: np.ndarray, log: bool) -> tuple[np.ndarray, float, float]:
    """Map values to [0, 1] of the frame (log10 first on a log scale): the mapped values and the span."""
    w = np.log10(np.where(v > 0, v, np.nan)) if log else v.astype(np.float64)
    ok = np.isfinite(w)
    lo, hi = (float(np.min(w[ok])), float(np.max(w[ok]))) if ok.any() else (0.0, 1.0)
    if hi <= lo:
        lo, hi = lo - 0.5, hi + 0.5
    return (w - lo) / (hi - lo), lo, hi


def _ticks(lo: float, hi: float, log: bool) -> list[tuple[float, str]]:
    """Five ticks across the span: (position in [0, 1], text)."""
    out = []
    for f in np.linspace(0.0, 1.0, 5):
        w = lo + f * (hi - lo)
        value = 10.0 ** w if log else w
        out.append((float(f), f"{value:.3g}"))
    return out


def _send_scatter(rec: rr.RecordingStream, sc: Scatter, out_path: Path) -> None:
    """Log a scatter statically: frame, ticks, axis titles, the points and the front's line."""
    import rerun as rr

    from .pareto_plot import use_log_scale

    x = np.asarray(sc.x, dtype=np.float64)
    y = np.asarray(sc.y, dtype=np.float64)
    hi_mask = np.asarray(sc.highlight, dtype=bool)
    if not (x.shape == y.shape == hi_mask.shape and x.ndim == 1 and len(sc.labels) == x.size):
        raise OutputError(f"a scatter needs x, y, highlight and labels of one length; got {x.shape}, "
                          f"{y.shape}, {hi_mask.shape}, {len(sc.labels)}", source=str(out_path),
                          where=f"scatter {sc.path}")
    ok = np.isfinite(x) & np.isfinite(y)
    xlog, ylog = use_log_scale(x[ok]), use_log_scale(y[ok])
    fx, xlo, xhi = _scale(x, xlog)
    fy, ylo, yhi = _scale(y, ylog)
    ok &= np.isfinite(fx) & np.isfinite(fy)
    side = _SCATTER_SIZE
    px, py = fx * side, (1.0 - fy) * side  # a 2-D view's y grows downward: draw y upward
    grey = (150, 150, 150)
    rec.log(f"{sc.path}/frame", rr.LineStrips2D([[[0, 0], [0, side], [side, side]]], colors=[grey],
                                                  radii=[-1.0]), static=True)
    tx = _ticks(xlo, xhi, xlog)
    ty = _ticks(ylo, yhi, ylog)
    rec.log(f"{sc.path}/ticks", rr.Points2D(
        [[f * side, side + 4.0] for f, _ in tx] + [[-4.0, (1.0 - f) * side] for f, _ in ty],
        labels=[t for _, t in tx] + [t for _, t in ty], colors=[grey], radii=[-1.0]), static=True)
    rec.log(f"{sc.path}/axis_titles", rr.Points2D(
        [[side / 2, side + 12.0], [-4.0, -8.0]],
        labels=[f"{sc.x_label}{' (log)' if xlog else ''} → lower is better",
                f"↑ {sc.y_label}{' (log)' if ylog else ''}, lower is better"], colors=[grey], radii=[-0.5]),
        static=True)
    rest = ok & ~hi_mask
    if rest.any():
        labels = [sc.labels[i] for i in np.flatnonzero(rest)]
        rec.log(f"{sc.path}/dominated", rr.Points2D(np.stack([px[rest], py[rest]], axis=1), colors=[grey],
                                                    radii=[-3.0], labels=labels, show_labels=False),
                static=True)
    front = np.flatnonzero(ok & hi_mask)
    front = front[np.lexsort((y[front], x[front]))]
    if front.size:
        pts = np.stack([px[front], py[front]], axis=1)
        rec.log(f"{sc.path}/front_line", rr.LineStrips2D([pts], colors=[sc.color], radii=[-1.5]), static=True)
        rec.log(f"{sc.path}/front", rr.Points2D(
            pts, colors=[sc.color], radii=[-5.0],
            labels=[f"{sc.labels[i]}: {x[i]:.4g}, {y[i]:.4g}" for i in front]), static=True)


@dataclass(frozen=True)
class Panel:
    """One view: a time series plot (the default), a 3-D view or a text document."""

    title: str
    """The view's title."""
    paths: tuple[str, ...]
    """The entity paths it shows, in legend order (a text view: the one text's path)."""
    y_range: tuple[float, float] | None = None
    """A fixed y-range ``(lo, hi)``; None lets the viewer fit the data."""
    kind: str = "plot"
    """``"plot"``: the series at ``paths``; ``"3d"``: the bodies logged with :class:`Body3D`; ``"text"``: a
    text given to :func:`write_recording` in ``texts``; ``"scatter"``: the :class:`Scatter` at
    ``paths[0]``."""
    legend: bool = True
    """Show the plot's legend."""


@dataclass(frozen=True)
class PanelGroup:
    """Panels sharing their time axis, stacked or in a grid; one tab when there are several groups."""

    name: str
    """The tab's name."""
    panels: tuple[Panel, ...]
    """Top to bottom (row by row in a grid)."""
    shares: tuple[float, ...] | None = field(default=None)
    """Relative heights, one per panel, of a stack; default equal."""
    columns: int | None = None
    """Lay the panels out in a grid of this many columns instead of a stack."""


def entity_path(*parts: str) -> str:
    """Join names into an entity path, escaping each (``a b`` -> ``a\\ b``).

    Parameters
    ----------
    *parts : str
        The names, outermost first.
    """
    import rerun as rr

    return "/".join(rr.escape_entity_path_part(p) for p in parts)


def _extents(v: np.ndarray, sustain: int) -> tuple[float, float, float, float] | None:
    """Return the full and the sustained range of one series, zero included.

    Parameters
    ----------
    v : numpy.ndarray
        Shape (n,), float64: the series; non-finite values are dropped.
    sustain : int
        Consecutive samples a value must be held for to be sustained.

    Returns
    -------
    tuple of float or None
        ``(full_lo, full_hi, sustained_lo, sustained_hi)``, or None if no value is finite.
    """
    v = np.asarray(v, dtype=np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return None
    lo, hi = min(float(v.min()), 0.0), max(float(v.max()), 0.0)
    if v.size < sustain:
        return lo, hi, lo, hi
    w = np.lib.stride_tricks.sliding_window_view(v, sustain)
    return lo, hi, min(float(w.max(axis=1).min()), 0.0), max(float(w.min(axis=1).max()), 0.0)


def robust_range(values: Sequence[np.ndarray], *, sustain: int = SUSTAIN, spike_ratio: float = SPIKE_RATIO,
                 clip_ratio: float = CLIP_RATIO, pad: float = 0.06) -> tuple[float, float] | None:
    """Return a y-range for a derivative panel that keeps spike trains from flattening the other series.

    A backward difference of a step is a spike: one tick of ``Δx/h0`` in q̇,
    ``±Δx/h0²`` on two ticks in q̈. Each series has a full range and a sustained
    range, ``[min_k max(v[k:k+sustain]), max_k min(v[k:k+sustain])]`` (both with
    zero). A series whose full range is at most ``spike_ratio`` times its
    sustained range is shown whole (MCS's q̈, whose first tick after a step is
    a few times the next, is). The spike trains then count whole too, smallest
    first, while each is at most ``clip_ratio`` times as wide as the range so
    far; the rest count with their sustained range only and run off the panel.
    If every series is a spike train, the smallest is shown whole.

    Parameters
    ----------
    values : sequence of numpy.ndarray
        Each of shape (n_i,), float64, sampled at the ticks: the series in one panel (non-finite
        values are ignored).
    sustain : int
        Consecutive samples a value must be held for to be sustained.
    spike_ratio : float
        Full over sustained range beyond which a series is a spike train.
    clip_ratio : float
        Full range of a spike train over the panel's range beyond which it is cut off.
    pad : float
        Margin on each side, as a fraction of the range's width, before rounding.

    Returns
    -------
    tuple of float or None
        ``(lo, hi)`` -- padded, rounded outwards to a multiple of half a power of ten, with a small
        margin so the axis labels at those values show -- or None if no series is cut off (the
        viewer then fits the data itself).
    """
    whole: list[tuple[float, float]] = []
    spiky: list[tuple[float, float, float, float]] = []
    for v in values:
        ext = _extents(v, sustain)
        if ext is None:
            continue
        f_lo, f_hi, s_lo, s_hi = ext
        if f_hi - f_lo > spike_ratio * (s_hi - s_lo):
            spiky.append((f_lo, f_hi, s_lo, s_hi))
        else:
            whole.append((f_lo, f_hi))
    spiky.sort(key=lambda r: r[1] - r[0])
    if not whole and spiky:  # only spike trains: the smallest sets the scale
        whole.append(spiky.pop(0)[:2])
    lo = min([r[0] for r in whole] + [r[2] for r in spiky], default=0.0)
    hi = max([r[1] for r in whole] + [r[3] for r in spiky], default=0.0)
    clipped = False
    for f_lo, f_hi, _, _ in spiky:
        if hi > lo and f_hi - f_lo <= clip_ratio * (hi - lo):
            lo, hi = min(lo, f_lo), max(hi, f_hi)
        else:
            clipped = True
    width = hi - lo
    if not clipped or width <= 0.0:
        return None
    lo, hi = lo - pad * width, hi + pad * width
    step = 10.0 ** math.floor(math.log10(hi - lo)) / 2
    lo, hi = math.floor(lo / step) * step, math.ceil(hi / step) * step
    margin = 0.04 * (hi - lo)
    return (lo - margin, hi + margin)


def signal_panels(sig: SignalResult, grid_t_ns: np.ndarray) -> tuple[list[Series], PanelGroup]:
    """Describe one signal's series and its three panels (position, velocity, acceleration).

    Parameters
    ----------
    sig : SignalResult
        The signal's raw samples and generator runs.
    grid_t_ns : numpy.ndarray
        Shape (n,), int64: the ticks, ns on the log's clock.

    Returns
    -------
    series : list of Series
        Setpoint, measured (if any), then q, q̇, q̈ of each run.
    group : PanelGroup
        The signal's panels, named after it.
    """
    name = sig.name
    series: list[Series] = []
    sp = sig.pair.setpoint
    series.append(Series(entity_path(name, "setpoint"), "setpoint", sp.t_ns, sp.values,
                         SETPOINT_COLOR, width=1.5, step=True))
    pos = [series[-1].path]
    if sig.pair.measured is not None and len(sig.pair.measured):
        m = sig.pair.measured
        series.append(Series(entity_path(name, "measured"), "measured", m.t_ns, m.values,
                             MEASURED_COLOR, width=1.5))
        pos.append(series[-1].path)
    vel: list[str] = []
    acc: list[str] = []
    vel_values: list[np.ndarray] = []
    acc_values: list[np.ndarray] = []
    for i, run in enumerate(sig.runs):
        color = FILTER_COLORS[i % len(FILTER_COLORS)]
        out = run.output
        for comp, values, paths in (("q", out.q, pos), ("qd", out.qd, vel), ("qdd", out.qdd, acc)):
            series.append(Series(entity_path(name, run.label, comp), run.label, grid_t_ns, values, color,
                                 width=2.0))
            paths.append(series[-1].path)
        vel_values.append(out.qd)
        acc_values.append(out.qdd)
    panels = (
        Panel(f"{name}: position", tuple(pos)),
        Panel(f"{name}: velocity (/s)", tuple(vel), robust_range(vel_values)),
        Panel(f"{name}: acceleration (/s²)", tuple(acc), robust_range(acc_values)),
    )
    return series, PanelGroup(name, panels, shares=(1.2, 1.0, 1.0))


def _view(panel: Panel) -> rrb.View:
    """One panel as a plot (time axis linked to the others, legend, tooltips), a 3-D or a text view."""
    import rerun.blueprint as rrb

    if panel.kind == "3d":
        return rrb.Spatial3DView(name=panel.title, origin="/",
                                 contents=[f"+ /{p}/**" for p in panel.paths])
    if panel.kind == "text":
        return rrb.TextDocumentView(origin=f"/{panel.paths[0]}", name=panel.title)
    if panel.kind == "scatter":
        side = _SCATTER_SIZE
        return rrb.Spatial2DView(origin=f"/{panel.paths[0]}", name=panel.title,
                                 visual_bounds=rrb.VisualBounds2D(x_range=[-0.3 * side, 1.1 * side],
                                                                  y_range=[-0.15 * side, 1.2 * side]))
    return rrb.TimeSeriesView(
        name=panel.title,
        origin="/",
        contents=[f"+ /{p}" for p in panel.paths],
        axis_x=rrb.TimeAxis(link="LinkToGlobal"),
        axis_y=rrb.ScalarAxis(range=panel.y_range) if panel.y_range is not None else None,
        plot_legend=rrb.PlotLegend("RightTop", visible=panel.legend),
        interaction=rrb.PlotInteraction(tooltip_mode="All"),
    )


def _container(g: PanelGroup) -> rrb.Container:
    import rerun.blueprint as rrb

    views = [_view(p) for p in g.panels]
    if g.columns is not None:
        return rrb.Grid(contents=views, grid_columns=g.columns, name=g.name)
    return rrb.Vertical(contents=views, row_shares=list(g.shares) if g.shares else None, name=g.name)


def build_blueprint(groups: Sequence[PanelGroup], *, timeline: str = TIMELINE) -> rrb.Blueprint:
    """Lay out panel groups: one group alone, several as tabs (the first shown).

    Parameters
    ----------
    groups : sequence of PanelGroup
        In tab order.
    timeline : str
        The timeline the time panel starts on.

    Returns
    -------
    rerun.blueprint.Blueprint
        The layout; the time panel shows ``timeline``, paused, and side panels start collapsed.
    """
    import rerun.blueprint as rrb

    columns = [_container(g) for g in groups]
    root = columns[0] if len(columns) == 1 else rrb.Tabs(contents=columns, active_tab=0)
    return rrb.Blueprint(
        root,
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=timeline, play_state="paused"),
        auto_layout=False,
        auto_views=False,
    )


def send_series(rec: rr.RecordingStream, s: Series, out_path: Path, *, duration: bool = False) -> None:
    """Log one series's style (static) and its samples (one column-wise send) to a recording.

    Parameters
    ----------
    rec : rerun.RecordingStream
        The recording (saving to ``out_path``).
    s : Series
        The series.
    out_path : Path
        The recording's file, for the error message.
    duration : bool
        Send ``log_time`` as durations (a relative clock, :func:`is_relative_clock`), not timestamps.

    Raises
    ------
    OutputError
        If ``t_ns`` is not int64 of the values' shape.
    """
    import rerun as rr

    t = np.asarray(s.t_ns)
    v = np.ascontiguousarray(s.values, dtype=np.float64)
    if t.dtype != np.int64 or t.shape != v.shape or t.ndim != 1:
        raise OutputError(f"t_ns ({t.dtype}, {t.shape}) must be int64 of the values' shape {v.shape}",
                          source=str(out_path), where=f"series {s.path}")
    if s.points:
        style: Any = rr.SeriesPoints(colors=[s.color], names=[s.name], markers="circle",
                                     marker_sizes=[s.width])
    else:
        style = rr.SeriesLines(colors=[s.color], names=[s.name], widths=[s.width],
                               interpolation_mode="StepAfter" if s.step else "Linear",
                               aggregation_policy="MinMax")
    rec.log(s.path, style, static=True, strict=True)
    if not v.size:
        return
    if s.timeline == TIMELINE:
        index = _time_column(TIMELINE, t, duration)
    else:
        index = rr.TimeColumn(s.timeline, sequence=t)
        v = np.where(np.isfinite(v), v, np.nan)
    rec.send_columns(s.path, indexes=[index], columns=rr.Scalars.columns(scalars=v), strict=True)



def _send_body(rec: rr.RecordingStream, b: Body3D, out_path: Path, duration: bool = False) -> None:
    """Log a body: its whole trajectory (static), a cross for its arms, and its pose per tick."""
    import rerun as rr

    t = np.asarray(b.t_ns)
    pos = np.ascontiguousarray(b.position, dtype=np.float64)
    quat = np.ascontiguousarray(b.quaternion, dtype=np.float64)
    if t.ndim != 1 or pos.shape != (t.size, 3) or quat.shape != (t.size, 4):
        raise OutputError(f"a body needs t_ns (n,), position (n, 3), quaternion (n, 4); got {t.shape}, "
                          f"{pos.shape}, {quat.shape}", source=str(out_path), where=f"body {b.path}")
    ok = np.isfinite(pos).all(axis=1) & np.isfinite(quat).all(axis=1)
    t, pos, quat = t[ok], pos[ok], quat[ok]
    if not t.size:
        return
    # lines 2 UI points wide whatever the zoom (negative radii are UI points in Rerun)
    rec.log(f"{b.path}/trajectory", rr.LineStrips3D([pos], colors=[b.color], radii=[-2.0]),
            static=True)
    extent = float(np.max(np.ptp(pos, axis=0))) if len(pos) > 1 else 0.0
    a = max(b.arm, extent / 40.0)  # visible at the trajectory's scale
    rec.log(f"{b.path}/body/frame", rr.Boxes3D(half_sizes=[[a, a / 8, a / 20], [a / 8, a, a / 20]],
                                               colors=[b.color, b.color], labels=[b.name, ""],
                                               fill_mode="Solid"), static=True)
    index = _time_column(TIMELINE, t, duration)
    rec.send_columns(f"{b.path}/body", indexes=[index],
                     columns=rr.Transform3D.columns(translation=pos, quaternion=quat))


def write_recording(out_path: Path | None, series: Sequence[Series], groups: Sequence[PanelGroup], *,
                    app_id: str = "mcs-replay", recording_name: str | None = None,
                    bodies: Sequence[Body3D] = (), texts: Mapping[str, str] | None = None,
                    timeline: str = TIMELINE, scatters: Sequence[Scatter] = (),
                    properties: Mapping[str, Mapping[str, str]] | None = None,
                    duration: bool = False, live: str | None = None) -> None:
    """Write series and a blueprint made of panel groups to an .rrd file.

    Parameters
    ----------
    out_path : Path or None
        The file to write (replaced if it exists); ``-`` (:data:`STDOUT`): stream to stdout (for
        ``| rerun -``); None: no file (``live`` only).
    series : sequence of Series
        Every series to log; each panel's paths should be among theirs.
    groups : sequence of PanelGroup
        The layout, at least one group.
    app_id : str
        The Rerun application id (recordings with the same id share viewer settings).
    recording_name : str, optional
        The name the viewer shows for the recording.
    bodies : sequence of Body3D
        Rigid bodies for 3-D panels.
    texts : mapping of str to str, optional
        Entity path -> a text (shown by a ``"text"`` panel), logged once, statically.
    timeline : str
        The timeline the viewer starts on.
    scatters : sequence of Scatter
        Scatters for ``"scatter"`` panels (logged statically).
    properties : mapping, optional
        Recording properties: name -> (key -> text), each sent with ``send_property`` (shown in the
        viewer's recording panel), e.g. the recovery record ``mcs_replay.recovery``
        (:mod:`mcs_replay.io.recovery`).
    duration : bool
        ``log_time`` as durations (a log on a relative clock: :func:`is_relative_clock`).
    live : str, optional
        Stream to a viewer too: :data:`SPAWN` starts one (``--spawn``), else the gRPC address of a
        running one (``--connect``, e.g. :data:`DEFAULT_CONNECT`).

    Raises
    ------
    OutputError
        If the file cannot be written, there is no panel group, or a series's arrays do not match.
    """
    import rerun as rr

    if not groups:
        raise OutputError("nothing to write: no panel", source=str(out_path))
    to_stdout = out_path is not None and str(out_path) == STDOUT
    if to_stdout and live is not None:
        raise OutputError("--rrd - streams to stdout: give --spawn/--connect without it, or --rrd FILE",
                          source=STDOUT)
    if out_path is None and live is None:
        raise OutputError("nothing to write: no file and no viewer")
    where = str(out_path) if out_path is not None else str(live)
    blueprint = build_blueprint(groups, timeline=timeline)
    rec = rr.RecordingStream(app_id, send_properties=True)
    try:
        try:
            if to_stdout:
                rec.stdout(default_blueprint=blueprint)  # for `| rerun -`
            elif live is None:
                rec.save(str(out_path), default_blueprint=blueprint)
            else:
                sinks: list[Any] = [rr.FileSink(str(out_path))] if out_path is not None else []
                if live == SPAWN:  # a viewer of its own, as Rerun's examples' --spawn
                    rec.spawn(connect=False)
                    sinks.append(rr.GrpcSink())
                else:
                    sinks.append(rr.GrpcSink(live))
                rec.set_sinks(*sinks, default_blueprint=blueprint)
        except (OSError, RuntimeError, ValueError) as e:  # rerun's "Failed to create file: ..."
            raise OutputError(f"cannot write the Rerun recording: {e}", source=where) from None
        if recording_name:
            rec.send_recording_name(recording_name)
        for name, values in (properties or {}).items():
            rec.send_property(name, rr.AnyValues(**{k: str(v) for k, v in values.items()}))
        for path, text in (texts or {}).items():
            rec.log(path, rr.TextDocument(text), static=True)
        for s in series:
            send_series(rec, s, Path(where), duration=duration)
        for b in bodies:
            _send_body(rec, b, Path(where), duration)
        for sc in scatters:
            _send_scatter(rec, sc, Path(where))
        try:
            rec.flush()
        except (OSError, RuntimeError) as e:
            raise OutputError(f"cannot write the Rerun recording: {e}", source=where) from None
    finally:
        rec.disconnect()
    if out_path is not None and not to_stdout and not Path(out_path).is_file():
        raise OutputError("the Rerun recording was not written", source=str(out_path))


def write_rrd(out_path: Path | None, result: PipelineResult, *, app_id: str = "mcs-replay",
              recording_name: str | None = None,
              properties: Mapping[str, Mapping[str, str]] | None = None,
              duration: bool | None = None, live: str | None = None) -> None:
    """Write every signal's raw setpoint, measured state and generator outputs to an .rrd file.

    The recording opens on one column of three panels per signal (position:
    setpoint, measured, every generator's q; velocity: every q̇; acceleration:
    every q̈), several signals as tabs. Each generator has one color in every
    panel; the legend names are the filter labels. A derivative panel whose
    data has spikes (excursions shorter than :data:`SUSTAIN` ticks, as a
    backward difference gives at a step) gets a fixed y-range that shows every
    non-spiky series whole (:func:`robust_range`), so the smooth generators stay
    readable; the spikes run off the panel (zoom out, or clear the view's y-range in the
    selection panel, to see them).

    Parameters
    ----------
    out_path : Path or None
        The file to write (replaced if it exists); ``-``: stdout; None: no file (``live`` only).
    result : PipelineResult
        The pipeline's grid and per-signal results.
    app_id : str
        The Rerun application id.
    recording_name : str, optional
        The name the viewer shows for the recording.
    properties : mapping, optional
        Recording properties (:func:`write_recording`).
    duration : bool, optional
        ``log_time`` as durations; None: when the grid's origin is on a relative clock
        (:func:`is_relative_clock`).
    live : str, optional
        Stream to a viewer too (:func:`write_recording`).

    Raises
    ------
    OutputError
        If the file cannot be written, or the result has no signal.
    """
    if not result.signals:
        raise OutputError("nothing to write: no signal", source=str(out_path))
    series: list[Series] = []
    groups: list[PanelGroup] = []
    for sig in result.signals:
        s, g = signal_panels(sig, result.grid.t_ns)
        series.extend(s)
        groups.append(g)
    if duration is None:
        duration = is_relative_clock(result.grid.origin_ns)
    write_recording(out_path, series, groups, app_id=app_id, recording_name=recording_name,
                    properties=properties, duration=duration, live=live)


_TWIN_COLORS: dict[str, Color] = {"setpoint": (150, 150, 150), "recorded rate": (31, 119, 180),
                                  "twin rate": (255, 127, 14), "recorded command": (31, 119, 180),
                                  "twin command": (255, 127, 14)}


def write_twin_rrd(out_path: Path, series: Mapping[str, Mapping[str, tuple[np.ndarray, np.ndarray]]], *,
                   title: str, start_ns: int = 0) -> None:
    """Write a rate twin's held-out check: per axis a rate panel and a command panel, recorded vs twin.

    Parameters
    ----------
    out_path : Path
        The ``.rrd`` file.
    series : Mapping
        Axis -> name (``setpoint``, ``recorded rate``, ``twin rate``, ``recorded command``,
        ``twin command``) -> ``(t_s, values)``, each shape (m,): s from the log's start and rad/s (rates)
        or unit command; body frame of the log.
    title : str
        The recording's name.
    start_ns : int
        The log's start, ns on its clock (the times are logged at ``start_ns + t_s``).
    """
    out: list[Series] = []
    groups: list[PanelGroup] = []
    for axis, named in series.items():
        panels = []
        for kind, unit in (("rate", "rad/s"), ("command", "unit command")):
            paths = []
            for name, (t, v) in named.items():
                if (kind == "rate") != (name == "setpoint" or name.endswith("rate")):
                    continue
                path = entity_path("twin", axis, kind, name.replace(" ", "_"))
                out.append(Series(path=path, name=name,
                                  t_ns=start_ns + np.round(np.asarray(t) * 1e9).astype(np.int64),
                                  values=np.asarray(v, dtype=np.float64),
                                  color=_TWIN_COLORS.get(name, (0, 0, 0)), step=name == "setpoint"))
                paths.append(path)
            if paths:
                panels.append(Panel(title=f"{axis} {kind}, {unit} (held-out part)", paths=tuple(paths)))
        groups.append(PanelGroup(name=axis, panels=tuple(panels)))
    write_recording(out_path, out, groups, recording_name=title, duration=is_relative_clock(start_ns))
