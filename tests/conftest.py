"""Shared paths and helpers for the tests: where the data is, and how to run the CLI and check what it says.

The logs the tests build, and readers of the MCAP files the commands write, are in ``tests/logs.py``.
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType

import pytest
from hypothesis import settings

# Property tests draw the same examples on every run (a seed derived from each test), so a run of CI
# cannot fail by the luck of the draw; a failure found here or by the fuzzers becomes a regression test.
# MCS_REPLAY_HYPOTHESIS=explore draws new examples (for a developer hunting bugs).
settings.register_profile("deterministic", derandomize=True, database=None)
settings.register_profile("explore")
settings.load_profile("explore" if os.environ.get("MCS_REPLAY_HYPOTHESIS") == "explore" else "deterministic")

REPO = Path(__file__).resolve().parents[1]
SAMPLES = REPO / "samples"
SHARED = Path(os.environ.get("MCS_REPLAY_SHARED", REPO.parent / "shared"))
CONFORMANCE = REPO / "tests" / "data" / "mcap-conformance"  # a copy of ../shared's (see its README)
REAL = SHARED / "data" / "real"
ACSL_CSV = REPO / "tests" / "data" / "acsl_x8_pid" / "log_20240613_121802_rows1296-1596.csv"
"""A real 3 s motion-capture PID flight excerpt (BSD-3, see its README), around a yaw wrap at ±π."""
RERUN = Path(sys.executable).parent / "rerun"
"""The Rerun viewer's binary, installed beside this Python by rerun-sdk."""


def run_cli(*args: str, cwd: Path | None = None, check: bool = False) -> subprocess.CompletedProcess:
    """Run ``mcs-replay ARGS`` in a subprocess (the installed console script's module)."""
    proc = subprocess.run([sys.executable, "-m", "mcs_replay", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=300)
    if check and proc.returncode != 0:
        raise AssertionError(f"exit {proc.returncode}\nstdout:\n{proc.stdout}\nstderr:\n{proc.stderr}")
    return proc


def cli_in_process(capsys: pytest.CaptureFixture, *args: str) -> tuple[int, str, str]:
    """Run the CLI's ``main(ARGS)`` in this process; return (exit status, stdout, stderr)."""
    from mcs_replay.cli.app import main

    try:
        main(list(args))
        code = 0
    except SystemExit as e:
        code = int(e.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(code: int, err: str, *fragments: str) -> str:
    """A package error as the CLI reports it: exit status 2, no traceback, and one ``mcs-replay: error:``
    line on stderr holding every fragment; returns that line."""
    lines = [ln for ln in err.splitlines() if ln.startswith("mcs-replay: error:")]
    assert code == 2, err
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for f in fragments:
        assert f in lines[0], lines[0]
    return lines[0]


def assert_proc_one_line_error(proc: subprocess.CompletedProcess, *fragments: str) -> str:
    """:func:`assert_one_line_error` on a finished :func:`run_cli`."""
    return assert_one_line_error(proc.returncode, proc.stderr, *fragments)


def verify_rrd(path: Path) -> None:
    """``rerun rrd verify``: the recording at ``path`` is one the viewer reads."""
    proc = subprocess.run([str(RERUN), "rrd", "verify", str(path)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


def verify_rrd_stream(data: bytes) -> None:
    """``rerun rrd verify`` reading ``data`` from stdin, as ``| rerun -`` reads it (one recording or several
    one after the other)."""
    proc = subprocess.run([str(RERUN), "rrd", "verify"], input=data, capture_output=True)
    assert proc.returncode == 0, proc.stderr.decode()


def log_time_types(path: Path) -> set[str]:
    """The kinds of the ``log_time`` timeline in a recording: ``duration``, ``timestamp`` (or another)."""
    import pyarrow as pa
    from rerun.chunk import RrdReader

    kinds = set()
    for chunk in RrdReader(path).stream():
        rb = chunk.to_record_batch()
        if "log_time" in rb.schema.names:
            t = rb.schema.field("log_time").type
            kinds.add("duration" if pa.types.is_duration(t) else "timestamp" if pa.types.is_timestamp(t) else
                      str(t))
    return kinds


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def rerun_receiver(tmp_path: Path) -> Iterator[tuple[str, Path]]:
    """Rerun's own headless receiver (``rerun --port P --save FILE``): yields its address for ``--connect``
    and the file it saves what it receives to (complete once the block has ended)."""
    import signal
    import time

    if not RERUN.exists():
        pytest.skip("the rerun binary is not installed beside this Python")
    port, saved = _free_port(), tmp_path / "received.rrd"
    log = tmp_path / "receiver.log"
    with log.open("w") as f:
        receiver = subprocess.Popen([str(RERUN), "--port", str(port), "--save", str(saved)], stdout=f,
                                    stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 120  # waits for a condition (the receiver listening), not a guess
        while "Listening for gRPC connections" not in log.read_text():
            assert receiver.poll() is None and time.monotonic() < deadline, log.read_text()
            time.sleep(0.05)
        yield f"rerun+http://127.0.0.1:{port}/proxy", saved
    finally:
        receiver.send_signal(signal.SIGINT)
        receiver.wait(timeout=60)


def received_entities(saved: Path) -> set[str]:
    """The entity paths in what :func:`rerun_receiver` saved."""
    import warnings

    from rerun.chunk import RrdReader

    with warnings.catch_warnings():  # the receiver, stopped with Ctrl-C, may write no footer
        warnings.simplefilter("ignore")
        return {c.entity_path for c in RrdReader(saved).stream()}


@pytest.fixture
def sdk_edge(monkeypatch: pytest.MonkeyPatch) -> dict[str, list]:
    """The Rerun SDK's network edge, recorded instead of used: spawn, the sinks."""
    import rerun as rr

    calls: dict[str, list] = {"spawn": [], "sinks": [], "grpc": []}
    monkeypatch.setattr(rr.RecordingStream, "spawn", lambda self, **kw: calls["spawn"].append(kw))
    monkeypatch.setattr(rr.RecordingStream, "set_sinks",
                        lambda self, *sinks, default_blueprint=None: calls["sinks"].append(
                            (sinks, default_blueprint)))

    class Grpc:
        def __init__(self, url=None):
            calls["grpc"].append(url)

    monkeypatch.setattr(rr, "GrpcSink", Grpc)
    return calls


@pytest.fixture
def no_reading(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """The readers, replaced by one that records the call and fails: the preflight must stop first."""
    import mcs_replay.io.readers as readers

    calls: list[str] = []

    def refuse(path, *_a, **_k):
        calls.append(str(path))
        raise AssertionError(f"the log {path} was read before the preflight refused the job")

    monkeypatch.setattr(readers, "read_signals", refuse)
    return calls


def load_sample_generator() -> ModuleType:
    """Import ``samples/generate_samples.py`` (the seeded script that makes the synthetic samples)."""
    mod = sys.modules.get("generate_samples")
    if mod is None:
        spec = importlib.util.spec_from_file_location("generate_samples", SAMPLES / "generate_samples.py")
        mod = importlib.util.module_from_spec(spec)
        sys.modules["generate_samples"] = mod
        spec.loader.exec_module(mod)
    return mod


@pytest.fixture
def samples() -> Path:
    return SAMPLES


def requires_shared() -> pytest.MarkDecorator:
    return pytest.mark.skipif(not REAL.is_dir(), reason="../shared/data/real not present")
