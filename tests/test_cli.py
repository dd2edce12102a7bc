"""The command line: bad input is one line and exit 2; the commands run end to end on the samples."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from mcap.stream_reader import StreamReader

from mcs_replay import __version__

from .conftest import SAMPLES, assert_one_line_error, cli_in_process, run_cli
from .logs import data_records, json_mcap, write_text

JOY = SAMPLES / "joystick_session.mcap"
HELI = SAMPLES / "helicopter_telemetry.csv"


cli = cli_in_process


def test_version(capsys):
    code, out, _ = cli(capsys, "--version")
    assert code == 0 and out.strip() == f"mcs-replay {__version__}"


def test_help_does_not_import_heavy_modules():
    heavy = "('numpy', 'numba', 'mcap', 'rerun', 'pandas', 'scipy')"
    code = f"import sys; import mcs_replay.cli; print(sorted(m for m in {heavy} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_filter_on_a_small_csv_imports_no_numba_pandas_scipy_or_rerun(tmp_path):
    # start-up: a small CSV job runs the plain kernels, the plain CSV reader and writer, numpy's FFT
    heavy = ("numba", "pandas", "scipy", "rerun", "pyarrow", "mcap", "llvmlite")
    args = ["filter", str(HELI), "-s", "setpoint", "-m", "angle", "-f", "mcs", "-f", "fd", "-f", "cf2",
            "-f", "levant", "-q", "-o", str(tmp_path / "out.csv")]
    code = ("import sys\nfrom mcs_replay.cli import main\ntry:\n    main(sys.argv[1:])\n"
            "except SystemExit as e:\n    assert e.code in (0, None), e.code\n"
            f"print(sorted(m for m in {heavy!r} if m in sys.modules), file=sys.stderr)")
    proc = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.strip().splitlines()[-1] == "[]"
    assert "setpoint" in proc.stdout and (tmp_path / "out.csv").stat().st_size > 0


@pytest.fixture
def heli_csv(tmp_path) -> Path:
    p = tmp_path / "h.csv"
    t = np.arange(400) * 0.005
    sp = np.where(t < 1.0, 0.2, 0.6)
    p.write_text("t,setpoint,angle\n" + "".join(f"{a:.3f},{b},{0.0}\n" for a, b in zip(t, sp, strict=True)))
    return p


@pytest.mark.parametrize(("make", "args", "fragments"), [
    (lambda d: d / "missing.csv", ["-s", "a", "-f", "mcs"], ["missing.csv", "no such file"]),
    (lambda d: write_text(d / "bad.csv", "t,a\n0,1\n0.1,2\n"),
     ["-s", "b", "-f", "mcs"], ["bad.csv", "no column 'b'"]),
    (lambda d: write_text(d / "bad.csv", "t,a\n0,1\n0.1,x\n"),
     ["-s", "a", "-f", "mcs"], ["bad.csv", "row 3", "'x'"]),
    (lambda d: write_text(d / "bad.csv", "t,a\n0,1\n0.1,nan\n"),
     ["-s", "a", "-f", "mcs"], ["bad.csv", "row 3"]),
    (lambda d: write_text(d / "bad.csv", "t,a\n0,1\n0.2,2\n0.1,3\n"),
     ["-s", "a", "-f", "mcs"], ["row 4", "backwards"]),
    (lambda d: write_text(d / "bad.csv", "t,a\n"), ["-s", "a", "-f", "mcs"], ["bad.csv", "no rows"]),
    (lambda d: write_text(d / "bad.csv", "t,a\n0,1\n0.1,2\n"), ["-s", "a", "-f", "mcs:ratio=x"],
     ["mcs:ratio=x", "not a number"]),
    (lambda d: write_text(d / "bad.csv", "t,a\n0,1\n0.1,2\n"),
     ["-s", "a", "-f", "mcs:rate=1"], ["no parameter 'rate'"]),
    (lambda d: write_text(d / "bad.csv", "t,a\n0,1\n0.1,2\n"),
     ["-s", "a", "-f", "nope"], ["unknown filter 'nope'"]),
    (lambda d: write_text(d / "bad.csv", "t,a\n0,1\n0.1,2\n"),
     ["-s", "a", "-f", "mcs:ratio=1.5"], ["magnitude"]),
    (lambda d: write_text(d / "bad.csv", "t,a\n0,1\n0.1,2\n"), ["-s", "a*zz", "-f", "mcs"], ["scale"]),
    (lambda d: json_mcap(d / "m.mcap", [(1, {"a": 1}), (2, {"a": 2})]), ["-s", "/nope.a", "-f", "mcs"],
     ["m.mcap", "/nope"]),
    (lambda d: json_mcap(d / "m.mcap", [(1, {"a": 1}), (2, {"a": 2})]), ["-s", "/s.b", "-f", "mcs"],
     ["m.mcap", "b"]),
    (lambda d: json_mcap(d / "m.mcap", [(1, {"a": 1}), (2, {"a": "x"})]), ["-s", "/s.a", "-f", "mcs"],
     ["m.mcap", "/s"]),
    (lambda d: json_mcap(d / "m.mcap", []), ["-s", "/s.a", "-f", "mcs"], ["m.mcap"]),
    (lambda d: (d / "t.mcap").write_bytes(JOY.read_bytes()[: JOY.stat().st_size // 2]) and d / "t.mcap",
     ["-s", "/joy.axes[0]", "-f", "mcs"], ["t.mcap"]),
    (lambda d: (d / "c.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 100) and d / "c.mcap",
     ["-s", "/joy.axes[0]", "-f", "mcs"], ["c.mcap"]),
    (lambda d: (d / "n.mcap").write_bytes(b"not an mcap") and d / "n.mcap",
     ["-s", "/joy.axes[0]", "-f", "mcs"], ["n.mcap", "magic"]),
])
def test_bad_input_is_one_line_exit_2_no_output(capsys, tmp_path, make, args, fragments):
    log = make(tmp_path)
    out = tmp_path / "out.mcap"
    code, _, err = cli(capsys, "filter", str(log), *args, "-o", str(out), "--rrd", str(tmp_path / "o.rrd"))
    assert_one_line_error(code, err, *fragments)
    assert not out.exists() and not (tmp_path / "o.rrd").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_never_writes_into_the_input(capsys, heli_csv):
    before = heli_csv.read_bytes()
    code, _, err = cli(capsys, "filter", str(heli_csv), "-s", "setpoint", "-f", "mcs", "-o", str(heli_csv))
    assert_one_line_error(code, err, "refusing to overwrite an input")
    assert heli_csv.read_bytes() == before


def test_debug_shows_the_traceback(capsys, tmp_path):
    code, _, err = cli(capsys, "--debug", "filter", str(tmp_path / "x.csv"), "-s", "a", "-f", "mcs", "-o",
                       str(tmp_path / "o.csv"))
    assert code == 2 and "Traceback" in err


def test_usage_errors_exit_2(capsys, heli_csv):
    code, _, _ = cli(capsys, "filter", str(heli_csv), "-f", "mcs", "-o", "x.csv")  # no -s
    assert code == 2
    code, _, err = cli(capsys, "filter", str(heli_csv), "-s", "setpoint", "-f", "mcs")  # no output
    assert_one_line_error(code, err, "nothing to write")


def test_filter_csv_to_csv_and_mcap(capsys, heli_csv, tmp_path):
    code, out, err = cli(capsys, "filter", str(heli_csv), "-s", "setpoint", "-m", "angle", "-f", "mcs:h=0.05",
                         "-f", "fd", "-f", "bd", "-o", str(tmp_path / "o.csv"))
    assert code == 0, err
    assert "rate: 200 Hz" in err and "median" in err
    assert "mcs" in out and "lag" in out
    frame = pd.read_csv(tmp_path / "o.csv")
    assert {"setpoint/mcs/q", "setpoint/fd/qd", "setpoint/bd/qdd", "setpoint/measured"} <= set(
        frame.columns)
    assert frame["setpoint/mcs/q"].iloc[0] == 0.0  # starts from the measured angle
    code, _, err = cli(capsys, "filter", str(heli_csv), "-s", "setpoint", "-f", "mcs", "-o",
                       str(tmp_path / "o.mcap"), "-q")
    assert code == 0 and err == ""
    with (tmp_path / "o.mcap").open("rb") as f:
        topics = {r.topic for r in StreamReader(f).records if type(r).__name__ == "Channel"}
    assert topics == {"/mcs_replay/setpoint/mcs"}


def test_filter_sample_mcap_end_to_end(tmp_path):
    out, rrd = tmp_path / "joy.mcap", tmp_path / "joy.rrd"
    proc = run_cli("filter", str(JOY), "-s", "roll=/joy.axes[0]*0.5", "-m", "roll=/attitude.roll",
                   "-s", "pitch=/joy.axes[1]*0.5", "-m", "pitch=/attitude.pitch",
                   "-f", "mcs:ratio=0.06", "-f", "fd", "-f", "bd", "-o", str(out), "--rrd", str(rrd),
                   check=True)
    assert "rate: 50 Hz" in proc.stderr
    a, b = data_records(JOY), data_records(out)
    key = lambda m: (m.channel_id, m.sequence, m.log_time, m.publish_time, m.data)  # noqa: E731
    out_msgs = {key(m) for m in b["Message"]}
    assert all(key(m) in out_msgs for m in a["Message"])
    for kind in ("Schema", "Channel", "Attachment", "Metadata"):
        assert all(r in b[kind] for r in a[kind]), kind
    new = [c for c in b["Channel"] if c.topic.startswith("/mcs_replay/")]
    assert sorted(c.topic for c in new) == sorted(f"/mcs_replay/{s}/{f}" for s in ("roll", "pitch")
                                                 for f in ("mcs", "fd", "bd"))
    meta = [m for m in b["Metadata"] if m.name == "mcs_replay"]
    assert len(meta) == 1 and "filter" in meta[0].metadata["command_line"]
    verify = subprocess.run([str(Path(sys.executable).with_name("rerun")), "rrd", "verify", str(rrd)],
                            capture_output=True, text=True)
    assert verify.returncode == 0, verify.stderr


def test_info_on_samples(capsys):
    code, out, _ = cli(capsys, "info", str(JOY), "--json")
    data = json.loads(out)
    topics = {c["topic"]: c for c in data["channels"]}
    assert "/joy.axes[0]" in topics["/joy"]["fields"] and "/attitude.roll" in topics["/attitude"]["fields"]
    code, out, _ = cli(capsys, "info", str(HELI), "--json")
    data = json.loads(out)
    assert code == 0 and data["rows"] > 2000 and data["rate_hz"] == pytest.approx(200.0)
    code, out, _ = cli(capsys, "info", str(JOY))
    assert code == 0 and "/joy.axes[0]" in out


def test_demo_writes_and_summarizes(tmp_path):
    proc = run_cli("demo", str(tmp_path / "demo"), check=True)
    for name in ("helicopter.mcap", "helicopter.rrd", "joystick.mcap", "joystick.rrd"):
        assert (tmp_path / "demo" / name).stat().st_size > 0
    assert "overshoot" in proc.stdout and "rerun " in proc.stdout
    assert "mcs" in proc.stdout and "fd" in proc.stdout and "bd" in proc.stdout
    rerun = str(Path(sys.executable).with_name("rerun"))
    for name in ("helicopter.rrd", "joystick.rrd"):
        verify = subprocess.run([rerun, "rrd", "verify", str(tmp_path / "demo" / name)], capture_output=True,
                                text=True)
        assert verify.returncode == 0, verify.stderr
    joy = data_records(tmp_path / "demo" / "joystick.mcap")
    src = data_records(JOY)
    assert len(joy["Message"]) == len(src["Message"]) + 6 * len(
        [m for m in joy["Message"] if m.channel_id == max(c.id for c in joy["Channel"])])
    heli = data_records(tmp_path / "demo" / "helicopter.mcap")  # CSV input: only the new channels
    assert sorted(c.topic for c in heli["Channel"]) == [f"/mcs_replay/angle/{f}" for f in ("bd", "fd", "mcs")]
