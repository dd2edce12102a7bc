"""No lost work (issue 14): a sweep's finished pieces are in a Parquet dataset as they arrive; a client killed
mid-sweep loses only what was running, and ``--resume`` computes only the rest.

The client is stopped deterministically: it sends itself SIGTERM after writing its N-th piece (the
``stored`` stage, ``MCS_REPLAY_SIGNAL_AT``, mcs_replay/_hooks.py), as a user's ``kill`` at that moment would.
What the resumed run computes is counted by wrapping the function that evaluates a piece.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import mcs_replay.jobs.sweep as sweep_mod

from .conftest import SAMPLES
from .conftest import cli_in_process as cli

pq = pytest.importorskip("pyarrow.parquet")

ULOGS = [SAMPLES / "px4_quad_hops.ulg", SAMPLES / "px4_manual_flight.ulg", SAMPLES / "px4_takeoff_sitl.ulg"]
GRID = ["-f", "mcs:ratio=0.01:0.5:8", "-f", "fd:tau=0.002|0.01"]
N_SETTINGS = 10
SWEEP = ["-s", "roll=vehicle_rates_setpoint.roll", "--end", "20", "--baseline", "none", "-q"]
"""``--baseline none``: the pieces counted are the grid's settings alone (a default baseline adds one)."""


def _fleet(tmp_path: Path) -> list[str]:
    """Four real PX4 logs: three flights, the first once more under another name (the same content)."""
    copy = tmp_path / "hops_again.ulg"
    shutil.copy(ULOGS[0], copy)
    return [*map(str, ULOGS), str(copy)]


def _sha(path: str) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _stored(folder: Path) -> tuple[set[tuple[str, str]], int, set[str]]:
    """The dataset's (log key, setting key) pairs, its number of records, and its logs' content keys."""
    pairs: set[tuple[str, str]] = set()
    records = 0
    for part in sorted(folder.glob("part-*.parquet")):
        t = pq.read_table(part).to_pydict()
        records += len(t["log_key"])
        pairs |= set(zip(t["log_key"], t["setting_key"], strict=True))
    return pairs, records, {lk for lk, _ in pairs}


@pytest.fixture
def counted(monkeypatch) -> list[int]:
    """The settings evaluated in this process, piece by piece (inline runs: --jobs 1)."""
    seen: list[int] = []
    real = sweep_mod.sweep_log

    def counting(task, signals=None):
        seen.append(len(task.settings))
        return real(task, signals)

    monkeypatch.setattr(sweep_mod, "sweep_log", counting)
    return seen


def test_a_client_killed_mid_sweep_resumes_computing_only_the_missing_pieces(capsys, tmp_path, counted):
    logs = _fleet(tmp_path)
    code, out_calm, err = cli(capsys, "sweep", *logs, *SWEEP, *GRID, "--jobs", "1",
                              "--table", str(tmp_path / "calm.csv"))
    assert code == 0, err
    assert not (tmp_path / "calm.csv.results").exists()  # the run's own dataset goes once the table is in
    counted.clear()

    table = tmp_path / "t.csv"
    folder = tmp_path / "t.csv.results"
    env = {**os.environ, "MCS_REPLAY_SIGNAL_AT": "stored:2=SIGTERM"}
    proc = subprocess.run([sys.executable, "-m", "mcs_replay", "sweep", *logs, *SWEEP, *GRID, "--jobs", "1",
                           "--table", str(table)], env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 128 + 15, proc.stderr
    last = proc.stderr.splitlines()[-1]
    assert last == "mcs-replay: interrupted by SIGTERM; unfinished outputs were not written"
    assert f"2 finished pieces of this run kept in {folder}: rerun with --resume {folder}" in proc.stderr
    assert not table.exists()
    pairs, records, contents = _stored(folder)
    assert records == len(pairs) == 2 * N_SETTINGS  # two logs whole (one axis: one record per setting)
    assert contents == {_sha(logs[0]), _sha(logs[1])}
    assert not list(folder.glob(".*.tmp"))

    missing = sum(1 for p in logs if _sha(p) not in contents)  # the copy of the first log is there already
    assert missing == 1
    code, out, err = cli(capsys, "sweep", *logs, *SWEEP, *GRID, "--jobs", "1", "--table", str(table),
                         "--resume", str(folder))
    assert code == 0, err
    assert sum(counted) == missing * N_SETTINGS == 10
    assert table.read_bytes() == (tmp_path / "calm.csv").read_bytes()
    assert out == out_calm
    pairs, records, _ = _stored(folder)  # kept, each result once
    assert records == len(pairs) == 3 * N_SETTINGS

    counted.clear()  # everything is there now: nothing is computed, no log is read
    code, out, err = cli(capsys, "sweep", *logs, *SWEEP, *GRID, "--jobs", "1",
                         "--table", str(tmp_path / "again.csv"), "--resume", str(folder))
    assert code == 0, err
    assert counted == []
    assert (tmp_path / "again.csv").read_bytes() == (tmp_path / "calm.csv").read_bytes()


def test_a_grid_extended_later_computes_only_the_new_settings(capsys, tmp_path, counted):
    logs = [str(p) for p in ULOGS[:2]]
    folder = tmp_path / "results"
    code, _, err = cli(capsys, "sweep", *logs, *SWEEP, "-f", "mcs:ratio=0.01:0.5:8", "--jobs", "1",
                       "--resume", str(folder))
    assert code == 0, err
    assert sum(counted) == 2 * 8
    counted.clear()
    code, out, err = cli(capsys, "sweep", *logs, *SWEEP, *GRID, "--jobs", "1",
                         "--table", str(tmp_path / "r.csv"), "--resume", str(folder))
    assert code == 0, err
    assert sum(counted) == 2 * 2  # only fd's two settings, on each log
    code, out_calm, err = cli(capsys, "sweep", *logs, *SWEEP, *GRID, "--jobs", "1",
                              "--table", str(tmp_path / "calm.csv"))
    assert code == 0, err
    assert (tmp_path / "r.csv").read_bytes() == (tmp_path / "calm.csv").read_bytes()
    assert out == out_calm


def test_other_options_are_other_results(capsys, tmp_path, counted):
    logs = [str(ULOGS[0])]
    folder = tmp_path / "results"
    code, _, err = cli(capsys, "sweep", *logs, *SWEEP, *GRID, "--jobs", "1", "--resume", str(folder))
    assert code == 0, err
    counted.clear()
    code, _, err = cli(capsys, "sweep", *logs, "-s", "roll=vehicle_rates_setpoint.roll", "--end", "15",
                       "--baseline", "none", "-q",
                       *GRID, "--jobs", "1", "--resume", str(folder))
    assert code == 0, err
    assert sum(counted) == N_SETTINGS  # another window: nothing of the first run is taken


def test_resume_with_worker_processes_gives_the_same_table(capsys, tmp_path):
    logs = _fleet(tmp_path)
    folder = tmp_path / "results"
    code, _, err = cli(capsys, "sweep", *logs[:2], *SWEEP, *GRID, "--jobs", "2", "--resume", str(folder))
    assert code == 0, err
    code, out, err = cli(capsys, "sweep", *logs, *SWEEP, *GRID, "--jobs", "2",
                         "--table", str(tmp_path / "r.csv"), "--resume", str(folder))
    assert code == 0, err
    code, out_calm, err = cli(capsys, "sweep", *logs, *SWEEP, *GRID, "--jobs", "2",
                              "--table", str(tmp_path / "calm.csv"))
    assert code == 0, err
    assert (tmp_path / "r.csv").read_bytes() == (tmp_path / "calm.csv").read_bytes()
    assert out == out_calm


def test_resume_must_name_a_folder(capsys, tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("x")
    code, _, err = cli(capsys, "sweep", str(ULOGS[0]), *SWEEP, *GRID, "--jobs", "1", "--resume", str(afile))
    assert code == 2, err
    assert "--resume must name a folder" in err
