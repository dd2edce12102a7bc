"""Nothing lost, never a partial file: killed, out of disk space, or run ten times at once.

``mcs-replay filter ... -o OUT`` writes ``.OUT.XXXXXXXX.tmp`` beside ``OUT`` (io/atomic.py) and renames
it onto ``OUT`` only when every output of the command is complete. These tests stop real processes at
named stages -- the process signals itself there (``MCS_REPLAY_SIGNAL_AT``, mcs_replay/_hooks.py), so
that no test races a sleep against the machine's load -- and check the exit status, the last line and
what is left on disk.
"""

from __future__ import annotations

import hashlib
import json
import os
import resource
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader

from .conftest import SAMPLES
from .logs import mcap_writer

STAGES = ("import", "read", "work", "write", "commit", "done")
"""The stages of mcs_replay._hooks, in the order a command reaches them."""
STOPS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def _write_json_log(path: Path, n: int, *, pad: int = 200) -> Path:
    with mcap_writer(path, library="test-kill", chunk_size=1 << 20) as w:
        c = w.register_channel("/s", "json", 0)
        c_pad = w.register_channel("/pad", "json", 0)
        padding = b'{"p": "' + b"x" * pad + b'"}'
        for i in range(n):
            t = 1_000_000_000 + i * 1_000_000
            w.add_message(c, t, b'{"v": %.6f}' % ((i % 1000) * 0.001), t, i)
            w.add_message(c_pad, t, padding, t, i)
    return path


@pytest.fixture(scope="module")
def an_input(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _write_json_log(tmp_path_factory.mktemp("in") / "in.mcap", 5_000)


@pytest.fixture
def previous(tmp_path: Path) -> bytes:
    """A complete earlier output at the destination: it must survive untouched."""
    path = _write_json_log(tmp_path / "prev.mcap", 50)
    data = path.read_bytes()
    path.unlink()
    return data


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _temps(d: Path, name: str) -> list[Path]:
    return sorted(d.glob(f".{name}.*.tmp"))


def _filter_cmd(inp: Path, out: str, *more: str) -> list[str]:
    return [sys.executable, "-m", "mcs_replay", "filter", str(inp), "-s", "/s.v", "-f", "bd", "-f", "fd",
            "-o", out, *more]


def _stop_at(stage: str, sig: int, cmd: list[str], cwd: Path) -> subprocess.CompletedProcess:
    """Run ``cmd``; it sends itself ``sig`` when it reaches ``stage``."""
    env = {**os.environ, "MCS_REPLAY_SIGNAL_AT": f"{stage}={signal.Signals(sig).name}"}
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("sig, with_previous", [
    (signal.SIGINT, True), (signal.SIGTERM, True), (signal.SIGKILL, True), (signal.SIGTERM, False),
], ids=["SIGINT", "SIGTERM", "SIGKILL", "SIGTERM-no-previous"])
def test_killed_while_writing(an_input: Path, tmp_path: Path, previous: bytes, sig: signal.Signals,
                              with_previous: bool) -> None:
    """Signalled with the output written into its temporary file, not yet renamed."""
    in_sha = _sha(an_input)
    dest = tmp_path / "big.mcap"
    if with_previous:
        dest.write_bytes(previous)
    proc = _stop_at("write", sig, _filter_cmd(an_input, dest.name), tmp_path)
    err = proc.stderr
    # the destination: the previous complete file, byte for byte, or nothing
    if with_previous:
        assert dest.read_bytes() == previous
    else:
        assert not dest.exists()
    assert _sha(an_input) == in_sha  # the input is never touched
    left = _temps(tmp_path, dest.name)
    if sig == signal.SIGKILL:
        assert proc.returncode == -signal.SIGKILL
        assert len(left) == 1  # the one stale temporary file the README warns about, nothing else
        assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["big.mcap", *(p.name for p in left)])
    else:
        assert proc.returncode == 128 + sig, err  # stopped by the signal, not finished first
        assert left == []
        last = err.strip().splitlines()[-1]
        assert last == f"mcs-replay: interrupted by {sig.name}; unfinished outputs were not written"
        assert "Traceback" not in err


def _check_stopped(proc: subprocess.CompletedProcess, stage: str, sig: int, d: Path,
                   previous: bytes) -> None:
    """128 + n and the one line, whatever the stage; the outputs all there (``done``) or none."""
    name = signal.Signals(sig).name
    assert proc.returncode == 128 + sig, proc.stderr
    assert "Traceback" not in proc.stderr
    last = proc.stderr.strip().splitlines()[-1]
    assert not [p for p in d.iterdir() if p.name.endswith((".tmp", ".bak"))]
    if stage == "done":  # after the renames: the outputs stand, and the line says so
        assert last == f"mcs-replay: interrupted by {name} after every output was written"
        assert (d / "out.mcap").read_bytes() != previous and (d / "out.rrd").is_file()
    else:
        assert last == f"mcs-replay: interrupted by {name}; unfinished outputs were not written"
        assert (d / "out.mcap").read_bytes() == previous and not (d / "out.rrd").exists()


@pytest.mark.parametrize("sig", STOPS, ids=[s.name for s in STOPS])
@pytest.mark.parametrize("stage", STAGES)
def test_stopped_at_every_stage(an_input: Path, tmp_path: Path, previous: bytes, stage: str,
                                sig: int) -> None:
    """The same status and line at every moment: during the imports, the reading, the work, the writing,
    between the two final renames (which are undone) and after them."""
    (tmp_path / "out.mcap").write_bytes(previous)
    proc = _stop_at(stage, sig, _filter_cmd(an_input, "out.mcap", "--rrd", "out.rrd"), tmp_path)
    _check_stopped(proc, stage, sig, tmp_path, previous)


@pytest.mark.slow
def test_stopped_twenty_times_in_a_row(an_input: Path, tmp_path: Path, previous: bytes) -> None:
    """Twenty stops in a row, through every stage and signal: the same answer each time."""
    for k in range(20):
        stage, sig = STAGES[k % len(STAGES)], STOPS[k % len(STOPS)]
        d = tmp_path / f"run{k}"
        d.mkdir()
        (d / "out.mcap").write_bytes(previous)
        proc = _stop_at(stage, sig, _filter_cmd(an_input, "out.mcap", "--rrd", "out.rrd"), d)
        _check_stopped(proc, stage, sig, d, previous)


def test_replay_stopped_while_writing(tmp_path: Path) -> None:
    """replay's three outputs: a signal between the writers leaves none of them."""
    cmd = [sys.executable, "-m", "mcs_replay", "replay", str(SAMPLES / "helicopter_telemetry.csv"), "-s",
           "setpoint", "-m", "angle", "--plant", "helicopter", "--table", "t.csv", "--rrd", "r.rrd",
           "-o", "o.mcap"]
    proc = _stop_at("write", signal.SIGTERM, cmd, tmp_path)
    assert proc.returncode == 128 + signal.SIGTERM, proc.stderr
    assert list(tmp_path.iterdir()) == []


def _no_big_files(limit: int) -> None:
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # write() then fails with EFBIG instead of a kill
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))


@pytest.mark.parametrize("with_previous", [True, False], ids=["previous", "no-previous"])
def test_full_disk_is_one_line_and_no_file(tmp_path: Path, previous: bytes, with_previous: bool) -> None:
    inp = SAMPLES / "joystick_session.mcap"
    in_sha = _sha(inp)
    dest = tmp_path / "joy.mcap"
    if with_previous:
        dest.write_bytes(previous)
    limit = 100_000  # the augmented copy of the sample is several times this
    cmd = [sys.executable, "-m", "mcs_replay", "filter", str(inp), "-s", "roll=/joy.axes[0]", "-f", "mcs",
           "-o", dest.name]
    proc = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=300,
                          preexec_fn=lambda: _no_big_files(limit))
    assert proc.returncode == 2, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("mcs-replay: error:")]
    assert lines == [f"mcs-replay: error: {dest.name}: cannot write: File too large"], proc.stderr
    assert "Traceback" not in proc.stderr
    if with_previous:
        assert dest.read_bytes() == previous
    else:
        assert not dest.exists()
    assert _temps(tmp_path, dest.name) == []
    assert _sha(inp) == in_sha
    # the same command without the limit writes the file (the limit was the only problem)
    ok = subprocess.run(proc.args, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert ok.returncode == 0, ok.stderr
    assert dest.stat().st_size > limit


def test_ten_at_once(tmp_path: Path) -> None:
    """Ten instances on one input, each writing its own output: all succeed, all outputs identical."""
    inp = tmp_path / "in.mcap"
    shutil.copyfile(SAMPLES / "joystick_session.mcap", inp)
    in_sha = _sha(inp)
    dirs = [tmp_path / f"run{i}" for i in range(10)]
    procs = []
    for d in dirs:  # the same command line in ten folders: the outputs' recorded command lines agree
        d.mkdir()
        procs.append(subprocess.Popen([sys.executable, "-m", "mcs_replay", "filter", str(inp), "-s",
                                       "roll=/joy.axes[0]*0.5", "-m", "roll=/attitude.roll", "-f", "mcs",
                                       "-f", "fd", "-o", "out.mcap"], cwd=d, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.PIPE, text=True))
    for p in procs:
        _out, err = p.communicate(timeout=600)
        assert p.returncode == 0, err
    outs = [d / "out.mcap" for d in dirs]
    digests = {_sha(o) for o in outs}
    assert len(digests) == 1
    for d in dirs:
        assert [p.name for p in d.iterdir()] == ["out.mcap"]
    assert _sha(inp) == in_sha
    with outs[0].open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        topics = {c.topic for c in summary.channels.values()}
        assert {"/mcs_replay/roll/mcs", "/mcs_replay/roll/fd"} <= topics
        meta = next(m for m in reader.iter_metadata() if m.name == "mcs_replay")
        assert json.loads(meta.metadata["command_line"])[-2:] == ["-o", "out.mcap"]
