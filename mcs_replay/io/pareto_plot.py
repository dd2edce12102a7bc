"""A picture of a sweep's Pareto fronts (PNG, SVG or HTML: :mod:`.plot_writer`; matplotlib imported only when
one is drawn)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..exceptions import OutputError

__all__ = ["FrontPlot", "axis_scale", "use_log_scale", "write_front_plot"]

LOG_SPAN = 100.0
"""An axis whose positive values span more than this factor is drawn on a log scale."""


@dataclass(frozen=True, eq=False)
class FrontPlot:
    """One panel: every setting as a point, the front's settings highlighted and joined."""

    title: str
    """The panel's title (the axis and what the points are)."""
    x_label: str
    """The x metric with its unit (lag-like, lower is better)."""
    y_label: str
    """The y metric with its unit (roughness-like, lower is better)."""
    x: np.ndarray
    """Shape (n,), float64: each setting's x (non-finite: not drawn)."""
    y: np.ndarray
    """Shape (n,), float64: each setting's y."""
    on_front: np.ndarray
    """Shape (n,), bool: on the Pareto front."""
    labels: tuple[str, ...]
    """Each setting's label (the front's are written beside their points, at most :data:`MAX_LABELS`)."""


MAX_LABELS = 12
"""The most front points labelled in a panel (evenly along the front, its two ends included)."""


def use_log_scale(values: np.ndarray) -> bool:
    """Whether an axis is clearer on a log scale: all finite values > 0, spanning more than :data:`LOG_SPAN`.

    Parameters
    ----------
    values : numpy.ndarray
        Shape (n,), the axis's values (non-finite ones ignored).
    """
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    return bool(v.size > 1 and np.all(v > 0) and v.max() / v.min() > LOG_SPAN)


def axis_scale(values: np.ndarray) -> str:
    """``"log"`` (:func:`use_log_scale`), ``"symlog"`` (the same, but with zeros: linear up to the least
    positive value) or ``"linear"``.

    Parameters
    ----------
    values : numpy.ndarray
        Shape (n,), the axis's values (non-finite ones ignored).
    """
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    if use_log_scale(v):
        return "log"
    if v.size > 1 and np.all(v >= 0) and use_log_scale(v[v > 0]):
        return "symlog"
    return "linear"


def _labelled(n: int) -> list[int]:
    if n <= MAX_LABELS:
        return list(range(n))
    return sorted({round(i) for i in np.linspace(0, n - 1, MAX_LABELS)})


def write_front_plot(path: Path, panels: Sequence[FrontPlot], *, title: str = "") -> None:
    """Draw the panels side by side (one per axis of the sweep) and write them as PNG, SVG or HTML.

    Parameters
    ----------
    path : Path
        The ``.png``, ``.svg`` or ``.html`` file (replaced whole, joining the command's output set, or left
        as it was on an error).
    panels : sequence of FrontPlot
        At least one.
    title : str
        The figure's title.

    Raises
    ------
    OutputError
        If there is no panel, the suffix is not a plot's, matplotlib is missing, or the file cannot be
        written.
    """
    from .atomic import atomic_output
    from .plot_writer import plot_kind, save_figure

    kind = plot_kind(path)
    if not panels:
        raise OutputError("nothing to plot: no axis", source=str(path))
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        raise OutputError("--plot needs matplotlib (pip install 'mcs-replay[plot]')",
                          source=str(path)) from None
    fig = Figure(figsize=(6.4 * len(panels), 4.8), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(panels), squeeze=False)[0]
    for ax, p in zip(axes, panels, strict=True):
        x, y = np.asarray(p.x, dtype=np.float64), np.asarray(p.y, dtype=np.float64)
        front = np.asarray(p.on_front, dtype=bool)
        ok = np.isfinite(x) & np.isfinite(y)
        rest = ok & ~front
        ax.scatter(x[rest], y[rest], s=14, color="0.6", label=f"dominated ({int(rest.sum())})", zorder=2)
        idx = np.flatnonzero(front & ok)
        idx = idx[np.lexsort((y[idx], x[idx]))]
        ax.plot(x[idx], y[idx], "-o", color="tab:red", markersize=5, linewidth=1.5,
                label=f"Pareto front ({idx.size})", zorder=3)
        for j in _labelled(idx.size):
            i = idx[j]
            ax.annotate(p.labels[i], (x[i], y[i]), textcoords="offset points", xytext=(5, 4), fontsize=7,
                        color="tab:red")
        for values, set_scale in ((x[ok], ax.set_xscale), (y[ok], ax.set_yscale)):
            scale = axis_scale(values)
            if scale == "log":
                set_scale("log")
            elif scale == "symlog":
                set_scale("symlog", linthresh=float(np.min(values[values > 0])))
        left_out = int((~ok).sum())
        ax.set_xlabel(p.x_label + " (lower is better)")
        ax.set_ylabel(p.y_label + " (lower is better)")
        ax.set_title(p.title + (f"; {left_out} not drawn (undefined or not meaningful)" if left_out else ""),
                     fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    if title:
        fig.suptitle(title, fontsize=10)
    with atomic_output(path) as tmp:
        save_figure(fig, tmp, kind, title=title)
