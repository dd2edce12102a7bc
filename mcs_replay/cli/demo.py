"""``mcs-replay demo``: the filter pipeline on the bundled samples, with no arguments to get wrong."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .._resources import data_dir
from ..exceptions import OutputError
from ..jobs.filter import FilterJob, FilterReport, run_filter_job
from ..jobs.progress import Progress
from ..signals import parse_signal_spec
from ..spec import parse_filter_specs

__all__ = ["DEMO_JOBS", "DemoOutcome", "demo_jobs", "run_demo"]

DEMO_JOBS: dict[str, dict] = {
    "helicopter": {
        "log": "helicopter_telemetry.csv",
        "title": "1-DOF helicopter telemetry (200 Hz; the paper's Sec. IV step sequence)",
        "setpoints": ["angle=setpoint"],
        "measured": ["angle=angle"],
        # the paper's helicopter: h = 0.05 s at h0 = 0.005 s; fd with Table II's inner-loop taus
        "filters": ["mcs:h=0.05", "fd:tau=0.02,tau2=0.99", "bd"],
    },
    "joystick": {
        "log": "joystick_session.mcap",
        "title": "pilot joystick session (sticks x 0.5 rad)",
        "setpoints": ["roll=/joy.axes[0]*0.5", "pitch=/joy.axes[1]*0.5"],
        "measured": ["roll=/attitude.roll", "pitch=/attitude.pitch"],
        # Table II, inner (attitude) loop: MCS h0/h = 0.060; conventional tau1 = 0.02, tau2 = 0.99
        "filters": ["mcs:ratio=0.06", "fd:tau=0.02,tau2=0.99", "bd"],
    },
}
"""The demo's jobs: the same arguments a user would give ``mcs-replay filter``."""


@dataclass(frozen=True)
class DemoOutcome:
    """What the demo did."""

    reports: list[tuple[str, FilterReport]]
    """A title and the report of each job."""
    written: list[Path]
    """Every file written."""


def demo_jobs(out_dir: Path, live: str | None = None) -> list[tuple[str, FilterJob]]:
    """The demo's jobs with their inputs in the bundled samples and outputs in ``out_dir``.

    Parameters
    ----------
    out_dir : Path
        Where the outputs go.
    live : str, optional
        Stream each job's recording into a viewer too (``spawn`` or a gRPC address).
    """
    samples = data_dir("samples")
    jobs = []
    for key, d in DEMO_JOBS.items():
        jobs.append((d["title"], FilterJob(
            log=samples / d["log"],
            setpoints=[parse_signal_spec(s) for s in d["setpoints"]],
            measured=[parse_signal_spec(m) for m in d["measured"]],
            filters=parse_filter_specs(d["filters"]),
            out=out_dir / f"{key}.mcap",
            rrd=out_dir / f"{key}.rrd",
            live=live,
        )))
    return jobs


def run_demo(out_dir: Path, *, live: str | None = None, progress: Progress | None = None) -> DemoOutcome:
    """Run every demo job, writing into ``out_dir`` (created if missing).

    Parameters
    ----------
    out_dir : Path
        Where the outputs go.
    live : str, optional
        Stream each recording into a viewer too: ``spawn`` (``--spawn``) or a gRPC address (``--connect``).
    progress : Progress, optional
        Told of each stage and each file written.
    """
    out_dir = Path(out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(f"cannot create the directory: {e.strerror}", source=str(out_dir)) from None
    jobs = demo_jobs(out_dir, live)
    from ..io.atomic import OutputPath, check_outputs, output_set

    check_outputs([OutputPath(p, flag, ()) for _, job in jobs
                   for flag, p in (("-o", job.out), ("--rrd", job.rrd))],
                  [job.log for _, job in jobs])  # every output of every job, before the first is read
    reports, written = [], []
    with output_set():  # the demo's files appear together, or none of them
        reports, written = _run_jobs(jobs, out_dir, progress)
    return DemoOutcome(reports, written)


def _run_jobs(jobs: list[tuple[str, FilterJob]], out_dir: Path,
              progress: Progress | None) -> tuple[list[tuple[str, FilterReport]], list[Path]]:
    reports, written = [], []
    for title, job in jobs:
        report = run_filter_job(job, command_line=["mcs-replay", "demo", str(out_dir)],
                                progress=progress)
        reports.append((title, report))
        written += report.written
    return reports, written
