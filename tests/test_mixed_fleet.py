"""Mixed fleets (issue 14): one vehicle's logs in three formats, old and new PX4 topics, different rates.

The fleet is made from one real ULog of the shared data, the way a user gets it: the ULog itself, the folder
pyulog's ``ulog2csv`` writes of it, and an MCAP of it written by the project's own ULog -> MCAP conversion
(:func:`mcs_replay.io.ulog_mcap.ulog_source`) with the topics named as PX4's ROS 2 bridge names them
(``/fmu/out/vehicle_rates_setpoint``), so each format needs selectors of its own.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from mcs_replay.exceptions import SelectorError
from mcs_replay.signals import parse_signal_spec

from .conftest import REAL, assert_one_line_error, cli_in_process

ULOG_DIR = REAL / "ulog"
NEW = ULOG_DIR / "sample_px4_events.ulg"
"""A PX4 v1.12-era flight: vehicle_rates_setpoint and vehicle_angular_velocity, 50 Hz."""
needs_shared = pytest.mark.skipif(not NEW.exists(), reason="needs ../shared/data/real/ulog")

ROLL_SP = "roll=vehicle_rates_setpoint.roll|/fmu/out/vehicle_rates_setpoint.roll"
ROLL_RATE = "roll=vehicle_angular_velocity.xyz[0]|/fmu/out/vehicle_angular_velocity.xyz[0]"


def _ulog2csv(ulg: Path, out: Path, messages: str) -> Path:
    from pyulog.ulog2csv import convert_ulog2csv

    out.mkdir(parents=True)
    with contextlib.redirect_stdout(io.StringIO()):
        convert_ulog2csv(str(ulg), messages, str(out), ",", None, None)
    return out


def _ros2_mcap(ulg: Path, out: Path) -> Path:
    """The ULog as an MCAP by the project's conversion, its topics renamed as the ROS 2 bridge names them."""
    from mcs_replay.io.mcap_writer import write_augmented_mcap
    from mcs_replay.io.ulog_mcap import LOG_TOPIC, ulog_source

    source, records = ulog_source(ulg)
    keep = ("vehicle_rates_setpoint", "vehicle_angular_velocity")
    channels = [replace(c, topic=f"/fmu/out/{c.topic}") for c in source
                if c.topic in keep and c.topic != LOG_TOPIC]
    assert len(channels) == 2
    write_augmented_mcap(out, [], input_path=None, command_line=["test"], version="test",
                         extra_records=records, source_channels=channels)
    return out


@pytest.fixture(scope="module")
def fleet(tmp_path_factory) -> list[Path]:
    if not NEW.exists():
        pytest.skip("needs ../shared/data/real/ulog")
    d = tmp_path_factory.mktemp("fleet")
    folder = _ulog2csv(NEW, d / "csv", "vehicle_rates_setpoint,vehicle_angular_velocity")
    return [NEW, folder, _ros2_mcap(NEW, d / "flight.mcap")]


@pytest.fixture(scope="module")
def old_ulog(tmp_path_factory) -> Path:
    """The 2019 AUAV-X21 log: vehicle_attitude.rollspeed, no vehicle_angular_velocity (84 Hz setpoints)."""
    if not (ULOG_DIR / "sample.ulg.zip").exists():
        pytest.skip("needs ../shared/data/real/ulog")
    d = tmp_path_factory.mktemp("old")
    with zipfile.ZipFile(ULOG_DIR / "sample.ulg.zip") as z:
        z.extractall(d)
    return d / "sample.ulg"


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


# ---- the grammar -------------------------------------------------------------------------------------

def test_alternatives_parse_each_with_its_own_transform_and_scale():
    s = parse_signal_spec('roll=vehicle_attitude.rollspeed*2|roll("/a|b.q")|/x.y')
    assert s.name == "roll" and s.named
    assert [a.selector for a in s.alternatives] == ["vehicle_attitude.rollspeed", '"/a|b.q"', "/x.y"]
    assert [a.scale for a in s.alternatives] == [2.0, 1.0, 1.0]
    assert s.alternatives[1].transform is not None and s.alternatives[1].transform.value == "roll"
    assert (s.selector, s.scale) == ("vehicle_attitude.rollspeed", 2.0)  # the first is the spec's face
    unnamed = parse_signal_spec("vehicle_rates_setpoint.roll|/fmu/out/vehicle_rates_setpoint.roll")
    assert {a.name for a in unnamed.alternatives} == {"vehicle_rates_setpoint_roll"}
    assert parse_signal_spec("a.b").alternatives == ()
    for bad, why in (("roll=a||b", "alternative 2 of 3 is empty"), ("roll=a|", "alternative 2 of 2 is empty"),
                     ("roll=a|a", "given twice")):
        with pytest.raises(SelectorError, match=why):
            parse_signal_spec(bad)


# ---- one vehicle, three formats, one command ------------------------------------------------------------

@needs_shared
def test_a_ulog_its_ulog2csv_folder_and_a_ros2_mcap_sweep_in_one_command(fleet, capsys, tmp_path):
    table = tmp_path / "t.csv"
    summary = tmp_path / "s.csv"
    code, out, err = cli_in_process(capsys, "sweep", *map(str, fleet), "-s", ROLL_SP, "-m", ROLL_RATE,
                                    "-f", "mcs:h=0.1|0.3", "-f", "fd:tau=0.02", "--table", str(table),
                                    "--summary", str(summary), "--jobs", "1", "--baseline", "none")
    assert code == 0, err
    rows = _rows(table)
    by_log: dict[str, dict[str, str]] = {}
    for r in rows:
        by_log.setdefault(r["log"], json.loads(r["selectors"]))
    ulg, folder, mcap = (str(p) for p in fleet)
    assert by_log[ulg] == by_log[folder] == {"roll": "vehicle_rates_setpoint.roll",
                                             "roll/measured": "vehicle_angular_velocity.xyz[0]"}
    assert by_log[mcap] == {"roll": "/fmu/out/vehicle_rates_setpoint.roll",
                            "roll/measured": "/fmu/out/vehicle_angular_velocity.xyz[0]"}
    # what each log read is said on the terminal, per log
    assert f"{mcap}: roll: read /fmu/out/vehicle_rates_setpoint.roll (alternative 2 of 2)" in err
    assert f"{ulg}: roll: read vehicle_rates_setpoint.roll (alternative 1 of 2)" in err
    # the same flight in three formats: the same rate and the same numbers (the folder and the MCAP start at
    # the first message, the ULog at its header, so the ticks may sit apart by part of one period)
    assert {r["rate_hz"] for r in rows} == {rows[0]["rate_hz"]}
    assert float(rows[0]["h0_s"]) == pytest.approx(0.02)
    for setting in ("mcs[h=0.1]", "mcs[h=0.3]", "fd[tau=0.02]"):
        v = np.array([float(r["rms_qd"]) for r in rows if r["setting"] == setting])
        assert v.shape == (3,) and np.all(np.isfinite(v)) and v.min() > 0
        np.testing.assert_allclose(v, v[0], rtol=0.02)
    agg = {r["setting"]: r for r in _rows(summary)}
    assert set(agg) == {"mcs[h=0.1]", "mcs[h=0.3]", "fd[tau=0.02]"}
    assert {r["n_logs"] for r in agg.values()} == {"3"}
    assert "best setting per metric — roll, 3 settings, 3 logs" in out


@needs_shared
def test_session_logs_give_each_format_its_own_selectors(fleet, capsys, tmp_path):
    ulg, folder, mcap = fleet
    session = tmp_path / "fleet.toml"
    session.write_text(f"""
setpoint = ["roll=vehicle_rates_setpoint.roll"]
measured = ["roll=vehicle_angular_velocity.xyz[0]"]
filter = ["mcs:h=0.1|0.3"]
baseline = "none"

[[logs]]
path = {json.dumps(str(ulg))}

[[logs]]
path = {json.dumps(str(folder))}

[[logs]]
path = {json.dumps(str(mcap))}
setpoint = ["roll=/fmu/out/vehicle_rates_setpoint.roll"]
measured = [{{name = "roll", selector = "/fmu/out/vehicle_angular_velocity.xyz[0]"}}]
""")
    table = tmp_path / "t.csv"
    code, out, err = cli_in_process(capsys, "sweep", "--config", str(session), "--table", str(table), "-q")
    assert code == 0, err
    rows = _rows(table)
    assert [r["log"] for r in rows if r["setting"] == "mcs[h=0.1]"] == [str(ulg), str(folder), str(mcap)]
    v = np.array([float(r["rms_error"]) for r in rows if r["setting"] == "mcs[h=0.3]"])
    np.testing.assert_allclose(v, v[0], rtol=0.02)
    assert "3 settings" not in out and "2 settings, 3 logs" in out


@needs_shared
def test_no_alternative_in_a_log_is_one_line_naming_the_log_and_every_alternative(fleet, capsys, tmp_path):
    ulg, _, mcap = fleet
    code, _, err = cli_in_process(capsys, "sweep", str(ulg), str(mcap), "-s", ROLL_SP, "-m",
                                  "roll=vehicle_angular_velocity.xyz[0]|/fmu/in/vehicle_angular_velocity.xyz[0]",
                                  "-f", "mcs:h=0.1", "--table", str(tmp_path / "t.csv"), "-q", "--jobs", "1")
    line = assert_one_line_error(code, err, str(mcap), "signal roll",
                                 "none of the 2 alternatives is in the log",
                                 "vehicle_angular_velocity.xyz[0] (",
                                 "/fmu/in/vehicle_angular_velocity.xyz[0] (")
    assert "/fmu/out/vehicle_angular_velocity" in line  # the reader's reason names the topics it has
    assert not (tmp_path / "t.csv").exists()


# ---- old and new PX4 topics; logs of different rates -------------------------------------------------

@needs_shared
def test_old_and_new_ulogs_read_the_body_rate_each_has(old_ulog, capsys, tmp_path):
    from mcs_replay.io.readers import read_signals

    spec = parse_signal_spec("roll=vehicle_angular_velocity.xyz[0]|vehicle_attitude.rollspeed")
    old, new = read_signals(old_ulog, [spec]), read_signals(NEW, [spec])
    assert old.selectors() == ["vehicle_attitude.rollspeed"]
    assert new.selectors() == ["vehicle_angular_velocity.xyz[0]"]
    assert any("not in the log: vehicle_angular_velocity.xyz[0] (no topic" in n for n in old.notes)
    # the body rate as read is the log's: the old log's rollspeed equals the field pyulog gives
    from pyulog import ULog

    att = next(d for d in ULog(str(old_ulog), ["vehicle_attitude"]).data_list if d.name == "vehicle_attitude")
    np.testing.assert_array_equal(old.signals[0].values, att.data["rollspeed"].astype(np.float64))

    table, summary = tmp_path / "t.csv", tmp_path / "s.csv"
    code, out, err = cli_in_process(capsys, "sweep", str(old_ulog), str(NEW),
                                    "-s", "roll=vehicle_rates_setpoint.roll",
                                    "-m", "roll=vehicle_angular_velocity.xyz[0]|vehicle_attitude.rollspeed",
                                    "-f", "mcs:ratio=0.1", "-f", "mcs:h=0.2", "-f", "sg:span=0.2",
                                    "-f", "sg:window=11", "--table", str(table), "--summary", str(summary),
                                    "--rrd", str(tmp_path / "fleet.rrd"), "--jobs", "1", "--baseline", "none")
    assert code == 0, err
    rows = _rows(table)
    rates = {r["log"]: float(r["rate_hz"]) for r in rows}
    assert rates[str(old_ulog)] != rates[str(NEW)]  # 84 Hz and 50 Hz
    for r in rows:
        assert float(r["h0_s"]) == pytest.approx(1.0 / float(r["rate_hz"]))
    sel = {r["log"]: json.loads(r["selectors"])["roll/measured"] for r in rows}
    assert sel == {str(old_ulog): "vehicle_attitude.rollspeed", str(NEW): "vehicle_angular_velocity.xyz[0]"}
    # the same filter in seconds on both logs is aggregated; one given per tick is not, and says why
    agg = {r["setting"]: r for r in _rows(summary)}
    assert set(agg) == {"mcs[h=0.2]", "sg[span=0.2]"} and {r["n_logs"] for r in agg.values()} == {"2"}
    assert {r["setting"] for r in rows} == {"mcs[ratio=0.1]", "mcs[h=0.2]", "sg[span=0.2]", "sg[window=11]"}
    assert "the logs' tick rates differ: sample.ulg" in err
    assert "sample_px4_events.ulg 50 Hz (h0 = 20 ms)" in err
    assert "not aggregated over the logs (2 settings" in err and "mcs[ratio=0.1], sg[window=11]" in err
    assert "h = h0/ratio is 0.2 s at 50 Hz" in err
    assert "mcs[ratio=0.1]" not in out  # never ranked
    assert (tmp_path / "fleet.rrd").stat().st_size > 0  # its metric panels leave the two out


def test_per_tick_settings_are_those_whose_meaning_depends_on_the_tick():
    from mcs_replay.jobs.sweep_grid import per_tick_settings
    from mcs_replay.spec import parse_filter_spec

    specs = [(t, parse_filter_spec(t)) for t in ("mcs", "mcs:ratio=0.1", "mcs:h=0.2", "fd:tau=0.02", "bd",
                                                 "sg", "sg:span=0.2", "cf2:wn=20", "levant:L=100")]
    assert per_tick_settings(specs, [50.0, 50.0]) == {}
    out = per_tick_settings(specs, [50.0, 100.0, 50.0])
    assert set(out) == {"mcs", "mcs:ratio=0.1", "sg"}
    assert "ratio (default)" in out["mcs"] and "window (default)" in out["sg"]
    assert "h = h0/ratio is 0.2 s at 50 Hz, 0.1 s at 100 Hz" in out["mcs:ratio=0.1"]


def test_sg_span_is_the_window_in_seconds():
    from mcs_replay.exceptions import FilterParameterError
    from mcs_replay.filters import sg, sg_reference

    x = np.cumsum(np.random.default_rng(0).normal(size=300))
    for h0 in (0.01, 0.02, 0.005):
        by_span = sg(x, h0, span=0.2)
        by_window = sg(x, h0, window=round(0.2 / h0) + 1)
        np.testing.assert_array_equal(by_span.qd, by_window.qd)
        np.testing.assert_allclose(sg_reference(x, h0, span=0.2).qd, by_span.qd, rtol=1e-9, atol=1e-9)
    with pytest.raises(FilterParameterError, match="either window"):
        sg(x, 0.01, window=5, span=0.2)
    with pytest.raises(FilterParameterError, match="span must be"):
        sg(x, 0.01, span=-1.0)


# ---- [[logs]] in session files --------------------------------------------------------------------

def test_readme_fleet_session_loads(tmp_path):
    import re

    from mcs_replay.cli.session import load_session

    from .conftest import REPO

    block = next(b for b in re.findall(r"```toml\n(.*?)```", (REPO / "README.md").read_text(), flags=re.S)
                 if "[[logs]]" in b)
    path = tmp_path / "fleet.toml"
    path.write_text(block)
    s = load_session(path)
    assert [e.path for e in s.logs] == [tmp_path / "flights/2024-05-01.ulg", tmp_path / "flights/2024-05-02",
                                        tmp_path / "flights/2024-05-03.mcap", tmp_path / "bench/rig.csv"]
    assert s.logs[0].options == {}
    assert s.logs[2].options["setpoint"] == ("roll=/fmu/out/vehicle_rates_setpoint.roll",)
    assert s.logs[3].options == {"time-column": "t_us", "time-unit": "us",
                                 "setpoint": ("roll=roll_rate_sp [rad/s]",),
                                 "measured": ("roll=gyro_x [rad/s]",)}
    assert "logs" not in s.options()  # not an option: the logs when the command line names none


@pytest.mark.parametrize(("text", "fragments"), [
    ('[[logs]]\nsetpoint = ["a"]\n', ("key 'logs[0]'", "needs path")),
    ('[[logs]]\npath = "a.ulg"\nrate = 50\n', ("key 'logs[0].rate'", "unknown key of a log", "time-column")),
    ('[[logs]]\npath = "a.ulg"\ntime-unit = "min"\n', ("key 'logs[0].time-unit'", "unknown unit 'min'")),
    ('logs = "a.ulg"\n', ("key 'logs'", "expected [[logs]] tables")),
])
def test_bad_logs_tables_are_one_line_naming_the_key(tmp_path, capsys, text, fragments):
    session = tmp_path / "s.toml"
    session.write_text(text)
    code, _, err = cli_in_process(capsys, "sweep", "--config", str(session), "-s", "x", "-f", "mcs")
    assert_one_line_error(code, err, str(session), *fragments)


def test_a_logs_setpoints_must_be_named_as_the_commands(tmp_path, capsys):
    from .conftest import SAMPLES

    session = tmp_path / "s.toml"
    heli = json.dumps(str(SAMPLES / "helicopter_telemetry.csv"))
    session.write_text(f'setpoint = ["setpoint"]\n[[logs]]\npath = {heli}\nsetpoint = ["angle"]\n')
    code, _, err = cli_in_process(capsys, "sweep", "--config", str(session), "-f", "mcs:h=0.1", "-q")
    assert_one_line_error(code, err, "logs[0].setpoint", "must be named as the command's (setpoint)")


def test_export_of_sg_span_is_the_window_it_stands_for(capsys):
    code, by_span, err = cli_in_process(capsys, "export", "sg:span=0.05", "--rate", "100", "--lang", "c")
    assert code == 0, err
    code, by_window, err = cli_in_process(capsys, "export", "sg:window=6", "--rate", "100", "--lang", "c")
    assert code == 0, err
    assert "to the last 6 samples" in by_span
    body = [ln for ln in by_span.splitlines() if not ln.lstrip().startswith(("*", "/*", "//"))]
    assert body == [ln for ln in by_window.splitlines() if not ln.lstrip().startswith(("*", "/*", "//"))]


@needs_shared
def test_tune_takes_its_logs_and_their_own_measured_states_from_logs_tables(old_ulog, capsys, tmp_path):
    session = tmp_path / "tune.toml"
    session.write_text(f"""
setpoint = ["roll_rate=vehicle_rates_setpoint.roll"]
measured = ["roll_rate=vehicle_angular_velocity.xyz[0]"]
plant = "quadrotor"
mode = "rate"
run = ["mcs"]
params = "h"
bounds = "h=0.02:0.5"

[[logs]]
path = {json.dumps(str(NEW))}
[[logs]]
path = {json.dumps(str(old_ulog))}
measured = ["roll_rate=vehicle_attitude.rollspeed"]
""")
    small = ("--budget", "4", "--particles", "2", "--end", "10", "-q")
    code, out, err = cli_in_process(capsys, "tune", "--config", str(session), *small)
    assert code == 0, err
    assert "--run 'mcs:h=" in out and "istae of the recorded response" in out
    # without its own measured state the old log has no vehicle_angular_velocity: one line naming it
    own = 'measured = ["roll_rate=vehicle_attitude.rollspeed"]\n'
    session.write_text(session.read_text().replace(own, ""))
    code, _, err = cli_in_process(capsys, "tune", "--config", str(session), *small)
    assert_one_line_error(code, err, str(old_ulog), "vehicle_angular_velocity")


# ---- how alternatives are chosen, on a small CSV ------------------------------------------------------

@pytest.fixture
def small_csv(tmp_path) -> Path:
    path = tmp_path / "log.csv"
    path.write_text("t,a,c\n" + "".join(f"{k * 0.01},{k},{2 * k}\n" for k in range(20)))
    return path


def test_alternatives_choose_per_spec_and_say_why(small_csv):
    from mcs_replay.io.readers import read_signals

    specs = [parse_signal_spec("x=b|a*2"), parse_signal_spec("y=c|d")]  # the first misses b, the second has c
    log = read_signals(small_csv, specs)
    assert log.selectors() == ["a", "c"] and [s.scale for s in log.specs] == [2.0, 1.0]
    np.testing.assert_array_equal(log.signals[0].values, 2.0 * np.arange(20))
    np.testing.assert_array_equal(log.signals[1].values, 2.0 * np.arange(20))
    said = "x: read a*2 (alternative 2 of 2); not in the log: b (no column 'b'"
    assert any(n.startswith(said) for n in log.notes)
    assert "y: read c (alternative 1 of 2)" in log.notes
    one = read_signals(small_csv, [parse_signal_spec("x=b|e|a"), parse_signal_spec("c")])  # one spec of them
    assert one.selectors() == ["a", "c"]
    assert any("x: read a (alternative 3 of 3); not in the log: b (" in n and "; e (" in n for n in one.notes)


def test_an_error_of_another_signal_is_told_of_that_signal(small_csv):
    from mcs_replay.io.readers import read_signals

    with pytest.raises(SelectorError) as e:
        read_signals(small_csv, [parse_signal_spec("x=b|a"), parse_signal_spec("y=zz")])
    assert "zz" in str(e.value) and "alternatives" not in str(e.value)
    none = r"signal x: none of the 2 alternatives is in the log: b \(.*\); e \("
    with pytest.raises(SelectorError, match=none):
        read_signals(small_csv, [parse_signal_spec("x=b|e"), parse_signal_spec("y=c")])
