"""``--cluster``: sweep and tune on a Dask cluster give what a local run gives; a bad address fails fast."""

from __future__ import annotations

import http.server
import shutil
import socket
import sys
import threading
import time
from dataclasses import replace

import pytest

import mcs_replay.cli.sweep_cmds
import mcs_replay.cli.tune_cmds  # registers the commands
import mcs_replay.jobs.executor
from mcs_replay.exceptions import SpecError
from mcs_replay.jobs.executor import (
    CONNECT_TIMEOUT_S,
    WORKER_MALLOC_ENV,
    InlineExecutor,
    ProcessExecutor,
    _client_within,
    connect_cluster,
)
from mcs_replay.jobs.sweep import SweepJob, run_sweep_job
from mcs_replay.jobs.tune import TuneJob, parse_bounds, run_tune_job
from mcs_replay.signals import parse_signal_spec
from mcs_replay.ticks import Window

from .conftest import SAMPLES, assert_one_line_error
from .conftest import cli_in_process as cli

distributed = pytest.importorskip("distributed")

HELI = SAMPLES / "helicopter_telemetry.csv"
JOY = SAMPLES / "joystick_session.mcap"


@pytest.fixture(scope="module")
def cluster():
    """Two worker processes on TCP: the work and the signals really travel (pickled, over sockets)."""
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, protocol="tcp",
                                  dashboard_address=None) as lc:
        yield lc.scheduler_address


def _square(x: float) -> float:
    return x * x


def test_local_executors_return_in_order_and_tell_each_result():
    for ex in (InlineExecutor(), ProcessExecutor(2)):
        done: list[int] = []
        with ex:
            assert ex.map(_square, [(float(i),) for i in range(6)], done.append) == [i * i for i in range(6)]
        assert sorted(done) == list(range(6))


def test_closed_loop_sweep_on_the_cluster_equals_the_local_run(capsys, tmp_path, cluster):
    logs = []
    for i in range(2):
        logs.append(tmp_path / f"heli{i}.csv")
        shutil.copy(HELI, logs[-1])
    args = ["sweep", *map(str, logs), "-s", "setpoint", "-m", "angle", "--plant", "helicopter",
            "-f", "mcs:ratio=0.01:0.5:20,kp=40|45", "-f", "fd:tau=0.002|0.01", "--end", "6", "-q"]
    code, out_local, err = cli(capsys, *args, "--jobs", "2", "--table", str(tmp_path / "local.csv"))
    assert code == 0, err
    code, out_cluster, err = cli(capsys, *args, "--cluster", cluster,
                                 "--table", str(tmp_path / "cluster.csv"))
    assert code == 0, err
    assert (tmp_path / "cluster.csv").read_bytes() == (tmp_path / "local.csv").read_bytes()
    assert out_cluster == out_local


def test_open_loop_sweep_on_the_cluster_equals_the_local_run_and_moves_the_bar(cluster):
    class Bar:
        def __init__(self) -> None:
            self.total, self.done, self.lines = 0, 0, []

        def stage(self, msg: str) -> None:
            self.lines.append(msg)

        def info(self, msg: str) -> None:
            self.lines.append(msg)

        def start(self, total: int) -> None:
            self.total = total

        def advance(self, n: int) -> None:
            self.done += n

    job = SweepJob(logs=[JOY, HELI], setpoints=[parse_signal_spec("x=/joy.axes[0]*0.5")],
                   grids=["mcs:ratio=0.02:0.4:40:log", "cf2:wn=10|20,zeta=0.7|1", "levant", "sg:window=9"])
    heli = replace(job, logs=[HELI, HELI], setpoints=[parse_signal_spec("x=setpoint")])
    for j in (replace(job, logs=[JOY, JOY]), heli):
        local = run_sweep_job(j)
        bar = Bar()
        remote = run_sweep_job(replace(j, cluster=cluster), bar)
        assert _same_rows(remote.rows, local.rows)
        assert _same_rows(remote.best, local.best)
        assert bar.total == bar.done == 2 * (46 + 1)  # and the baseline setting
        assert any("Dask cluster" in line for line in bar.lines)


def _same_rows(a: list[dict], b: list[dict]) -> bool:
    def same(x: object, y: object) -> bool:
        return x == y or (isinstance(x, float) and isinstance(y, float) and x != x and y != y)

    return len(a) == len(b) and all(r.keys() == s.keys() and all(same(r[k], s[k]) for k in r)
                                    for r, s in zip(a, b, strict=True))


def test_tune_on_the_cluster_finds_what_the_local_run_finds(cluster):
    job = TuneJob(logs=[JOY], setpoints=[parse_signal_spec("roll=/joy.axes[0]*0.5"),
                                         parse_signal_spec("pitch=/joy.axes[1]*0.5")],
                  plant="quadrotor", setpoint_mode="attitude", run="mcs",
                  params=["kp_att", "kd_att", "ratio"],
                  bounds=parse_bounds("kp_att=20:120"), budget=12, particles=6, seed=5,
                  window=Window(end_s=6.0))
    local = run_tune_job(job)
    remote = run_tune_job(replace(job, cluster=cluster))
    assert remote.best_spec == local.best_spec and remote.best_value == local.best_value
    assert remote.history == local.history and remote.start_value == local.start_value


def test_an_error_on_a_worker_is_one_line(capsys, cluster):
    # the tick rate is the log's, so the settings are checked on the worker
    code, _, err = cli(capsys, "sweep", str(HELI), "-s", "setpoint", "-f", "mcs:ratio=0.5:1.5:3", "-q",
                       "--cluster", cluster)
    assert_one_line_error(code, err, "setting mcs[ratio=1]", "outside (0, 1)")


def _unused_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("command", ["sweep", "tune"])
def test_a_cluster_that_does_not_answer_fails_within_seconds(capsys, command):
    extra = ["-f", "mcs"] if command == "sweep" else ["--plant", "helicopter", "--params", "kp", "--end", "1"]
    t0 = time.perf_counter()
    code, _, err = cli(capsys, command, str(HELI), "-s", "setpoint", "-q", *extra,
                       "--cluster", f"tcp://127.0.0.1:{_unused_port()}")
    assert time.perf_counter() - t0 < CONNECT_TIMEOUT_S + 5
    assert_one_line_error(code, err, "--cluster", "no Dask scheduler answers at tcp://127.0.0.1:")


@pytest.mark.parametrize("address", ["not an address", "foo://host:8786", "host:99999", "tcp://:8786"])
def test_a_malformed_address_is_one_line_at_once(capsys, address):
    t0 = time.perf_counter()
    code, _, err = cli(capsys, "sweep", str(HELI), "-s", "setpoint", "-f", "mcs", "-q", "--cluster", address)
    assert time.perf_counter() - t0 < 5
    assert_one_line_error(code, err, "--cluster", "is not a scheduler address")


def test_without_the_extra_cluster_says_how_to_install_it(capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    code, _, err = cli(capsys, "sweep", str(HELI), "-s", "setpoint", "-f", "mcs", "-q",
                       "--cluster", "tcp://127.0.0.1:8786")
    assert_one_line_error(code, err, "--cluster", "pip install 'mcs-replay[cluster]'")


# --- what is not a Dask scheduler: one line, exit 2, within the timeout (issue 14) ------------------------

class _Silent:
    """A TCP port that accepts connections and never says a word."""

    def __init__(self) -> None:
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.conns: list[socket.socket] = []
        self.thread = threading.Thread(target=self._accept, daemon=True)
        self.thread.start()

    def _accept(self) -> None:
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:  # closed
                return
            self.conns.append(conn)

    def close(self) -> None:
        self.sock.close()
        for c in self.conns:
            c.close()


class _Banner(_Silent):
    """A TCP port that answers every connection at once with an HTTP error (as many services do)."""

    def _accept(self) -> None:
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            self.conns.append(conn)
            conn.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n")


class _Http:
    """Python's own HTTP server, in a thread (it waits for a request line before it answers)."""

    def __init__(self) -> None:
        self.server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), http.server.SimpleHTTPRequestHandler)
        self.port = self.server.server_address[1]
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()


@pytest.fixture(params=["http", "silent", "banner"])
def not_a_scheduler(request, monkeypatch):
    monkeypatch.setattr(mcs_replay.jobs.executor, "CONNECT_TIMEOUT_S", 1.0)
    server = {"http": _Http, "silent": _Silent, "banner": _Banner}[request.param]()
    yield request.param, server.port
    server.close()


@pytest.mark.parametrize("command", ["sweep", "tune"])
def test_a_port_that_is_not_a_dask_scheduler_is_one_line_within_the_timeout(capsys, command, not_a_scheduler):
    kind, port = not_a_scheduler
    extra = ["-f", "mcs"] if command == "sweep" else ["--plant", "helicopter", "--params", "kp", "--end", "1"]
    code, _, err = cli(capsys, command, str(HELI), "-s", "setpoint", "-q", *extra,
                       "--cluster", f"tcp://127.0.0.1:{port}")  # before the fix: hung (silent, http)
    expected = ("answers, but not as a Dask scheduler (its first bytes: b'HTTP/1.1'" if kind == "banner" else
                "within 1 s (something accepts connections there but does not speak Dask's protocol)")
    assert_one_line_error(code, err, "--cluster", f"tcp://127.0.0.1:{port}", expected)
    assert "MemoryError" not in err


def test_a_scheduler_that_never_finishes_connecting_is_cut_off_at_the_timeout(monkeypatch):
    # past the probe (tls://, ws://, or a scheduler that stalls after its handshake): the backstop
    release, closed = threading.Event(), threading.Event()

    class Stalls:
        def __init__(self, *args: object, **kwargs: object) -> None:
            release.wait()

        def close(self) -> None:
            closed.set()

    try:
        with pytest.raises(SpecError, match=r"did not finish connecting within 0\.1 s"):
            _client_within(Stalls, "tls://127.0.0.1:1", 0.1, time.monotonic() + 0.1)
    finally:
        release.set()
    assert closed.wait(30)  # a client that connects after all is closed, not leaked


# --- a local cluster the tool starts itself, with a sane malloc environment (issue 14) ---------------------

def _malloc_env() -> dict[str, str | None]:
    import os

    return {k: os.environ.get(k) for k in ("MALLOC_TRIM_THRESHOLD_", "MALLOC_MMAP_THRESHOLD_")}


def test_a_local_cluster_starts_its_workers_with_the_tools_malloc_setting(monkeypatch):
    for k in WORKER_MALLOC_ENV:
        monkeypatch.delenv(k, raising=False)
    with connect_cluster("local:2") as ex:
        assert ex.workers == 2 and "a local Dask cluster" in ex.description
        envs = ex.client.run(_malloc_env)
        cluster = ex.cluster
    assert len(envs) == 2
    assert all(env == WORKER_MALLOC_ENV for env in envs.values())  # not Dask's 65536
    assert WORKER_MALLOC_ENV["MALLOC_TRIM_THRESHOLD_"] != "65536"
    assert cluster.status.name == "closed"  # closing the executor stops the cluster it started


def test_a_sweep_on_a_local_cluster_equals_the_local_run(capsys, tmp_path):
    logs = []
    for i in range(2):
        logs.append(tmp_path / f"heli{i}.csv")
        shutil.copy(HELI, logs[-1])
    args = ["sweep", *map(str, logs), "-s", "setpoint", "-f", "mcs:ratio=0.01:0.5:20",
            "-f", "fd:tau=0.002|0.01", "--end", "6", "-q"]
    code, out_local, err = cli(capsys, *args, "--jobs", "2", "--table", str(tmp_path / "local.csv"))
    assert code == 0, err
    code, out_cluster, err = cli(capsys, *args, "--cluster", "local:2",
                                 "--table", str(tmp_path / "cluster.csv"))
    assert code == 0, err
    assert (tmp_path / "cluster.csv").read_bytes() == (tmp_path / "local.csv").read_bytes()
    assert out_cluster == out_local


def test_a_local_cluster_of_no_workers_is_one_line(capsys):
    code, _, err = cli(capsys, "sweep", str(HELI), "-s", "setpoint", "-f", "mcs", "-q",
                       "--cluster", "local:0")
    assert_one_line_error(code, err, "--cluster", "at least one worker")


def _worker_malloc() -> dict[str, int]:
    return dict(mcs_replay.jobs.executor._applied_malloc)


def test_jobs_workers_get_the_tools_malloc_setting_unless_the_environment_has_one(monkeypatch):
    for k in WORKER_MALLOC_ENV:
        monkeypatch.delenv(k, raising=False)
    want = {k: int(v) for k, v in WORKER_MALLOC_ENV.items()}
    with ProcessExecutor(2) as ex:
        assert ex.map(_worker_malloc, [()] * 4) == [want] * 4
    monkeypatch.setenv("MALLOC_TRIM_THRESHOLD_", "65536")  # the user's choice stands
    monkeypatch.setattr(mcs_replay.jobs.executor, "_applied_malloc", {})
    with ProcessExecutor(2) as ex:
        got = ex.map(_worker_malloc, [()] * 2)
    assert got == [{"MALLOC_MMAP_THRESHOLD_": want["MALLOC_MMAP_THRESHOLD_"]}] * 2
