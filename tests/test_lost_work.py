"""No lost work (issue 14): a worker process that dies mid-sweep costs a rerun of its pieces, not the table.

The death is made deterministic with the executor's test hook (:data:`~mcs_replay.jobs.executor.CRASH_HOOK`):
the worker that starts a named piece exits at once, the first time only (a marker file says it happened).
"""

from __future__ import annotations

import os
import shutil

import pytest

from mcs_replay.exceptions import McsReplayError
from mcs_replay.jobs.executor import CRASH_HOOK, POOL_RESTARTS, ProcessExecutor

from .conftest import SAMPLES
from .conftest import cli_in_process as cli

ULOGS = [SAMPLES / "px4_quad_hops.ulg", SAMPLES / "px4_manual_flight.ulg", SAMPLES / "px4_takeoff_sitl.ulg"]


def _square(x: float) -> float:
    return x * x


def _die(x: float) -> float:
    os._exit(70)


def _fleet(tmp_path) -> list[str]:
    """Four real PX4 logs (three flights, one of them twice under another name)."""
    copy = tmp_path / "hops_again.ulg"
    shutil.copy(ULOGS[0], copy)
    return [*map(str, ULOGS), str(copy)]


SWEEP = ["-s", "roll=vehicle_rates_setpoint.roll", "-f", "mcs:ratio=0.01:0.5:8", "-f", "fd:tau=0.002|0.01",
         "--end", "20", "-q"]


def test_the_pool_restarts_when_a_worker_dies_and_every_piece_is_told_once(tmp_path, monkeypatch):
    marker = tmp_path / "died"
    monkeypatch.setenv(CRASH_HOOK, f"3:{marker}")
    done: list[int] = []
    with ProcessExecutor(2) as ex, pytest.warns(UserWarning, match="a worker process died"):
        assert ex.map(_square, [(float(i),) for i in range(8)], done.append) == [i * i for i in range(8)]
    assert marker.exists()  # it did die
    assert sorted(done) == list(range(8))


def test_a_pool_whose_workers_keep_dying_gives_up_after_its_restarts(recwarn):
    with ProcessExecutor(2) as ex, pytest.raises(McsReplayError, match=f"died {POOL_RESTARTS + 1} times"):
        ex.map(_die, [(1.0,), (2.0,)])


def test_a_sweep_with_a_worker_killed_mid_way_gives_the_undisturbed_table(capsys, tmp_path, monkeypatch):
    logs = _fleet(tmp_path)
    code, out_calm, err = cli(capsys, "sweep", *logs, *SWEEP, "--jobs", "2",
                              "--table", str(tmp_path / "calm.csv"))
    assert code == 0, err
    marker = tmp_path / "died"
    monkeypatch.setenv(CRASH_HOOK, f"1:{marker}")  # the worker running the second log dies
    code, out_hit, err = cli(capsys, "sweep", *logs, *SWEEP, "--jobs", "2",
                             "--table", str(tmp_path / "hit.csv"))
    assert code == 0, err
    assert marker.exists()
    assert "mcs-replay: warning: a worker process died" in err
    assert (tmp_path / "hit.csv").read_bytes() == (tmp_path / "calm.csv").read_bytes()
    assert out_hit == out_calm
    assert len((tmp_path / "calm.csv").read_text().splitlines()) == 1 + 4 * (10 + 1)  # and the baseline


def test_a_sweep_on_a_dask_cluster_with_a_worker_killed_mid_way_gives_the_undisturbed_table(
        capsys, tmp_path, monkeypatch):
    distributed = pytest.importorskip("distributed")
    logs = _fleet(tmp_path)
    code, out_calm, err = cli(capsys, "sweep", *logs, *SWEEP, "--jobs", "2",
                              "--table", str(tmp_path / "calm.csv"))
    assert code == 0, err
    marker = tmp_path / "died"
    monkeypatch.setenv(CRASH_HOOK, f"1:{marker}")  # before the workers start: they inherit it
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, protocol="tcp",
                                  dashboard_address=None) as lc:
        code, out_hit, err = cli(capsys, "sweep", *logs, *SWEEP, "--cluster", lc.scheduler_address,
                                 "--table", str(tmp_path / "hit.csv"))
    assert code == 0, err
    assert marker.exists()
    assert (tmp_path / "hit.csv").read_bytes() == (tmp_path / "calm.csv").read_bytes()
    assert out_hit == out_calm


def _wait_for(condition, timeout: float = 120.0) -> None:
    """Poll ``condition`` until it holds (a condition, not a guess of how long it takes)."""
    import time

    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "the cluster did not get there"
        time.sleep(0.05)


def _total(data, i: int) -> float:
    return float(data.sum()) + i


def test_shared_data_lost_with_every_worker_is_sent_again(tmp_path):
    # Dask keeps one replica of scattered data once the pieces are placed, and cannot recompute it: before,
    # losing its worker cancelled every piece ("FutureCancelledError ... lost dependencies"), exit 1
    distributed = pytest.importorskip("distributed")
    import numpy as np

    from mcs_replay.jobs.executor import connect_cluster

    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, protocol="tcp",
                                  dashboard_address=None) as lc:
        with connect_cluster(lc.scheduler_address, 10.0) as ex:
            handle = ex.share(np.ones(1000))
            assert ex.map(_total, [(handle, i) for i in range(4)]) == [1000.0 + i for i in range(4)]
            old = set(ex.client.scheduler_info()["workers"])
            with pytest.raises(Exception):  # noqa: B017 - the workers die under the call
                ex.client.run(os._exit, 1)
            _wait_for(lambda: len(set(ex.client.scheduler_info()["workers"]) - old) == 2)  # new, no data
            done: list[int] = []
            with pytest.warns(UserWarning, match="a Dask worker was lost with the data"):
                again = ex.map(_total, [(handle, i) for i in range(4)], done.append)
            assert again == [1000.0 + i for i in range(4)]
            assert sorted(done) == list(range(4))
