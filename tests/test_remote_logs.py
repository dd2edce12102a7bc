"""Workers read their own logs (issue 14): a log given as an http:// URL is read where it lies, and on a
cluster the client sends paths, not signals.

A local HTTP server (the standard library's, in a thread) serves real PX4 logs.
"""

from __future__ import annotations

import csv
import functools
import http.server
import io
import os
import shutil
import threading
from pathlib import Path

import pytest

import mcs_replay.io.readers as readers
from mcs_replay.io.remote import as_location, content_key, is_url, log_key

from .conftest import SAMPLES, assert_one_line_error
from .conftest import cli_in_process as cli

ULOGS = [SAMPLES / "px4_quad_hops.ulg", SAMPLES / "px4_takeoff_sitl.ulg"]
SWEEP = ["-s", "roll=vehicle_rates_setpoint.roll", "-f", "mcs:ratio=0.01:0.5:4", "-f", "fd:tau=0.002|0.01",
         "--end", "20", "-q"]


class _Quiet(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args: object) -> None:
        pass


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    """(the served folder, its base URL): the logs under their own names."""
    root = tmp_path_factory.mktemp("www")
    for p in ULOGS:
        shutil.copy(p, root / p.name)
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(_Quiet, directory=str(root)))
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield root, f"http://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()


def _rows(path: Path) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(path.read_text())))


def _same_but_log(a: Path, b: Path, rename: dict[str, str]) -> None:
    ra, rb = _rows(a), _rows(b)
    assert len(ra) == len(rb) > 0
    for x, y in zip(ra, rb, strict=True):
        assert rename[x.pop("log")] == y.pop("log")
        assert x == y


def test_a_url_argument_stays_a_url():
    assert as_location(Path("http://h:80/a/b.ulg")) == "http://h:80/a/b.ulg"  # typer hands a Path
    assert as_location("s3://bucket/x.mcap") == "s3://bucket/x.mcap"
    assert as_location(Path("logs/a.ulg")) == Path("logs/a.ulg")
    assert is_url("https://h/x") and not is_url(Path("https:/h/x")) and not is_url("C:/x")


def test_the_content_key_is_the_same_over_http_and_on_disk(served):
    _, base = served
    assert content_key(f"{base}/{ULOGS[0].name}") == content_key(ULOGS[0])


def test_a_url_is_keyed_by_what_its_server_says_of_its_version(served):
    # the client does not download a remote fleet to key it: the server's Last-Modified and size do
    root, base = served
    url = f"{base}/{ULOGS[0].name}"
    first = log_key(url)
    assert first == log_key(url) != content_key(ULOGS[0])
    served_file = root / ULOGS[0].name
    st = served_file.stat()
    os.utime(served_file, ns=(st.st_atime_ns, st.st_mtime_ns + 5_000_000_000))  # a new version
    try:
        assert log_key(url) != first
    finally:
        os.utime(served_file, ns=(st.st_atime_ns, st.st_mtime_ns))


@pytest.mark.parametrize("where", [["--jobs", "1"], ["--jobs", "2"]])
def test_a_sweep_of_http_logs_gives_the_table_of_the_files(capsys, tmp_path, served, where):
    _, base = served
    urls = [f"{base}/{p.name}" for p in ULOGS]
    local = [str(p) for p in ULOGS]
    code, _, err = cli(capsys, "sweep", *local, *SWEEP, *where, "--table", str(tmp_path / "local.csv"))
    assert code == 0, err
    code, _, err = cli(capsys, "sweep", *urls, *SWEEP, *where, "--table", str(tmp_path / "url.csv"))
    assert code == 0, err
    _same_but_log(tmp_path / "local.csv", tmp_path / "url.csv", dict(zip(local, urls, strict=True)))


def test_a_missing_url_is_one_line_naming_it(capsys, served):
    _, base = served
    url = f"{base}/no_such_log.ulg"
    code, _, err = cli(capsys, "sweep", url, *SWEEP, "--jobs", "1")
    assert_one_line_error(code, err, url, "HTTP 404")


def test_on_a_cluster_the_workers_read_the_logs_not_the_client(capsys, tmp_path, served, monkeypatch):
    pytest.importorskip("distributed")
    _, base = served
    urls = [f"{base}/{ULOGS[0].name}"]
    logs = [str(ULOGS[1])]
    code, _, err = cli(capsys, "sweep", *urls, *logs, *SWEEP, "--jobs", "1",
                       "--table", str(tmp_path / "calm.csv"))
    assert code == 0, err

    def refuse(*args, **kwargs):
        raise AssertionError("the client read a log")

    monkeypatch.setattr(readers, "read_signals", refuse)  # in this process only: the workers are others
    code, _, err = cli(capsys, "sweep", *urls, *logs, *SWEEP, "--cluster", "local:2",
                       "--table", str(tmp_path / "cluster.csv"))
    assert code == 0, err
    assert (tmp_path / "cluster.csv").read_bytes() == (tmp_path / "calm.csv").read_bytes()


def test_a_worker_reads_a_log_split_into_pieces_once(monkeypatch):
    # the sampled-log cache: a worker that gets several pieces of one log reads it once
    import mcs_replay.jobs.sweep as sweep_mod
    from mcs_replay.jobs.sweep import SweepJob, _Task, sweep_log
    from mcs_replay.jobs.sweep_grid import expand_grids, parse_grid_spec
    from mcs_replay.signals import parse_signal_spec

    reads: list[str] = []
    real = readers.read_signals

    def counting(path, specs, options=readers.DEFAULT_READ):
        reads.append(str(path))
        return real(path, specs, options)

    monkeypatch.setattr(readers, "read_signals", counting)
    settings = tuple(expand_grids([parse_grid_spec("mcs:ratio=0.01:0.5:4")]))
    job = SweepJob(logs=[], setpoints=[parse_signal_spec("roll=vehicle_rates_setpoint.roll")], grids=[])
    tasks = [_Task(0, ULOGS[0], job, settings[a:a + 2], {}, None, True, "k", "job") for a in (0, 2)]
    try:
        whole = sweep_log(_Task(0, ULOGS[0], job, settings, {}, None, True, None, ""))
        reads.clear()
        halves = [sweep_log(t) for t in tasks]
    finally:
        sweep_mod._sampled_logs.clear()
    assert len(reads) == 1
    assert halves[0][0] + halves[1][0] == whole[0]
    assert halves[0][1] == halves[1][1] == whole[1]
