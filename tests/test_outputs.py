"""Outputs checked before the work, written all or nothing, and carrying what --recover lost (issue 10).

The preflight: every output path and the job's size are checked before the log is read (the reader is
replaced by one that fails the test if called). All or nothing: a failure in the last writer, or in
one of the final renames, leaves none of the outputs and the files there before untouched. Recovery:
an output made from a ULog or CSV read with ``--recover`` carries the record ``mcs_replay.recovery``.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pandas as pd
import pytest
from mcap.reader import make_reader

from mcs_replay.exceptions import OutputError, SpecError
from mcs_replay.io import ReadOptions
from mcs_replay.io.atomic import OutputPath, atomic_output, check_outputs, output_set
from mcs_replay.io.probe import probe_log
from mcs_replay.jobs.preflight import (
    MEMORY_BYTES_PER_TICK,
    MEMORY_BYTES_PER_TICK_RUN,
    JobLimits,
    check_job_size,
    estimate_job,
    parse_bytes,
)

from .conftest import SAMPLES, assert_one_line_error, cli_in_process, log_time_types

HELI = SAMPLES / "helicopter_telemetry.csv"
JOY = SAMPLES / "joystick_session.mcap"
HOPS = SAMPLES / "px4_quad_hops.ulg"


@pytest.fixture
def in_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.chdir(tmp_path)
    return tmp_path


# ---------------------------------------------------------------------------------------------------
# preflight: paths


def test_issue_filter_missing_rrd_folder_exits_2_before_reading(capsys, in_tmp, no_reading):
    """The issue's command: `filter LOG -s … -f mcs -o ok.csv --rrd nodir/x.rrd` wrote ok.csv first."""
    code, _, err = cli_in_process(capsys, "filter", str(HELI), "-s", "setpoint", "-f", "mcs", "-o", "ok.csv",
                                  "--rrd", "nodir/x.rrd")
    assert_one_line_error(code, err, "nodir/x.rrd", "'nodir' does not exist")
    assert no_reading == []
    assert sorted(p.name for p in in_tmp.iterdir()) == []


def test_issue_replay_table_missing_rrd_folder_exits_2_before_reading(capsys, in_tmp, no_reading):
    """"The same with `replay --table`"."""
    code, _, err = cli_in_process(capsys, "replay", str(HELI), "-s", "setpoint", "-m", "angle", "--plant",
                                  "helicopter", "--table", "ok.csv", "--rrd", "nodir/x.rrd")
    assert_one_line_error(code, err, "nodir/x.rrd", "does not exist")
    assert no_reading == []
    assert list(in_tmp.iterdir()) == []


@pytest.mark.parametrize("args, fragment", [
    (["-o", "out.txt"], "must end in .mcap or .csv"),
    (["--rrd", "out.mcap"], "must end in .rrd"),
    (["-o", "somefile/x.csv"], "does not exist"),
    (["-o", "adir"], "must end in"),
    (["-o", "adir.csv"], "is a folder"),
])
def test_filter_bad_output_paths_refused_before_reading(capsys, in_tmp, no_reading, args, fragment):
    (in_tmp / "somefile").write_text("x")
    (in_tmp / "adir").mkdir()
    (in_tmp / "adir.csv").mkdir()
    code, _, err = cli_in_process(capsys, "filter", str(HELI), "-s", "setpoint", "-f", "mcs", *args)
    assert_one_line_error(code, err, fragment)
    assert no_reading == []


def test_the_input_as_output_refused_before_reading(capsys, tmp_path, no_reading):
    log = tmp_path / "in.csv"
    shutil.copyfile(HELI, log)
    code, _, err = cli_in_process(capsys, "filter", str(log), "-s", "setpoint", "-f", "mcs", "-o", str(log))
    assert_one_line_error(code, err, "refusing to overwrite an input")
    assert no_reading == []


def test_check_outputs_known_answers(tmp_path):
    a = tmp_path / "a.csv"
    check_outputs([OutputPath(a, "-o", (".csv",)), OutputPath(tmp_path / "b.rrd", "--rrd", (".rrd",))])
    with pytest.raises(OutputError, match="-o and --table name the same file"):
        check_outputs([OutputPath(a, "-o", (".csv",)),
                       OutputPath(tmp_path / "." / "a.csv", "--table", (".csv",))])
    with pytest.raises(OutputError, match="refusing to overwrite an input"):
        check_outputs([OutputPath(a, "-o", (".csv",))], [a])
    with pytest.raises(OutputError, match=r"must end in \.csv"):
        check_outputs([OutputPath(tmp_path / "a.CSVX", "-o", (".csv",))])
    check_outputs([OutputPath(tmp_path / "new" / "deeper", "--rrd", (), directory=True)])  # made as mkdir -p
    (tmp_path / "f").write_text("")
    with pytest.raises(OutputError, match="is a file"):
        check_outputs([OutputPath(tmp_path / "f" / "sub", "--rrd", (), directory=True)])
    assert list(p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")) == []  # the probes removed


def test_reproduce_checks_its_outputs_before_running(capsys, in_tmp, monkeypatch):
    import mcs_replay.jobs.reproduce as reproduce

    monkeypatch.setattr(reproduce, "run_reproduce", lambda *a, **k: pytest.fail("ran before the preflight"))
    code, _, err = cli_in_process(capsys, "reproduce", "heli-steps", "--json", "nodir/rows.json")
    assert_one_line_error(code, err, "does not exist")


def test_demo_checks_every_output_before_the_first_job(capsys, tmp_path, monkeypatch):
    import mcs_replay.cli.demo as demo

    out = tmp_path / "demo"
    out.mkdir()
    (out / "joystick.mcap").mkdir()  # an output path that is a folder: found before any job runs
    monkeypatch.setattr(demo, "run_filter_job", lambda *a, **k: pytest.fail("a job ran before the preflight"))
    code, _, err = cli_in_process(capsys, "demo", str(out))
    assert_one_line_error(code, err, "is a folder")


def test_init_checks_its_output_before_reading(capsys, tmp_path, monkeypatch):
    import mcs_replay.io.readers as readers

    monkeypatch.setattr(readers, "log_info", lambda *a, **k: pytest.fail("read before the preflight"))
    code, _, err = cli_in_process(capsys, "init", str(HELI), "-o", str(tmp_path / "nodir" / "s.toml"))
    assert_one_line_error(code, err, "does not exist")


# ---------------------------------------------------------------------------------------------------
# preflight: the job's size


def test_issue_rate_1e6_on_a_small_csv_refused_before_reading(capsys, in_tmp, no_reading):
    """The issue: `--rate 1e6` on a 2 MB CSV ran 6 minutes, peaked at 5.3 GB, wrote 1.9 GB silently."""
    code, _, err = cli_in_process(capsys, "filter", str(HELI), "-s", "setpoint", "-f", "mcs", "-o", "ok.csv",
                                  "--rate", "1e6")
    line = assert_one_line_error(code, err, "--rate 1e+06 Hz", "times the log's data rate",
                                 "12,245,001 ticks", "of memory", "of output", "--force")
    assert "GiB" in line
    assert no_reading == []
    assert list(in_tmp.iterdir()) == []


def test_force_lets_the_big_job_past_the_preflight(capsys, in_tmp, no_reading):
    code, _, err = cli_in_process(capsys, "filter", str(HELI), "-s", "setpoint", "-f", "mcs", "-o", "ok.csv",
                                  "--rate", "1e6", "--force", "--memory-budget", "1G")
    assert code == 1 and no_reading == [str(HELI)], err  # reached the reader (which fails here on purpose)


@pytest.mark.parametrize("log, setpoint", [(JOY, "roll=/joy.axes[0]"), (HELI, "setpoint")],
                         ids=["mcap-summary", "csv-rows"])
def test_memory_budget_refusal_names_the_flag(capsys, in_tmp, no_reading, log, setpoint):
    code, _, err = cli_in_process(capsys, "filter", str(log), "-s", setpoint, "-f", "mcs", "-f", "fd",
                                  "--rrd", "x.rrd", "--memory-budget", "100K")
    assert_one_line_error(code, err, "over the memory budget of 100.0 KiB", "--memory-budget")
    assert no_reading == []


def test_ulog_size_is_checked_after_reading_before_the_work(capsys, in_tmp, monkeypatch):
    """A ULog has no cheap duration: the estimate comes from what was read, before any generator runs."""
    import mcs_replay.jobs.filter as filter_job

    monkeypatch.setattr(filter_job, "run_filters", lambda *a, **k: pytest.fail("the generators ran"))
    code, _, err = cli_in_process(capsys, "filter", str(HOPS), "-s", "vehicle_rates_setpoint.roll",
                                  "-f", "mcs", "-o", "ok.csv", "--rate", "1e6")
    assert_one_line_error(code, err, "times the log's data rate", "the signals read", "--force")
    assert list(in_tmp.iterdir()) == []


def test_replay_size_counts_runs(capsys, in_tmp, no_reading):
    code, _, err = cli_in_process(capsys, "replay", str(HELI), "-s", "setpoint", "--plant", "helicopter",
                                  "--run", "mcs", "--run", "fd", "--run", "bd", "--table", "t.csv",
                                  "--memory-budget", "1M")
    assert_one_line_error(code, err, "x 3 run(s)", "--memory-budget")
    assert no_reading == []


def test_rate_far_below_the_data_rate_is_a_warning(capsys, in_tmp):
    """`--rate 1e-9` gave "1 ticks" silently."""
    code, _, err = cli_in_process(capsys, "filter", str(HELI), "-s", "setpoint", "-f", "mcs", "-o", "ok.csv",
                                  "--rate", "1e-9")
    assert code == 0, err
    warns = [ln for ln in err.splitlines() if ln.startswith("mcs-replay: warning: --rate 1e-09 Hz")]
    assert len(warns) == 1 and "1 tick(s)" in warns[0] and "most samples are skipped" in warns[0], err


def test_probe_known_answers(tmp_path):
    log = tmp_path / "a.csv"
    log.write_text("time,x\n" + "".join(f"{k * 0.01:.2f},{k}\n" for k in range(1001)))
    p = probe_log(log, ReadOptions())
    assert p is not None and p.duration_s == pytest.approx(10.0) and p.data_rate_hz == pytest.approx(100.0)
    ms = tmp_path / "ms.csv"
    ms.write_text("# a comment\nstamp,x\n0,1\n500,2\n1000,3\n")
    p = probe_log(ms, ReadOptions(time_column="stamp", time_unit="ms"))
    assert p is not None and p.duration_s == pytest.approx(1.0) and p.data_rate_hz == pytest.approx(2.0)
    p = probe_log(JOY, ReadOptions())  # the summary's statistics: 60 s of 100 Hz channels
    assert p is not None and p.duration_s == pytest.approx(60.0, abs=0.1)
    assert p.data_rate_hz == pytest.approx(100.0, rel=0.01)
    assert probe_log(HOPS, ReadOptions()) is None  # a ULog: after reading
    assert probe_log(tmp_path / "missing.csv", ReadOptions()) is None


def test_estimate_known_answers():
    size = estimate_job(1000, 2, 3, [Path("o.csv"), Path("o.rrd")])
    a, bs, bsg = MEMORY_BYTES_PER_TICK[".rrd"]  # the larger of the two outputs' figures
    assert size.memory_bytes == 1000 * (a + 2 * bs + 6 * bsg)
    a, bs, bsg = MEMORY_BYTES_PER_TICK[".mcap"]
    assert estimate_job(100, 1, 2, [Path("o.mcap")], runs=2).memory_bytes == 100 * (
        a + bs + 2 * bsg + 2 * MEMORY_BYTES_PER_TICK_RUN)
    assert size.output_bytes == {"o.csv": 1000 * (28 + 2 * 20 + 6 * 33), "o.rrd": 1000 * 6 * 48}
    assert estimate_job(10, 1, 1, [Path("o.mcap")], input_bytes=500).output_bytes["o.mcap"] == 10 * 34 + 500
    assert parse_bytes("4G") == 4 << 30 and parse_bytes("512M") == 512 << 20 and parse_bytes("1000") == 1000
    assert parse_bytes("1.5GiB") == 3 << 29
    with pytest.raises(SpecError, match="not a size"):
        parse_bytes("lots")
    from mcs_replay.io.probe import LogProbe

    probe = LogProbe(10.0, 100.0, "test")
    assert check_job_size(probe, rate_hz=None, signals=1, generators=1).ticks == 1001  # the data rate
    assert check_job_size(probe, rate_hz=200, start_s=2, end_s=4, signals=1, generators=1).ticks == 401
    with pytest.raises(SpecError, match="give --force"):
        check_job_size(probe, rate_hz=1e5, signals=1, generators=1)
    assert check_job_size(probe, rate_hz=1e5, signals=1, generators=1, limits=JobLimits(force=True))
    assert check_job_size(None, rate_hz=1e9, signals=1, generators=1) is None


# ---------------------------------------------------------------------------------------------------
# all or nothing


@pytest.fixture
def previous(tmp_path: Path) -> dict[str, bytes]:
    """Complete earlier outputs at the destinations: they must survive untouched."""
    files = {"ok.csv": b"earlier,csv\n1,2\n", "ok.rrd": b"earlier rrd", "ok.mcap": b"earlier mcap"}
    for name, data in files.items():
        (tmp_path / name).write_bytes(data)
    return files


def _left(d: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in d.iterdir() if p.is_file()}


@pytest.mark.parametrize("with_previous", [True, False], ids=["previous", "no-previous"])
def test_issue_failure_in_the_last_writer_leaves_no_output(capsys, tmp_path, monkeypatch, with_previous):
    """The issue: `filter … -o ok.csv --rrd …` wrote ok.csv, then failed on the recording."""
    import mcs_replay.io.rerun_writer as rerun_writer

    if with_previous:
        (tmp_path / "ok.csv").write_bytes(b"earlier\n")
    before = _left(tmp_path)

    def broken(path, *_a, **_k):
        Path(path).write_bytes(b"half a recording")
        raise OutputError("the disk fell off", source=str(path))

    monkeypatch.setattr(rerun_writer, "write_rrd", broken)
    code, _, err = cli_in_process(capsys, "filter", str(HELI), "-s", "setpoint", "-f", "mcs", "-o",
                                  str(tmp_path / "ok.csv"), "--rrd", str(tmp_path / "ok.rrd"))
    assert_one_line_error(code, err, f"{tmp_path / 'ok.rrd'}: the disk fell off")  # the name asked for
    assert _left(tmp_path) == before  # no ok.csv (or the earlier one, byte for byte); no temporary file
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_replay_failure_in_the_last_writer_leaves_no_output(capsys, tmp_path, monkeypatch, previous):
    import mcs_replay.jobs.replay as replay_job

    def broken(*_a, **_k):
        raise OutputError("no room", source=str(tmp_path / "ok.mcap"))

    monkeypatch.setattr(replay_job, "_write_mcap", broken)
    code, _, err = cli_in_process(capsys, "replay", str(HELI), "-s", "setpoint", "-m", "angle", "--plant",
                                  "helicopter", "--table", str(tmp_path / "ok.csv"), "--rrd",
                                  str(tmp_path / "ok.rrd"), "-o", str(tmp_path / "ok.mcap"))
    assert_one_line_error(code, err, "no room")
    assert _left(tmp_path) == previous


def test_a_failed_rename_puts_every_earlier_file_back(tmp_path, monkeypatch, previous):
    real = os.replace
    calls: list[str] = []

    def failing(src, dst):
        calls.append(str(dst))
        if str(dst).endswith("ok.mcap"):
            raise OSError(28, "No space left on device")
        return real(src, dst)

    monkeypatch.setattr(os, "replace", failing)
    with pytest.raises(OutputError, match=r"ok\.mcap: cannot write: No space left on device"):
        with output_set() as outs:
            for name in ("ok.csv", "ok.rrd", "ok.mcap"):
                with outs.file(tmp_path / name) as tmp:
                    tmp.write_bytes(b"new " + name.encode())
    assert [Path(c).name for c in calls[:3]] == ["ok.csv", "ok.rrd", "ok.mcap"]  # two renamed, then undone
    assert _left(tmp_path) == previous
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_a_failed_rename_removes_the_new_files(tmp_path, monkeypatch):
    real = os.replace
    monkeypatch.setattr(os, "replace", lambda s, d: real(s, d) if not str(d).endswith("b") else
                        (_ for _ in ()).throw(OSError(5, "I/O error")))
    with pytest.raises(OutputError, match="I/O error"), output_set() as outs:
        for name in ("a", "b"):
            with outs.file(tmp_path / name) as tmp:
                tmp.write_text(name)
    assert list(tmp_path.iterdir()) == []


def test_output_set_commits_together_and_nests(tmp_path):
    with output_set() as outer:
        with atomic_output(tmp_path / "a.json") as tmp:  # joins the open set: not renamed yet
            tmp.write_text("{}")
        with output_set() as inner:
            assert inner is outer
            with inner.file(tmp_path / "b.json") as tmp:
                tmp.write_text("[]")
        assert not (tmp_path / "a.json").exists() and not (tmp_path / "b.json").exists()
    assert json.loads((tmp_path / "a.json").read_text()) == {} and (tmp_path / "b.json").read_text() == "[]"
    with atomic_output(tmp_path / "c.json") as tmp:  # outside any set: renamed at once
        tmp.write_text("1")
    assert (tmp_path / "c.json").read_text() == "1"


def test_output_set_discards_on_interrupt(tmp_path, previous):
    with pytest.raises(KeyboardInterrupt), output_set() as outs:
        with outs.file(tmp_path / "ok.csv") as tmp:
            tmp.write_text("new")
        raise KeyboardInterrupt
    assert _left(tmp_path) == previous


def test_a_signal_during_the_renames_undoes_them(tmp_path, monkeypatch, previous):
    """A stop signal that lands between two renames waits, then every rename is undone."""
    from mcs_replay import _hooks

    monkeypatch.setenv(_hooks.ENV, "commit:2=SIGTERM")
    monkeypatch.setattr(_hooks, "_seen", {})
    import signal

    old = signal.signal(signal.SIGTERM, _hooks.on_stop_signal)
    try:
        with pytest.raises(KeyboardInterrupt), output_set() as outs:
            for name in ("ok.csv", "ok.rrd", "ok.mcap"):
                with outs.file(tmp_path / name) as tmp:
                    tmp.write_bytes(b"new")
    finally:
        signal.signal(signal.SIGTERM, old)
    assert _hooks.SIGNALS.last == signal.SIGTERM and not _hooks.SIGNALS.held
    assert _left(tmp_path) == previous
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


# ---------------------------------------------------------------------------------------------------
# the recovery record in every output


def _cut_ulog(tmp_path: Path) -> Path:
    data = HOPS.read_bytes()
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(data[: len(data) * 2 // 3])
    return cut


def _metadata(path: Path) -> dict[str, dict[str, str]]:
    with path.open("rb") as f:
        return {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}


def _rrd_properties(path: Path) -> dict[str, str]:
    """The recording property ``mcs_replay.recovery`` of an .rrd: key -> text."""
    from rerun.chunk import RrdReader

    out = {}
    for chunk in RrdReader(path).stream():
        if chunk.entity_path == "/__properties/mcs_replay.recovery":
            rb = chunk.to_record_batch()
            out.update({n: rb.column(n).to_pylist()[-1][0] for n in rb.schema.names
                        if not n.startswith("rerun.")})
    return out


def test_issue_mcap_from_a_recovered_ulog_carries_the_record(capsys, tmp_path):
    """The issue: the MCAP written from a ULog read with --recover carries no mcs_replay.recovery record."""
    cut = _cut_ulog(tmp_path)
    size = cut.stat().st_size
    code, _, err = cli_in_process(capsys, "filter", str(cut), "-s", "vehicle_rates_setpoint.roll",
                                  "-f", "mcs", "-o", str(tmp_path / "out.mcap"), "--rrd",
                                  str(tmp_path / "out.rrd"), "--recover")
    assert code == 0, err
    rec = _metadata(tmp_path / "out.mcap")["mcs_replay.recovery"]
    assert rec["recovered"] == "true" and rec["recovery_format"] == "ulog"
    assert f"ends at byte {size}" in rec["recovery_note"]
    assert int(rec["recovery_damage_offset"]) + int(rec["recovery_bytes_lost"]) == size
    props = _rrd_properties(tmp_path / "out.rrd")
    assert props.get("recovered") == "true" and props.get("recovery_format") == "ulog", props
    # read whole: no record
    code, _, err = cli_in_process(capsys, "filter", str(HOPS), "-s", "vehicle_rates_setpoint.roll",
                                  "-f", "mcs", "-o", str(tmp_path / "whole.mcap"), "--recover")
    assert code == 0, err
    assert "mcs_replay.recovery" not in _metadata(tmp_path / "whole.mcap")


def test_csv_cut_inside_its_last_row_recovered_into_every_output(capsys, tmp_path):
    log = tmp_path / "cut.csv"
    whole = "t,a\n" + "".join(f"{k * 0.01:.2f},{(k // 50) % 2}\n" for k in range(200))
    log.write_text(whole + "2.00,")  # the last row cut after its time
    code, _, err = cli_in_process(capsys, "filter", str(log), "-s", "a", "-f", "mcs", "-o",
                                  str(tmp_path / "o.csv"), "--recover")
    assert code == 0, err
    lines = (tmp_path / "o.csv").read_text().splitlines()
    comments = [ln for ln in lines if ln.startswith("#")]
    assert lines[: len(comments)] == comments and lines[len(comments)].startswith("t,")
    assert "# mcs_replay.recovery recovered=true" in comments
    assert "# mcs_replay.recovery recovery_format=csv" in comments
    assert f"# mcs_replay.recovery recovery_damage_offset={len(whole)}" in comments
    frame = pd.read_csv(tmp_path / "o.csv", comment="#")
    assert len(frame) == 200  # the cut row is not a tick
    # mcs-replay reads its own output back (the comments skipped)
    code, _, err = cli_in_process(capsys, "filter", str(tmp_path / "o.csv"), "-s", "a", "-f", "fd", "-o",
                                  str(tmp_path / "again.mcap"))
    assert code == 0, err
    # a metrics table and an MCAP from the same CSV carry it too
    code, _, err = cli_in_process(capsys, "replay", str(log), "-s", "a", "--plant", "helicopter", "--table",
                                  str(tmp_path / "t.csv"), "-o", str(tmp_path / "r.mcap"), "--recover")
    assert code == 0, err
    assert "# mcs_replay.recovery recovered=true" in (tmp_path / "t.csv").read_text().splitlines()
    assert _metadata(tmp_path / "r.mcap")["mcs_replay.recovery"]["recovery_format"] == "csv"
    # without --recover the cut row is an error, as before
    code, _, err = cli_in_process(capsys, "filter", str(log), "-s", "a", "-f", "mcs", "-o",
                                  str(tmp_path / "o2.csv"))
    assert_one_line_error(code, err, "row 202")


def test_the_commands_preflight_for_sweep_tune_fit(tmp_path, no_reading):
    from mcs_replay.cli.common import preflight
    from mcs_replay.ticks import Window

    kw = {"read": ReadOptions(), "window": Window(), "limits": JobLimits(), "signals": 1, "generators": 50}
    preflight([HELI, JOY], [("--table", tmp_path / "t.csv", (".csv", ".parquet"))], **kw)
    with pytest.raises(OutputError, match="does not exist"):
        preflight([HELI], [("--table", tmp_path / "t.csv", (".csv",)), ("--rrd", tmp_path / "no" / "x.rrd",
                                                                          (".rrd",))], **kw)
    with pytest.raises(SpecError, match="memory budget"):
        preflight([HELI], [], **{**kw, "generators": 5000, "window": Window(rate_hz=20000.0)})
    assert no_reading == []


# ---------------------------------------------------------------------------------------------------
# time as users think of it


def test_relative_times_on_a_duration_timeline_wall_clock_kept(capsys, tmp_path):
    """A CSV from 0 s showed as dates in 1970: its timeline is a duration; a wall-clock MCAP keeps dates."""
    code, _, err = cli_in_process(capsys, "filter", str(HELI), "-s", "setpoint", "-f", "mcs", "--rrd",
                                  str(tmp_path / "csv.rrd"))
    assert code == 0, err
    assert log_time_types(tmp_path / "csv.rrd") == {"duration"}
    code, _, err = cli_in_process(capsys, "replay", str(HELI), "-s", "setpoint", "-m", "angle", "--plant",
                                  "helicopter", "--rrd", str(tmp_path / "replay.rrd"))
    assert code == 0, err
    assert log_time_types(tmp_path / "replay.rrd") == {"duration"}
    code, _, err = cli_in_process(capsys, "filter", str(JOY), "-s", "roll=/joy.axes[0]", "-f", "mcs", "--rrd",
                                  str(tmp_path / "mcap.rrd"))
    assert code == 0, err
    assert log_time_types(tmp_path / "mcap.rrd") == {"timestamp"}


def test_is_relative_clock_known_answers():
    from mcs_replay.io.rerun_writer import is_relative_clock

    assert is_relative_clock(0) and is_relative_clock(12_245_000_000)  # a CSV from 0; a ULog's boot time
    assert not is_relative_clock(1_700_000_000_000_000_000)  # 2023, Unix time


# ---------------------------------------------------------------------------------------------------
# live in the viewer: --rrd -, --connect, --spawn


def test_rrd_to_stdout_is_a_valid_recording_and_the_tables_go_to_stderr(tmp_path):
    import subprocess
    import sys

    from .conftest import verify_rrd

    proc = subprocess.run([sys.executable, "-m", "mcs_replay", "filter", str(HELI), "-s", "setpoint", "-f",
                           "mcs", "--rrd", "-"], capture_output=True, timeout=300)
    assert proc.returncode == 0, proc.stderr.decode()
    out = tmp_path / "stdout.rrd"
    out.write_bytes(proc.stdout)
    verify_rrd(out)  # nothing but the recording on stdout
    assert b"lag [ms]" in proc.stderr  # the table, on stderr
    assert list(tmp_path.iterdir()) == [out]


def test_connect_streams_into_a_headless_receiver(tmp_path):
    """`--connect ADDR` against Rerun's own headless receiver (`rerun --port P --save FILE`)."""
    import subprocess
    import sys

    from .conftest import received_entities, rerun_receiver

    with rerun_receiver(tmp_path) as (address, saved):
        proc = subprocess.run([sys.executable, "-m", "mcs_replay", "filter", str(HELI), "-s", "setpoint",
                               "-f", "mcs", "--connect", address, "-q"],
                              capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr
    assert {"/setpoint/setpoint", "/setpoint/mcs/q", "/setpoint/mcs/qd"} <= received_entities(saved)
    assert {p.name for p in tmp_path.iterdir()} == {saved.name, "receiver.log"}  # no file of ours


def test_spawn_starts_a_viewer_and_streams_with_the_blueprint(capsys, tmp_path, sdk_edge):
    code, _, err = cli_in_process(capsys, "filter", str(HELI), "-s", "setpoint", "-f", "mcs", "--spawn", "-q")
    assert code == 0, err
    assert sdk_edge["spawn"] == [{"connect": False}]
    assert sdk_edge["grpc"] == [None]  # the spawned viewer's default address
    (sinks, blueprint), = sdk_edge["sinks"]
    assert len(sinks) == 1 and blueprint is not None


def test_connect_without_address_uses_rerun_default_and_writes_the_file_too(capsys, tmp_path, sdk_edge):
    from mcs_replay.cli.common import DEFAULT_CONNECT
    from mcs_replay.io.rerun_writer import DEFAULT_CONNECT as WRITER_DEFAULT

    assert DEFAULT_CONNECT == WRITER_DEFAULT
    code, _, err = cli_in_process(capsys, "filter", str(HELI), "--connect", "-s", "setpoint", "-f", "mcs",
                                  "--rrd", str(tmp_path / "x.rrd"), "-q")
    assert code == 0, err
    assert sdk_edge["grpc"] == [DEFAULT_CONNECT] and sdk_edge["spawn"] == []
    (sinks, _), = sdk_edge["sinks"]
    assert len(sinks) == 2  # the file (a temporary one, renamed at the end) and the viewer
    code, _, err = cli_in_process(capsys, "replay", str(HELI), "-s", "setpoint", "--plant", "helicopter",
                                  "--connect", "localhost:9000", "-q")
    assert code == 0, err
    assert sdk_edge["grpc"][-1] == "localhost:9000"


def test_spawn_and_connect_together_refused(capsys, tmp_path):
    code, _, err = cli_in_process(capsys, "filter", str(HELI), "-s", "setpoint", "-f", "mcs", "--spawn",
                                  "--connect", "localhost:9000")
    assert_one_line_error(code, err, "--spawn or --connect")


# ---------------------------------------------------------------------------------------------------
# a picture without a viewer


@pytest.mark.parametrize("suffix, magic", [(".png", b"\x89PNG"), (".svg", b"<?xml"),
                                           (".html", b"<!DOCTYPE html>")])
def test_filter_plot(capsys, tmp_path, suffix, magic):
    pytest.importorskip("matplotlib")
    out = tmp_path / f"p{suffix}"
    code, _, err = cli_in_process(capsys, "filter", str(HELI), "-s", "setpoint", "-m", "angle", "-f", "mcs",
                                  "-f", "fd", "--plot", str(out))
    assert code == 0, err
    data = out.read_bytes()
    assert data.startswith(magic)
    if suffix != ".png":
        text = data.decode()
        assert "<svg" in text and "time since the log" in text and "setpoint [its unit]" in text


def test_replay_plot_and_bad_suffix(capsys, tmp_path, no_reading):
    code, _, err = cli_in_process(capsys, "replay", str(HELI), "-s", "setpoint", "--plant", "helicopter",
                                  "--plot", str(tmp_path / "p.jpg"))
    assert_one_line_error(code, err, "must end in .png or .svg or .html")
    assert no_reading == []


def test_replay_plot_draws_every_run(capsys, tmp_path):
    pytest.importorskip("matplotlib")
    out = tmp_path / "r.svg"
    code, _, err = cli_in_process(capsys, "replay", str(HELI), "-s", "setpoint", "-m", "angle", "--plant",
                                  "helicopter", "--plot", str(out))
    assert code == 0, err
    text = out.read_text()
    assert "angle [rad]" in text and "recorded" in text and "conventional" in text and "mcs" in text


def test_sweep_and_tune_check_their_outputs_before_reading(tmp_path, capsys, monkeypatch) -> None:
    """The preflight of the commands with several logs: a missing folder is refused before any log is read."""
    import mcs_replay.io.readers as readers
    from tests.conftest import assert_one_line_error, cli_in_process

    def never(*_a, **_k):
        raise AssertionError("a log was read")

    monkeypatch.setattr(readers, "read_signals", never)
    heli = Path(__file__).resolve().parents[1] / "samples" / "helicopter_telemetry.csv"
    code, _, err = cli_in_process(capsys, "sweep", str(heli), "-s", "setpoint", "-f", "mcs:ratio=0.1|0.2",
                                  "--table", str(tmp_path / "t.csv"),
                                  "--rrd", str(tmp_path / "nodir" / "s.rrd"))
    assert_one_line_error(code, err, "nodir")
    code, _, err = cli_in_process(capsys, "tune", str(heli), "-s", "setpoint", "--plant", "helicopter",
                                  "--params", "kp", "--json", str(tmp_path / "nodir" / "t.json"))
    assert_one_line_error(code, err, "nodir")
    assert not (tmp_path / "t.csv").exists()
