"""A picture of a run for people who do not open a viewer: ``--plot OUT.png|OUT.svg|OUT.html``.

Drawn with matplotlib (the ``plot`` extra: ``pip install 'mcs-replay[plot]'``), imported only when a
plot is asked for, with its non-interactive Agg backend (no display needed). One column of panels,
time on the x-axis in s since the log's start, each panel's y-axis labelled with its quantity and
unit. ``.html`` is the SVG in a page of its own.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..exceptions import OutputError

__all__ = ["PLOT_SUFFIXES", "Line", "PlotPanel", "plot_kind", "save_figure", "write_plot"]

PLOT_SUFFIXES = (".png", ".svg", ".html")
"""The suffixes ``--plot`` takes."""


@dataclass(frozen=True)
class Line:
    """One curve of a panel."""

    label: str
    """Its legend entry."""
    t_s: np.ndarray
    """Shape (n,), s since the log's start."""
    values: np.ndarray
    """Shape (n,), in the panel's unit."""
    color: tuple[int, int, int] = (31, 119, 180)
    """RGB, 0-255."""
    step: bool = False
    """Drawn as a zero-order hold (a setpoint)."""
    dashed: bool = False
    """Dashed (a recorded response beside simulated ones)."""


@dataclass(frozen=True)
class PlotPanel:
    """One panel: a title, a y label with its unit, its curves."""

    title: str
    """Above the panel."""
    ylabel: str
    """The y-axis: quantity and unit, e.g. ``angle [rad]``."""
    lines: Sequence[Line] = field(default_factory=tuple)
    """The curves."""


def write_plot(path: Path, panels: Sequence[PlotPanel], *, title: str = "",
               suffix: str | None = None) -> None:
    """Draw the panels in one column and save them as PNG, SVG or an HTML page holding the SVG.

    Parameters
    ----------
    path : Path
        The file to write (its suffix, or ``suffix``, picks the format).
    panels : sequence of PlotPanel
        The panels, top to bottom.
    title : str
        Above the figure.
    suffix : str, optional
        The format (``.png``, ``.svg``, ``.html``) when ``path`` is a temporary file.

    Raises
    ------
    OutputError
        If matplotlib is not installed, the suffix is unknown, or there is no panel.
    """
    kind = plot_kind(path, suffix)
    if not panels:
        raise OutputError("nothing to plot", source=str(path))
    try:
        import matplotlib

        matplotlib.use("Agg", force=True)
        import matplotlib.pyplot as plt
    except ImportError:
        raise OutputError("--plot needs matplotlib (pip install 'mcs-replay[plot]')",
                          source=str(path)) from None
    fig, axes = plt.subplots(len(panels), 1, figsize=(10, 2.6 * len(panels) + 0.6), sharex=True,
                             squeeze=False)
    try:
        for ax, panel in zip(axes[:, 0], panels, strict=True):
            for ln in panel.lines:
                color = tuple(c / 255 for c in ln.color)
                t, v = np.asarray(ln.t_s, dtype=float), np.asarray(ln.values, dtype=float)
                if ln.step:
                    ax.step(t, v, where="post", color=color, label=ln.label, linewidth=1.2)
                else:
                    ax.plot(t, v, color=color, label=ln.label, linewidth=1.2,
                            linestyle="--" if ln.dashed else "-")
            ax.set_title(panel.title, fontsize=10, loc="left")
            ax.set_ylabel(panel.ylabel)
            ax.grid(True, alpha=0.3)
            if panel.lines:
                ax.legend(fontsize=8, loc="best")
        axes[-1, 0].set_xlabel("time since the log's start [s]")
        if title:
            fig.suptitle(title, fontsize=11)
        fig.tight_layout()
        save_figure(fig, path, kind, title=title)
    finally:
        plt.close(fig)


def plot_kind(path: Path, suffix: str | None = None) -> str:
    """The format of a plot: its suffix, lower case, checked to be one of :data:`PLOT_SUFFIXES`.

    Parameters
    ----------
    path : Path
        The file.
    suffix : str, optional
        The format, when ``path`` is a temporary file.

    Raises
    ------
    OutputError
        For another suffix.
    """
    kind = (suffix or Path(path).suffix).lower()
    if kind not in PLOT_SUFFIXES:
        raise OutputError(f"a plot must end in {', '.join(PLOT_SUFFIXES)}", source=str(path))
    return kind


def save_figure(fig: Any, path: Path, kind: str, *, title: str = "") -> None:
    """Save a matplotlib figure as PNG, SVG or an HTML page holding the SVG.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure, drawn.
    path : Path
        The file to write.
    kind : str
        ``.png``, ``.svg`` or ``.html`` (:func:`plot_kind`).
    title : str
        The HTML page's title.

    Raises
    ------
    OutputError
        If the file cannot be written.
    """
    try:
        if kind == ".html":
            import io

            buf = io.StringIO()
            fig.savefig(buf, format="svg")
            svg = buf.getvalue()
            svg = svg[svg.find("<svg"):]
            head = ('<!DOCTYPE html>\n<html><head><meta charset="utf-8">'
                    f'<title>{_escape(title)}</title></head>')
            Path(path).write_text(f"{head}\n<body>\n{svg}\n</body></html>\n", encoding="utf-8")
        else:
            fig.savefig(path, format=kind[1:], dpi=110)
    except OSError as e:
        raise OutputError(f"cannot write the plot: {e.strerror or e}", source=str(path)) from None


def _escape(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
