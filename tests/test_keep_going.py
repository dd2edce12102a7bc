"""``sweep --keep-going`` (issue 14): a log that fails is skipped and listed with why; the rest is the table
a run over the good logs alone gives, and its outputs are written: exit status 0 (the skipped logs listed
on stderr), 2 when every log failed."""

from __future__ import annotations

import shutil

import pytest

from mcs_replay.exceptions import InputError, McsReplayError
from mcs_replay.jobs.executor import InlineExecutor, PieceFailed, ProcessExecutor

from .conftest import SAMPLES, assert_one_line_error
from .conftest import cli_in_process as cli

HELI = SAMPLES / "helicopter_telemetry.csv"
HOPS = SAMPLES / "px4_quad_hops.ulg"  # a real log without the helicopter's 'setpoint' column
GRID = ["-s", "setpoint", "-f", "mcs:ratio=0.01:0.5:6", "-f", "fd:tau=0.002|0.01", "--end", "6", "-q"]


def _odd_fails(x: int) -> int:
    if x % 2:
        raise InputError(f"piece {x} is odd", source=f"log{x}")
    return x


def _bug(x: int) -> int:
    raise ZeroDivisionError("a bug")


@pytest.mark.parametrize("make", [InlineExecutor, lambda: ProcessExecutor(2)])
def test_map_keep_going_puts_the_error_in_the_failed_pieces_place(make):
    with make() as ex:
        done: list[int] = []
        out = ex.map(_odd_fails, [(i,) for i in range(5)], done.append, keep_going=True)
        assert [o for o in out if not isinstance(o, PieceFailed)] == [0, 2, 4]
        assert [str(o.error) for o in out if isinstance(o, PieceFailed)] == ["log1: piece 1 is odd",
                                                                              "log3: piece 3 is odd"]
        assert sorted(done) == list(range(5))
        # without --keep-going the first failure to arrive stops the map: with two processes piece 1 or 3
        with pytest.raises(McsReplayError, match=r"piece [13] is odd"):
            ex.map(_odd_fails, [(i,) for i in range(5)])
        with pytest.raises(ZeroDivisionError):  # a bug is not an input's failure: never skipped
            ex.map(_bug, [(1,)], keep_going=True)


def _logs(tmp_path) -> tuple[list[str], list[str]]:
    good = []
    for i in range(2):
        good.append(str(tmp_path / f"heli{i}.csv"))
        shutil.copy(HELI, good[-1])
    fleet = [good[0], str(HOPS), good[1], str(tmp_path / "missing.csv")]
    return fleet, good


@pytest.mark.parametrize("where", [["--jobs", "1"], ["--jobs", "2"], ["--cluster", "local:2"]])
def test_keep_going_skips_the_logs_that_fail_and_lists_why(capsys, tmp_path, where):
    if where[0] == "--cluster":
        pytest.importorskip("distributed")
    fleet, good = _logs(tmp_path)
    code, out_good, err = cli(capsys, "sweep", *good, *GRID, *where, "--table", str(tmp_path / "good.csv"))
    assert code == 0, err
    code, out, err = cli(capsys, "sweep", *fleet, *GRID, *where, "--keep-going",
                         "--table", str(tmp_path / "kept.csv"))
    assert code == 0, err
    assert (tmp_path / "kept.csv").read_bytes() == (tmp_path / "good.csv").read_bytes()
    assert out == out_good
    skipped = [ln for ln in err.splitlines() if ln.startswith("mcs-replay: skipped: ")]
    assert len(skipped) == 2, err
    assert skipped[0].startswith(f"mcs-replay: skipped: {HOPS}") and "setpoint" in skipped[0]
    assert skipped[1] == f"mcs-replay: skipped: {tmp_path / 'missing.csv'}: no such file"
    assert "mcs-replay: warning: 2 of 4 logs skipped (--keep-going)" in err.splitlines()
    assert "Traceback" not in err and "error:" not in err


def test_without_keep_going_the_first_failing_log_ends_the_run(capsys, tmp_path):
    fleet, _ = _logs(tmp_path)
    code, _, err = cli(capsys, "sweep", *fleet, *GRID, "--jobs", "2")
    assert_one_line_error(code, err, str(HOPS))


def test_keep_going_when_every_log_fails_is_the_first_error(capsys, tmp_path):
    code, _, err = cli(capsys, "sweep", str(HOPS), str(tmp_path / "missing.csv"), *GRID, "--keep-going")
    assert_one_line_error(code, err, str(HOPS))
