"""How a job reports what it is doing: the CLI shows it on stderr, tests and the library ignore it."""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

__all__ = ["NullProgress", "Progress", "UnitCounter", "measured_stage"]


class Progress(Protocol):
    """Where a job reports what it is doing (the CLI shows it on stderr)."""

    def stage(self, msg: str) -> None:
        """A stage starts.

        Parameters
        ----------
        msg : str
            Which stage ("reading X").
        """

    def info(self, msg: str) -> None:
        """A fact worth telling the user.

        Parameters
        ----------
        msg : str
            The fact (the rate chosen, a file written).
        """


class NullProgress:
    """Reports nothing."""

    def stage(self, msg: str) -> None:
        """Ignore ``msg``.

        Parameters
        ----------
        msg : str
            The stage.
        """

    def info(self, msg: str) -> None:
        """Ignore ``msg``.

        Parameters
        ----------
        msg : str
            The fact.
        """


def measured_stage(progress: Progress, msg: str, fraction: Callable[[], float | None]) -> None:
    """A stage starts whose progress can be asked: ``fraction()`` is how far it is, 0 to 1 (None: not known
    yet). A progress with a ``measure`` method (the CLI's) polls it from its own thread to show the percent
    done and the time left; any other is told :meth:`Progress.stage`.

    Parameters
    ----------
    progress : Progress
        Where the job reports.
    msg : str
        Which stage ("reading X").
    fraction : callable
        Thread-safe, cheap: how far the stage is.
    """
    measure = getattr(progress, "measure", None)
    if measure is None:
        progress.stage(msg)
    else:
        measure(msg, fraction)


class UnitCounter:
    """A stage's units done out of a total (a pipeline's runs), as a fraction for :func:`measured_stage`."""

    def __init__(self) -> None:
        self.done = 0
        self.total = 0

    def __call__(self, done: int, total: int) -> None:
        """Record ``done`` of ``total`` units.

        Parameters
        ----------
        done, total : int
            Units done, and in all.
        """
        self.done, self.total = done, total

    def fraction(self) -> float | None:
        """``done / total``; None before the first report.

        Returns
        -------
        float or None
            How far the stage is.
        """
        return self.done / self.total if self.total else None
