"""Step detection wired through the jobs and the CLI (issue 13, item 2), and the window and time columns.

- ``replay`` prints an undefined metric as ``undefined`` with its reason under the table and the step
  thresholds used; ``--steps`` (and the session key ``steps``) set them; the table's ``undefined`` is JSON.
- ``sweep`` and ``tune`` measure every run on the steps found once per setpoint, as ``replay`` does, so
  they give replay's numbers; a NaN not applicable on a log is left out of a sweep's aggregate.
- ``filter`` shows a missing step as ``— (no step)`` with the reason; ``info`` of a CSV without a time
  column proposes candidates; ``--skip-bad`` skips PX4's all-zero quaternion in a ROS 2 MCAP.
- ``--start/--end`` count from the log's start in every job, and the CSV outputs carry ``t_s`` (s since
  the log's start) beside the log's own clock.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mcs_replay.exceptions import InputError
from mcs_replay.io import ReadOptions
from mcs_replay.io.readers import read_signals
from mcs_replay.jobs.sweep import aggregate_rows
from mcs_replay.metrics import METRICS, Metric, StepDetection
from mcs_replay.signals import parse_signal_spec

from .conftest import assert_one_line_error, cli_in_process
from .logs import T0, ros2_writer

ROOT = Path(__file__).resolve().parents[1]
HELI = ROOT / "samples" / "helicopter_telemetry.csv"
PX4 = ROOT / "samples" / "px4_manual_flight.ulg"
EVENTS = ROOT / "samples" / "px4_takeoff_sitl.ulg"  # = ../shared's sample_px4_events.ulg (PX4/pyulog, BSD-3)
STEP_KEYS = ("overshoot_pct", "rise_time_s", "settling_time_s")


def cli(capsys: pytest.CaptureFixture, *args: str) -> tuple[int, str, str]:
    return cli_in_process(capsys, *args)


# --------------------------------------------------------------------------------------------------
# replay: undefined cells, their reasons, --steps, the table
# --------------------------------------------------------------------------------------------------

def test_replay_prints_undefined_with_reasons_and_the_thresholds(capsys, tmp_path: Path) -> None:
    table = tmp_path / "m.csv"
    code, out, err = cli(capsys, "replay", str(HELI), "-s", "setpoint", "-m", "angle",
                         "--plant", "helicopter", "-q", "--table", str(table))
    assert code == 0, err
    settling = next(line for line in out.splitlines() if line.startswith("│ settling_time_s"))
    assert settling.count("undefined") == 3 and "—" not in settling
    effort = next(line for line in out.splitlines() if line.startswith("│ effort_rms"))
    assert effort.rstrip(" │").endswith("undefined")  # the recorded response has no command
    assert "settling_time_s undefined for conventional, mcs, recorded: step 1 of 4" in out
    assert "effort_rms undefined for recorded: no command given" in out
    diverged = next(line for line in out.splitlines() if line.startswith("│ diverged"))
    assert diverged.split("│")[2:5] == [c for c in diverged.split("│")[2:5] if c.strip() == "no"]
    assert out.rstrip().splitlines()[-1] == StepDetection().describe()
    rows = pd.read_csv(table)
    for text in rows["undefined"]:
        json.loads(text)  # JSON, not a Python dict's repr
    rec = rows[rows["run"] == "recorded"].iloc[0]
    assert json.loads(rec["undefined"])["effort_rms"] == "no command given"


def test_replay_steps_option_sets_the_thresholds(capsys, tmp_path: Path) -> None:
    """The helicopter's setpoint holds each level 2.45 s: asking for 5 s holds leaves it without steps."""
    table = tmp_path / "m.csv"
    code, out, err = cli(capsys, "replay", str(HELI), "-s", "setpoint", "-m", "angle",
                         "--plant", "helicopter", "-q", "--steps", "min_hold_s=5,hold_band=0.05",
                         "--table", str(table))
    assert code == 0, err
    rows = pd.read_csv(table)
    assert (rows["n_steps"] == 0).all() and rows["overshoot_pct"].isna().all()
    for text in rows["undefined"]:
        assert "no step in the setpoint" in json.loads(text)["overshoot_pct"]
    assert StepDetection(min_hold_s=5, hold_band=0.05).describe() in out
    assert "overshoot_pct undefined for conventional, mcs, recorded: no step in the setpoint" in out
    code, _o, err = cli(capsys, "replay", str(HELI), "-s", "setpoint", "--plant", "helicopter", "-q",
                        "--steps", "min_hold=5")
    assert_one_line_error(code, err, "min_hold=5", "min_hold_s")


def test_steps_in_a_session_file(capsys, tmp_path: Path) -> None:
    session = tmp_path / "s.toml"
    session.write_text('setpoint = ["setpoint"]\nmeasured = ["angle"]\nplant = "helicopter"\n'
                       "[steps]\nmin_hold_s = 5\n")
    table = tmp_path / "m.csv"
    code, out, err = cli(capsys, "replay", str(HELI), "--config", str(session), "-q", "--table", str(table))
    assert code == 0, err
    assert (pd.read_csv(table)["n_steps"] == 0).all()
    assert StepDetection(min_hold_s=5).describe() in out
    session.write_text('setpoint = ["setpoint"]\nplant = "helicopter"\nsteps = "min_hold_s=-1"\n')
    code, _o, err = cli(capsys, "replay", str(HELI), "--config", str(session), "-q")
    assert_one_line_error(code, err, "s.toml", "steps", "min_hold_s")


def test_replay_mcap_records_the_thresholds(capsys, tmp_path: Path) -> None:
    from mcap.reader import make_reader

    out_mcap = tmp_path / "r.mcap"
    code, _o, err = cli(capsys, "replay", str(HELI), "-s", "setpoint", "--plant", "helicopter", "-q",
                        "--end", "3", "--steps", "min_hold_s=0.4", "-o", str(out_mcap))
    assert code == 0, err
    with out_mcap.open("rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    det = json.loads(meta["mcs_replay.metrics"]["step_detection"])
    assert det == {"hold_band": 0.02, "max_rise_s": 0.2, "min_amplitude": 0.1, "min_amplitude_abs": 1e-06,
                   "min_hold_s": 0.4}


# --------------------------------------------------------------------------------------------------
# sweep and tune score as replay does
# --------------------------------------------------------------------------------------------------

def _replay(log: Path, setpoints: list[str], plant: str, **kw):
    from mcs_replay.jobs.replay import ReplayJob, run_replay_job

    return run_replay_job(ReplayJob(log=log, setpoints=[parse_signal_spec(s) for s in setpoints],
                                    plant=plant, runs=["mcs"], **kw))


@pytest.mark.parametrize("case", ["heli", "px4"])
def test_sweep_scores_a_run_as_replay_does(case: str) -> None:
    """One setting, one log: the sweep's row equals replay's (the same steps: found from the setpoint
    alone; before, the sweep found them with the response's first value as a level before tick 0)."""
    from mcs_replay.jobs.sweep import SweepJob, run_sweep_job

    if case == "heli":
        log, sps, plant, kw = HELI, ["setpoint"], "helicopter", {}
    else:  # a real PX4 flight: its 20 Hz attitude setpoint is a staircase
        log, sps, plant, kw = PX4, ["roll=roll(vehicle_attitude_setpoint.q_d)"], "quadrotor", \
            {"setpoint_mode": "attitude"}
    rep = _replay(log, sps, plant, **kw)
    sweep = run_sweep_job(SweepJob(logs=[log], setpoints=[parse_signal_spec(s) for s in sps], grids=["mcs"],
                                   plant=plant, baseline="none", **kw))
    (want,) = [r for r in rep.rows if r["run"] == "mcs"]
    (got,) = sweep.rows
    for m in METRICS:
        a, b = want[m.name], got[m.name]
        assert (math.isnan(a) and math.isnan(b)) or a == b, m.name
    assert json.loads(got["undefined"]) == want["undefined"]
    na = set(got["not_applicable"].split(",")) - {""}
    assert na <= set(want["undefined"])
    if case == "px4":
        assert want["n_steps"] == 0 and set(STEP_KEYS) <= na


def test_sweep_leaves_out_a_not_applicable_nan() -> None:
    m = [Metric("m", "-", "", True)]
    rows = [{"setting": "a", "axis": "x", "log": "1", "m": float("nan"), "not_applicable": "m",
             "undefined": json.dumps({"m": "no step in the setpoint"})},
            {"setting": "a", "axis": "x", "log": "2", "m": 2.0, "not_applicable": "", "undefined": "{}"},
            {"setting": "b", "axis": "x", "log": "1", "m": float("nan"), "not_applicable": "",
             "undefined": json.dumps({"m": "did not settle"})},
            {"setting": "b", "axis": "x", "log": "2", "m": 1.0, "not_applicable": "", "undefined": "{}"},
            {"setting": "c", "axis": "x", "log": "1", "m": float("nan"), "not_applicable": "m",
             "undefined": json.dumps({"m": "no step in the setpoint"})},
            {"setting": "c", "axis": "x", "log": "2", "m": float("nan"), "not_applicable": "m",
             "undefined": json.dumps({"m": "no step in the setpoint"})}]
    agg = {a["setting"]: a for a in aggregate_rows(rows, m)}
    assert (agg["a"]["m_mean"], agg["a"]["m_median"], agg["a"]["m_worst"]) == (2.0, 2.0, 2.0)
    # the run's NaN: left out of the summaries (never an infinite mean), counted; the ranking puts b last
    assert (agg["b"]["m_mean"], agg["b"]["m_worst"], agg["b"]["m_n_undefined"]) == (1.0, 1.0, 1)
    assert agg["a"]["m_n_undefined"] == 0 and agg["c"]["m_n_undefined"] == 0  # not applicable: not counted
    assert math.isnan(agg["c"]["m_mean"]) and math.isnan(agg["c"]["m_worst"])
    assert "no step in the setpoint" in json.loads(agg["c"]["undefined"])["m"]
    assert json.loads(agg["a"]["undefined"]) == {}
    assert "not_applicable" not in agg["a"]


def test_sweep_prints_undefined_with_its_reason(capsys) -> None:
    code, out, err = cli(capsys, "sweep", str(PX4), "-s", "roll=roll(vehicle_attitude_setpoint.q_d)",
                         "--plant", "quadrotor", "--mode", "attitude", "-f", "mcs:ratio=0.03|0.06", "-q")
    assert code == 0, err
    line = next(x for x in out.splitlines() if x.startswith("│ overshoot_pct"))
    assert "undefined for every setting" in line
    # this flight's roll attitude setpoint spans 3e-8 rad: quiet, left out of the aggregates, said so
    assert f"left out of the aggregates: {PX4} roll: the setpoint is quiet (range" in out
    assert "overshoot_pct undefined: the setpoint is quiet on every log" in out
    assert out.rstrip().splitlines()[-1] == StepDetection().describe()


def test_tune_scores_candidates_and_the_recording_as_replay_does() -> None:
    from mcs_replay.jobs.tune import TuneJob, _Evaluation, _read_log, _recorded_value, _simulate
    from mcs_replay.sim import CompareMode, Noise
    from mcs_replay.sim.registry import build_runs, get_plant, load_plant_params

    plant = get_plant("helicopter")
    params = load_plant_params(plant, None)
    sps, ms = [parse_signal_spec("setpoint")], [parse_signal_spec("angle")]
    det = StepDetection(min_hold_s=2.0, hold_band=0.05)  # another threshold than the default: both use it
    rep = _replay(HELI, ["setpoint"], "helicopter", measured=ms, step_detection=det)
    job = TuneJob(logs=[HELI], setpoints=sps, measured=ms, plant="helicopter", params=["kp"],
                  step_detection=det)
    ld = _read_log(HELI, job, plant, "")
    (mcs,) = [r for r in rep.rows if r["run"] == "mcs"]
    (rec,) = [r for r in rep.rows if r["run"] == "recorded"]
    for metric in ("overshoot_pct", "rise_time_s", "istae"):
        ev = _Evaluation("helicopter", (ld,), metric, params, CompareMode.FAIR, "", Noise())
        values, _ = _simulate(ev, plant, build_runs(plant, ["mcs"]))
        assert values[0, 0] == mcs[metric], metric
        assert _recorded_value([ld], metric, plant) == rec[metric], metric


def test_tune_refuses_a_step_metric_without_steps_saying_why(capsys) -> None:
    code, _o, err = cli(capsys, "tune", str(HELI), "-s", "setpoint", "--plant", "helicopter",
                        "--params", "kp", "--metric", "overshoot_pct", "--steps", "min_hold_s=5",
                        "--budget", "2",
                        "--particles", "2", "-q")
    assert_one_line_error(code, err, "overshoot_pct needs steps", "held for 5 s")


# --------------------------------------------------------------------------------------------------
# filter and info
# --------------------------------------------------------------------------------------------------

def test_filter_shows_no_step_with_the_reason(capsys, tmp_path: Path) -> None:
    code, out, err = cli(capsys, "filter", str(PX4), "-s", "roll=roll(vehicle_attitude_setpoint.q_d)",
                         "-f", "mcs", "-q", "-o", str(tmp_path / "o.csv"))
    assert code == 0, err
    row = next(x for x in out.splitlines() if x.startswith("│ roll"))
    assert "— (no step)" in row
    assert "overshoot undefined for roll: no step in the setpoint: " in out


def test_info_of_a_csv_without_time_column_proposes_candidates(capsys, tmp_path: Path) -> None:
    log = tmp_path / "mocap.csv"
    log.write_text("Current time [s],Roll [rad]\n" + "".join(f"{i / 100},{i / 1000}\n" for i in range(50)))
    code, out, err = cli(capsys, "info", str(log))
    assert code == 0, err
    assert "time column None" not in out
    assert "no time column (give --time-column; candidates: 'Current time [s]')" in out


# --------------------------------------------------------------------------------------------------
# PX4's all-zero quaternion in a ROS 2 MCAP
# --------------------------------------------------------------------------------------------------

VEHICLE_ATTITUDE = "uint64 timestamp\nuint64 timestamp_sample\nfloat32[4] q\n"


def test_skip_bad_skips_px4_zero_quaternion_in_ros2(tmp_path: Path) -> None:
    log = tmp_path / "px4.mcap"
    with ros2_writer(log) as w:
        schema = w.register_msgdef("px4_msgs/msg/VehicleAttitude", VEHICLE_ATTITUDE)
        for i in range(100):
            q = [0.0, 0.0, 0.0, 0.0] if i in (10, 11, 40) else [1.0, 0.0, 0.0, 0.0]
            w.write_message("/fmu/out/vehicle_attitude", schema,
                            {"timestamp": i * 10_000, "timestamp_sample": i * 10_000, "q": q},
                            log_time=T0 + i * 10_000_000)
    spec = [parse_signal_spec("roll=roll(/fmu/out/vehicle_attitude.q)")]
    with pytest.raises(InputError, match="norm 0"):
        read_signals(log, spec)
    got = read_signals(log, spec, ReadOptions(skip_bad=True))
    assert len(got.signals[0]) == 97 and np.all(got.signals[0].values == 0.0)
    assert T0 + 10 * 10_000_000 not in got.signals[0].t_ns
    assert any("3 " in n and "--skip-bad" in n for n in got.notes)


# --------------------------------------------------------------------------------------------------
# --start/--end from the log's start, in every job; the CSV outputs' times
# --------------------------------------------------------------------------------------------------

EPOCH_NS = 1_700_000_000_000_000_000


def _epoch_csv(tmp_path: Path) -> Path:
    """A helicopter log whose first record is at Unix time 1.7e9 s: steps of the setpoint every 2 s."""
    t = np.arange(0, 2000) * 0.005
    sp = 0.2 + 0.2 * ((t // 2) % 2)
    angle = sp - 0.05 * np.exp(-(t % 2) / 0.2)
    u = np.clip(sp * 2, -1, 1)
    log = tmp_path / "epoch.csv"
    log.write_text("t,setpoint,angle,u\n" + "".join(
        f"{1_700_000_000 + k * 0.005:.3f},{a},{b},{c}\n"
        for k, (a, b, c) in enumerate(zip(sp, angle, u, strict=True))))
    return log


def _grid_of(monkeypatch: pytest.MonkeyPatch, module: object) -> list:
    """Record the grids ``module.sample_log`` gives its job."""
    from mcs_replay.jobs import sampling

    grids: list = []

    def spy(*a, **k):
        s = sampling.sample_log(*a, **k)
        grids.append(s.grid)
        return s

    monkeypatch.setattr(module, "sample_log", spy)
    return grids


def _check_window(grid, start: float, end: float) -> None:
    t = (np.asarray(grid.t_ns) - grid.origin_ns) / 1e9
    assert start <= t[0] < start + 2 * grid.h0 and end - 2 * grid.h0 < t[-1] <= end
    assert grid.origin_ns >= EPOCH_NS or grid.origin_ns > 1e18  # the log's clock, not 0


def test_every_job_windows_from_the_log_start(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from mcs_replay.jobs import filter as filter_job
    from mcs_replay.jobs import fit, replay, sweep, tune
    from mcs_replay.spec import parse_filter_specs
    from mcs_replay.ticks import Window

    log = _epoch_csv(tmp_path)
    win = Window(start_s=3.0, end_s=7.0)
    sp, m, u = (parse_signal_spec(s) for s in ("setpoint", "angle", "u"))

    grids = _grid_of(monkeypatch, filter_job)
    fjob = filter_job.FilterJob(log=log, setpoints=[sp], window=win, filters=parse_filter_specs(["mcs"]),
                                out=tmp_path / "f.csv")
    filter_job.run_filter_job(fjob)
    _check_window(grids[-1], 3.0, 7.0)
    got = pd.read_csv(tmp_path / "f.csv", dtype={"log_time_ns": np.int64})
    assert got["t_s"].iloc[0] == pytest.approx(3.0, abs=0.006) and got["t_s"].iloc[-1] <= 7.0
    assert (got["log_time_ns"] - EPOCH_NS == np.round(got["t_s"] * 1e9).astype(np.int64)).all()
    assert got["t"].iloc[0] == pytest.approx(1_700_000_003.0, abs=0.006)

    grids = _grid_of(monkeypatch, replay)
    rep = replay.run_replay_job(replay.ReplayJob(log=log, setpoints=[sp], measured=[m], plant="helicopter",
                                                 window=win, table=tmp_path / "r.csv"))
    _check_window(grids[-1], 3.0, 7.0)
    table = pd.read_csv(tmp_path / "r.csv")
    assert np.allclose(table["window_start_s"], 3.0, atol=0.006)
    assert (table["window_end_s"] <= 7.0).all()
    assert table["window_start_log_time_ns"].iloc[0] == grids[-1].t_ns[0]
    assert rep.rows[0]["n_steps"] == 2  # the steps at 4 s and 6 s

    grids = _grid_of(monkeypatch, sweep)
    srep = sweep.run_sweep_job(sweep.SweepJob(logs=[log], setpoints=[sp], grids=["mcs"], plant="helicopter",
                                              window=win))
    _check_window(grids[-1], 3.0, 7.0)
    assert srep.rows[0]["window_start_s"] == pytest.approx(3.0, abs=0.006)

    grids = _grid_of(monkeypatch, tune)
    tune._read_log(log, tune.TuneJob(logs=[log], setpoints=[sp], plant="helicopter", params=["kp"],
                                     window=win), __import__("mcs_replay.sim.registry").sim.registry
                   .get_plant("helicopter"), "")
    _check_window(grids[-1], 3.0, 7.0)

    grids = _grid_of(monkeypatch, fit)
    try:
        fit.run_fit_job(fit.FitJob(log=log, measured=m, command=u, window=win, params=["b0"]))
    except Exception:  # a poor fit of this toy log may be refused; the grid is what is checked
        pass
    _check_window(grids[-1], 3.0, 7.0)


def test_window_on_a_px4_log_with_unix_epoch_times(capsys, tmp_path: Path) -> None:
    """sample_px4_events.ulg: PX4 stamps in Unix-epoch µs; --start 10 --end 12 is 10-12 s into the log."""
    out = tmp_path / "f.csv"
    code, _o, err = cli(capsys, "filter", str(EVENTS), "-s", "roll=vehicle_rates_setpoint.roll", "-f", "mcs",
                        "--start", "10", "--end", "12", "-q", "-o", str(out))
    assert code == 0, err
    got = pd.read_csv(out, dtype={"log_time_ns": np.int64})
    assert 10.0 <= got["t_s"].iloc[0] < 10.05 and 11.95 < got["t_s"].iloc[-1] <= 12.0
    assert got["t"].iloc[0] > 1.7e9
    table = tmp_path / "r.csv"
    code, _o, err = cli(capsys, "replay", str(EVENTS), "-s", "roll_rate=vehicle_rates_setpoint.roll",
                        "-m", "roll_rate=vehicle_angular_velocity.xyz[0]", "--plant", "quadrotor",
                        "--mode", "rate", "--start", "10", "--end", "12", "-q", "--table", str(table))
    assert code == 0, err
    t = pd.read_csv(table)
    assert (t["window_start_s"] >= 10.0).all() and (t["window_start_s"] < 10.02).all()
    assert (t["window_end_s"] <= 12.0).all() and (t["window_end_s"] > 11.98).all()
