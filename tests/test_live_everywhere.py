"""Issue 10, the rest: live viewing and ``--plot`` on every command that writes a recording.

``--spawn``, ``--connect [ADDR]`` and ``--rrd -`` on ``sweep``, ``fit`` (both plants), ``reproduce`` and
``demo`` (its recordings), through the one mechanism ``filter`` and ``replay`` use
(:func:`mcs_replay.cli.common.live_target`, :func:`mcs_replay.io.rerun_writer.recording_target`): tested
with the Rerun SDK's network edge recorded (spawn, the sinks), against Rerun's own headless receiver, and
by reading ``--rrd -``'s stdout as ``| rerun -`` does. ``--plot`` on ``sweep`` (the Pareto front) and
``fit`` (recorded against fitted) in every format, axes labelled with units, checked before the work
and written all or nothing with the other outputs. The sweep's (and reproduce's, fit's) recording of a
log on a relative clock has a duration timeline.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from .conftest import (
    SAMPLES,
    assert_one_line_error,
    cli_in_process,
    log_time_types,
    received_entities,
    rerun_receiver,
    verify_rrd_stream,
)
from .twin_log import write_twin_folder

HELI = SAMPLES / "helicopter_telemetry.csv"
JOY = SAMPLES / "joystick_session.mcap"

SWEEP = ["sweep", str(HELI), "-s", "setpoint", "-m", "angle", "-f", "mcs:ratio=0.05|0.1"]
FIT = ["fit", str(HELI), "--plant", "helicopter", "-m", "angle", "-u", "u"]
REPRODUCE = ["reproduce", "heli-steps"]


@pytest.fixture(scope="module")
def twin_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A short synthetic PX4 flight (tests/twin_log.py) the rate twin fits in a few seconds."""
    return write_twin_folder(tmp_path_factory.mktemp("twin") / "flight", duration_s=20.0)


def _twin(log: Path) -> list[str]:
    return ["fit", str(log), "--plant", "quadrotor-rate", "--axes", "roll"]


def _commands(twin_log: Path) -> dict[str, list[str]]:
    return {"sweep": SWEEP, "fit": FIT, "fit-twin": _twin(twin_log), "reproduce": REPRODUCE}


# ---------------------------------------------------------------------------------------------------
# every command that writes a recording offers the viewer


def test_every_command_with_a_recording_offers_spawn_and_connect():
    """A command that writes a Rerun recording (an --rrd option, or demo's) takes --spawn and --connect,
    and its --rrd takes - (stdout)."""
    import typer.main

    from mcs_replay.cli import app

    group = typer.main.get_command(app)
    with_rrd = set()
    for name, command in group.commands.items():
        opts = {o for p in command.params for o in p.opts}
        if "--rrd" in opts or name == "demo":
            with_rrd.add(name)
            assert {"--spawn", "--connect"} <= opts, name
        if "--rrd" in opts:
            rrd = next(p for p in command.params if "--rrd" in p.opts)
            assert "- streams" in (rrd.help or ""), name
    assert {"filter", "replay", "sweep", "fit", "reproduce", "demo"} <= with_rrd


@pytest.mark.parametrize("which", ["sweep", "fit", "fit-twin", "reproduce"])
def test_spawn_starts_a_viewer_and_streams_the_recording(capsys, tmp_path, sdk_edge, twin_log, which):
    code, _, err = cli_in_process(capsys, *_commands(twin_log)[which], "--spawn", "-q")
    assert code == 0, err
    assert sdk_edge["spawn"] == [{"connect": False}]
    assert sdk_edge["grpc"] == [None]  # the spawned viewer's default address
    (sinks, blueprint), = sdk_edge["sinks"]
    assert len(sinks) == 1 and blueprint is not None  # the viewer alone: no file


@pytest.mark.parametrize("which", ["sweep", "fit", "fit-twin"])
def test_connect_writes_the_file_too_and_takes_rerun_default(capsys, tmp_path, sdk_edge, twin_log, which):
    from mcs_replay.cli.common import DEFAULT_CONNECT

    rrd = tmp_path / "x.rrd"
    code, _, err = cli_in_process(capsys, *_commands(twin_log)[which], "--rrd", str(rrd), "--connect", "-q")
    assert code == 0, err
    assert sdk_edge["grpc"] == [DEFAULT_CONNECT] and sdk_edge["spawn"] == []
    (sinks, _), = sdk_edge["sinks"]
    assert len(sinks) == 2  # the file (a temporary one, renamed at the end) and the viewer
    assert rrd.is_file()


def test_reproduce_streams_every_experiment_into_the_viewer(capsys, sdk_edge):
    code, _, err = cli_in_process(capsys, "reproduce", "heli-steps", "heli-sine", "--connect",
                                  "localhost:9000", "-q")
    assert code == 0, err
    assert sdk_edge["grpc"] == ["localhost:9000"] * 2  # one recording per experiment


def test_demo_streams_its_recordings_into_the_viewer_and_writes_its_files(capsys, tmp_path, sdk_edge):
    code, _, err = cli_in_process(capsys, "demo", str(tmp_path / "d"), "--spawn")
    assert code == 0, err
    assert len(sdk_edge["spawn"]) == 2 and len(sdk_edge["sinks"]) == 2  # helicopter and joystick
    assert all(len(sinks) == 2 for sinks, _ in sdk_edge["sinks"])  # each: its file and the viewer
    assert {p.name for p in (tmp_path / "d").iterdir()} == {"helicopter.mcap", "helicopter.rrd",
                                                              "joystick.mcap", "joystick.rrd"}


def test_rrd_stdout_with_a_viewer_is_refused_before_reading(capsys, tmp_path, no_reading):
    for args in (SWEEP, FIT, REPRODUCE):
        code, _, err = cli_in_process(capsys, *args, "--rrd", "-", "--spawn")
        assert_one_line_error(code, err, "--rrd - streams to stdout")
    assert no_reading == []


@pytest.mark.parametrize("which", ["sweep", "fit", "fit-twin", "reproduce"])
def test_rrd_to_stdout_is_a_recording_and_the_tables_go_to_stderr(tmp_path, twin_log, which):
    proc = subprocess.run([sys.executable, "-m", "mcs_replay", *_commands(twin_log)[which], "--rrd", "-"],
                          capture_output=True, timeout=600, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr.decode()
    verify_rrd_stream(proc.stdout)  # nothing but the recording on stdout, as `| rerun -` reads it
    assert proc.stdout.startswith(b"RRF2")
    assert "┃" in proc.stderr.decode() or "─" in proc.stderr.decode()  # the tables, on stderr
    assert list(tmp_path.iterdir()) == []  # no file


def test_reproduce_rrd_stdout_carries_every_experiment(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "mcs_replay", "reproduce", "heli-steps", "heli-sine",
                           "--rrd", "-", "-q"], capture_output=True, timeout=600, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr.decode()
    verify_rrd_stream(proc.stdout)
    from .conftest import RERUN

    printed = subprocess.run([str(RERUN), "rrd", "print"], input=proc.stdout, capture_output=True).stdout
    assert printed.count(b"RecordingInfo:name") == 2


@pytest.mark.parametrize("which, expected", [
    ("sweep", {"/pareto/setpoint/front", "/pareto_notes"}),
    ("fit", {"/fit/angle/measured", "/fit/angle/fitted", "/fit/command/command"}),
    ("reproduce", {"/fair_mode/reading_normalized/setpoint", "/fair_mode/reading_normalized/mcs"}),
])
def test_connect_streams_into_a_headless_receiver(tmp_path, which, expected):
    """`--connect ADDR` against Rerun's own headless receiver (`rerun --port P --save FILE`)."""
    args = {"sweep": SWEEP, "fit": FIT, "reproduce": REPRODUCE}[which]
    work = tmp_path / "work"
    work.mkdir()
    with rerun_receiver(tmp_path) as (address, saved):
        proc = subprocess.run([sys.executable, "-m", "mcs_replay", *args, "--connect", address, "-q"],
                              capture_output=True, text=True, timeout=600, cwd=work)
        assert proc.returncode == 0, proc.stderr
    assert expected <= received_entities(saved)
    assert list(work.iterdir()) == []  # no file of ours


# ---------------------------------------------------------------------------------------------------
# --plot on sweep and fit


@pytest.mark.parametrize("suffix, magic", [(".png", b"\x89PNG"), (".svg", b"<?xml"),
                                           (".html", b"<!DOCTYPE html>")])
def test_sweep_plot_of_the_pareto_front(capsys, tmp_path, suffix, magic):
    pytest.importorskip("matplotlib")
    out = tmp_path / f"front{suffix}"
    code, _, err = cli_in_process(capsys, *SWEEP, "--plot", str(out), "-q")
    assert code == 0, err
    data = out.read_bytes()
    assert data.startswith(magic)
    if suffix != ".png":
        text = data.decode()
        assert "<svg" in text and "lag_qd_s [s] (lower is better)" in text and "noise_gain_qd [1/s]" in text
        assert "Pareto front" in text


def test_fit_plot_is_measured_against_fitted_angle(capsys, tmp_path):
    pytest.importorskip("matplotlib")
    out = tmp_path / "fit.svg"
    code, _, err = cli_in_process(capsys, *FIT, "--plot", str(out), "-q")
    assert code == 0, err
    text = out.read_text()
    for label in ("angle [rad]", "residual [LSB]", "u [-1 to 1]", "time since the log's start [s]",
                  "measured", "fitted"):
        assert label in text, label


def test_twin_fit_plot_is_recorded_against_twin_per_axis(capsys, tmp_path, twin_log):
    pytest.importorskip("matplotlib")
    out = tmp_path / "twin.html"
    code, _, err = cli_in_process(capsys, *_twin(twin_log), "--axes", "roll,pitch", "--plot", str(out), "-q")
    assert code == 0, err
    text = out.read_text()
    assert text.startswith("<!DOCTYPE html>")
    for label in ("roll rate [rad/s]", "roll command [unit command]", "pitch rate [rad/s]",
                  "pitch command [unit command]", "recorded rate", "twin rate", "held-out part"):
        assert label in text, label


@pytest.mark.parametrize("args", [SWEEP, FIT], ids=["sweep", "fit"])
def test_plot_checked_before_the_log_is_read(capsys, tmp_path, no_reading, args):
    code, _, err = cli_in_process(capsys, *args, "--plot", str(tmp_path / "p.jpg"))
    assert_one_line_error(code, err, "p.jpg", "must end in .png or .svg or .html")
    code, _, err = cli_in_process(capsys, *args, "--plot", str(tmp_path / "nodir" / "p.png"))
    assert_one_line_error(code, err, "nodir", "does not exist")
    assert no_reading == []


def _failing_plot(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every picture fails as it is saved (as on a full disk), after the other outputs are written."""
    import mcs_replay.io.plot_writer as plot_writer
    from mcs_replay.exceptions import OutputError

    def fail(fig, path, kind, *, title=""):
        raise OutputError("cannot write the plot: No space left on device", source=str(path))

    monkeypatch.setattr(plot_writer, "save_figure", fail)


@pytest.mark.parametrize("which", ["sweep", "fit", "fit-twin"])
def test_a_failing_plot_leaves_none_of_the_outputs(capsys, tmp_path, monkeypatch, twin_log, which):
    pytest.importorskip("matplotlib")
    first = {"sweep": ("--table", "t.csv"), "fit": ("-o", "f.toml"), "fit-twin": ("-o", "f.toml")}[which]
    before = tmp_path / first[1]
    before.write_text("the previous run's\n")
    _failing_plot(monkeypatch)
    code, _, err = cli_in_process(capsys, *_commands(twin_log)[which], first[0], str(before), "--rrd",
                                  str(tmp_path / "r.rrd"), "--plot", str(tmp_path / "p.svg"), "-q")
    assert_one_line_error(code, err, "p.svg", "No space left")
    assert before.read_text() == "the previous run's\n"  # untouched
    left = sorted(p.name for p in tmp_path.iterdir())
    if which == "sweep":  # the work itself is kept, said, for a --resume that only writes
        assert left == [first[1], f"{first[1]}.results"]
        assert f"rerun with --resume {tmp_path / 't.csv.results'}" in err
    else:
        assert left == [first[1]]  # no recording, no picture, no temporary


# ---------------------------------------------------------------------------------------------------
# time as users think of it, in the sweep's (and fit's, reproduce's) recordings


def test_sweep_recording_of_a_relative_clock_has_a_duration_timeline(capsys, tmp_path):
    code, _, err = cli_in_process(capsys, *SWEEP, "--rrd", str(tmp_path / "csv.rrd"), "-q")
    assert code == 0, err
    assert log_time_types(tmp_path / "csv.rrd") == {"duration"}  # a CSV from 0 s: not dates in 1970
    code, _, err = cli_in_process(capsys, "sweep", str(JOY), "-s", "roll=/joy.axes[0]", "-f",
                                  "mcs:ratio=0.05|0.1", "--rrd", str(tmp_path / "mcap.rrd"), "-q")
    assert code == 0, err
    assert log_time_types(tmp_path / "mcap.rrd") == {"timestamp"}  # wall-clock times kept


def test_fit_and_reproduce_recordings_have_a_duration_timeline(capsys, tmp_path):
    code, _, err = cli_in_process(capsys, *FIT, "--rrd", str(tmp_path / "fit.rrd"), "-q")
    assert code == 0, err
    assert log_time_types(tmp_path / "fit.rrd") == {"duration"}
    code, _, err = cli_in_process(capsys, *REPRODUCE, "--rrd", str(tmp_path / "rd"), "-q")
    assert code == 0, err
    assert log_time_types(tmp_path / "rd" / "heli-steps.rrd") == {"duration"}  # simulated from 0 s


def test_session_file_sets_plot_and_connect(capsys, tmp_path, sdk_edge):
    """The new options have session keys: a file's ``plot`` and ``connect`` drive sweep."""
    pytest.importorskip("matplotlib")
    session = tmp_path / "s.toml"
    session.write_text('setpoint = ["setpoint"]\nfilter = ["mcs:ratio=0.05|0.1"]\nplot = "front.svg"\n'
                       'connect = "localhost:9000"\n')
    code, _, err = cli_in_process(capsys, "sweep", str(HELI), "--config", str(session), "-q")
    assert code == 0, err
    assert (tmp_path / "front.svg").read_text().count("<svg") >= 1
    assert sdk_edge["grpc"] == ["localhost:9000"]
