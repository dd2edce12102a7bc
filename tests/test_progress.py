"""Progress that tells: each stage's percent done and time left on a terminal, hidden with --quiet and
when stderr is not a terminal; the jobs tell how far reading, filtering and writing are."""

from __future__ import annotations

import sys
from io import StringIO

import pytest
from rich.console import Console

from mcs_replay.cli.common import Stages
from mcs_replay.io.watch import ReadWatch, watch_file, watch_reading
from mcs_replay.jobs.filter import FilterJob, run_filter_job
from mcs_replay.jobs.progress import NullProgress, UnitCounter, measured_stage
from mcs_replay.signals import parse_signal_spec
from mcs_replay.spec import parse_filter_specs

from .conftest import SAMPLES


def fake_terminal() -> tuple[Console, StringIO]:
    buf = StringIO()
    return Console(force_terminal=True, file=buf, width=120, markup=False, highlight=False), buf


def test_a_measured_stage_shows_its_percent_and_time_left_on_a_terminal():
    console, buf = fake_terminal()
    stages = Stages(False, console=console)
    try:
        done = [0.0]
        stages.measure("writing out.mcap", lambda: done[0])
        done[0] = 0.25
        stages.poll()
        stages._live.refresh()
        assert "writing out.mcap" in buf.getvalue() and "25%" in buf.getvalue()
        done[0] = 0.75
        stages.poll()
        stages._live.refresh()
        assert "75%" in buf.getvalue() and "left" in buf.getvalue()
        stages.stage("simulating")  # a stage of unknown length: no percent asked any more
        done[0] = 0.9
        stages.poll()
        stages._live.refresh()
        assert "90%" not in buf.getvalue()
    finally:
        stages.close()


def test_a_fraction_that_fails_or_is_unknown_never_stops_the_work():
    console, buf = fake_terminal()
    stages = Stages(False, console=console)
    try:
        stages.measure("reading x", lambda: None)
        stages.poll()
        stages.measure("reading y", lambda: 1 / 0)
        stages.poll()
        stages._live.refresh()
        assert "reading y" in buf.getvalue()
    finally:
        stages.close()


def test_quiet_shows_nothing_even_on_a_terminal():
    console, buf = fake_terminal()
    stages = Stages(True, console=console)
    stages.stage("reading x")
    stages.measure("writing y", lambda: 0.5)
    stages.info("a fact")
    stages.poll()
    stages.close()
    assert buf.getvalue() == ""


def test_not_a_terminal_gives_one_plain_line_per_stage(capsys):
    assert not sys.stderr.isatty()  # pytest captures stderr
    stages = Stages(False)
    stages.measure("reading x.mcap", lambda: 0.5)
    stages.poll()
    stages.info("rate: 100 Hz")
    stages.close()
    assert capsys.readouterr().err.splitlines() == ["mcs-replay: reading x.mcap", "mcs-replay: rate: 100 Hz"]


def test_measured_stage_falls_back_to_stage():
    seen = []

    class Plain(NullProgress):
        def stage(self, msg: str) -> None:
            seen.append(msg)

    measured_stage(Plain(), "reading x", lambda: 0.5)
    assert seen == ["reading x"]


def test_the_watch_follows_the_newest_file(tmp_path):
    p = tmp_path / "f.bin"
    p.write_bytes(b"x" * 1000)
    watch = ReadWatch()
    assert watch.fraction() is None
    with p.open("rb") as f:
        watch.add(f, 1000)
        f.read(250)
        assert watch.fraction() == 0.25
    assert watch.fraction() == 1.0  # closed
    with p.open("rb") as f:
        watch_file(f, 1000)  # no watch open: nothing happens
        with watch_reading() as w:
            watch_file(f, 1000)
            f.read(500)
            assert w.fraction() == 0.5


class Recording(NullProgress):
    """Records each measured stage and, when the next stage starts, how far the previous one got."""

    def __init__(self) -> None:
        self.stages: list[tuple[str, float | None]] = []
        self._last = None

    def _end_last(self) -> None:
        if self._last is not None:
            msg, fraction = self._last
            self.stages.append((msg, fraction()))
            self._last = None

    def stage(self, msg: str) -> None:
        self._end_last()
        self.stages.append((msg, None))

    def measure(self, msg: str, fraction) -> None:
        self._end_last()
        self._last = (msg, fraction)


@pytest.mark.parametrize("out_name", ["out.mcap", "out.csv"])
def test_the_filter_job_tells_how_far_reading_filtering_and_writing_are(tmp_path, out_name):
    job = FilterJob(log=SAMPLES / "joystick_session.mcap",
                    setpoints=[parse_signal_spec(t) for t in ("roll=/joy.axes[0]", "pitch=/joy.axes[1]")],
                    filters=parse_filter_specs(["mcs", "fd"]), out=tmp_path / out_name)
    progress = Recording()
    run_filter_job(job, progress=progress)
    progress._end_last()
    got = dict(progress.stages)
    log = str(SAMPLES / "joystick_session.mcap")
    assert got[f"reading {log}"] == 1.0  # the MCAP read to its end, followed by the watch
    assert got["filtering"] == 1.0  # 4 of 4 runs
    # writing an MCAP reads the input again (its records pass through): followed too; a CSV is not read
    assert got[f"writing {tmp_path / out_name}"] == (1.0 if out_name == "out.mcap" else None)


def test_the_pipeline_counts_its_runs():
    counter = UnitCounter()
    assert counter.fraction() is None
    seen = []

    def done(d: int, t: int) -> None:
        seen.append((d, t))
        counter(d, t)

    import numpy as np

    from mcs_replay.pipeline import run_filters
    from mcs_replay.signals import Signal, SignalPair
    from mcs_replay.ticks import Window, hold_pairs

    t = np.arange(100, dtype=np.int64) * 10_000_000
    pairs = {n: SignalPair(Signal(n, t, np.sin(t / 1e9))) for n in ("a", "b")}
    run_filters(hold_pairs(pairs, Window(), origin_ns=0), parse_filter_specs(["mcs", "fd", "bd"]), done=done)
    assert seen == [(k, 6) for k in range(1, 7)] and counter.fraction() == 1.0


def test_the_cli_hides_the_bar_with_quiet_and_off_a_terminal(tmp_path):
    from .conftest import run_cli

    out = tmp_path / "o.csv"
    proc = run_cli("filter", str(SAMPLES / "helicopter_telemetry.csv"), "-s", "setpoint", "-f", "mcs", "-o",
                   str(out))
    assert proc.returncode == 0, proc.stderr
    assert "mcs-replay: reading" in proc.stderr and "%" not in proc.stderr and "\x1b[" not in proc.stderr
    proc = run_cli("filter", str(SAMPLES / "helicopter_telemetry.csv"), "-s", "setpoint", "-f", "mcs", "-o",
                   str(out), "-q")
    assert proc.returncode == 0 and proc.stderr == ""


def test_a_real_terminal_shows_the_bar(tmp_path):
    # a pty as stderr: the bar is drawn (and cleared at the end: transient)
    pty = pytest.importorskip("pty")
    import os
    import subprocess

    master, slave = pty.openpty()
    big = tmp_path / "big.mcap"
    big.write_bytes((SAMPLES / "joystick_session.mcap").read_bytes())
    proc = subprocess.Popen([sys.executable, "-m", "mcs_replay", "filter", str(big), "-s", "/joy.axes[0]",
                             "-f", "mcs", "-o", str(tmp_path / "o.mcap")], stderr=slave,
                            stdout=subprocess.PIPE)
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 65536)
        except OSError:  # the child closed its end
            break
        if not data:
            break
        chunks.append(data)
    proc.wait(timeout=300)
    os.close(master)
    text = b"".join(chunks).decode(errors="replace")
    assert proc.returncode == 0, text
    assert "\x1b[" in text and "filtering" in text  # drawn by rich on the terminal
