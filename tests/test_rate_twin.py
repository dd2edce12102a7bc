"""The rate-loop twin: PX4's rate controller, the identified plant, the fit on a log, replay and sweep
on it."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from mcs_replay.cli import app
from mcs_replay.controllers.px4_rate import Px4RateAxis, butterworth2, gains_from_px4
from mcs_replay.exceptions import InputError
from mcs_replay.identify import AxisData, identify_axis
from mcs_replay.io.readers import read_log_params
from mcs_replay.plants.rate_twin import AXES, RateTwinParams, discretize
from mcs_replay.sim import Noise, Run
from mcs_replay.sim.rate_twin_loop import paper_runs, simulate_rate_twin, simulate_rate_twin_reference
from mcs_replay.sim.registry import get_plant
from mcs_replay.spec import parse_filter_spec

from .conftest import assert_one_line_error, cli_in_process
from .twin_log import PX4_PARAMS, TRUE_TWIN, write_twin_folder

ROOT = Path(__file__).resolve().parents[1]
SITL = ROOT / "samples" / "px4_takeoff_sitl.ulg"
LEGACY_PARAMS = ROOT / "tests" / "data" / "px4_sample_params" / "sample_rate_params.csv"
BENCH = ROOT / "samples" / "px4_bench_sample"  # pyulog's sample.ulg, first 10 s: never armed
runner = CliRunner()

# the tolerances the fit must recover TRUE_TWIN's terms within, on the 60 s synthetic flight (gyro noise
# 0.02 rad/s, the rate logged every other tick, the command at 125 Hz): relative for the gain, the motor
# lag and the damping, absolute for the delay and the bias
TOLERANCE = {"gain": 0.05, "motor_tau": 0.10, "damping": 0.10, "delay": 0.002, "bias": 0.5}


@pytest.fixture(scope="module")
def synth(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_twin_folder(tmp_path_factory.mktemp("twin") / "synth")


@pytest.fixture(scope="module")
def fitted(synth: Path, tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp("fit")
    r = runner.invoke(app, ["fit", str(synth), "--plant", "quadrotor-rate", "-o", str(out / "twin.toml"),
                            "--json", str(out / "twin.json"), "--rrd", str(out / "twin.rrd"), "-q"])
    assert r.exit_code == 0, r.output
    return {"dir": out, "output": r.output, "json": json.loads((out / "twin.json").read_text()),
            "toml": tomllib.loads((out / "twin.toml").read_text())}


# --- the loop ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("controller", ["px4-rate-control", "px4-legacy"])
def test_compiled_loop_equals_its_reference(controller: str) -> None:
    h = 1 / 250
    rng = np.random.default_rng(0)
    n = 1500
    sp = {"roll_rate": np.repeat(rng.normal(0, 1, n // 50), 50), "yaw_rate": np.sin(np.arange(n) * h * 3)}
    p = RateTwinParams(roll_delay=0.0113, roll_bias=4.0, yaw_damping=5.0, controller=controller,
                       roll_ff=0.05, output_limit=0.4)
    runs = [*paper_runs(), Run("cf2", parse_filter_spec("cf2:wn=30"), {"kff": 0.5})]
    a = simulate_rate_twin(sp, h, runs, params=p, noise=Noise(0.02, 0.01, 5))
    b = simulate_rate_twin_reference(sp, h, runs, params=p, noise=Noise(0.02, 0.01, 5))
    assert set(a.signals) == set(b.signals)
    for k in a.signals:
        np.testing.assert_allclose(a.signals[k], b.signals[k], rtol=0, atol=1e-12, err_msg=k)
    assert np.isnan(a.signals["pitch_rate"]).all()  # no pitch setpoint: not simulated
    assert np.nanmax(np.abs(a.signals["u_roll"])) <= 0.4  # saturated at the output limit


def test_discretization_matches_a_fine_integration() -> None:
    k, a, tau, h, u, bias = 150.0, 3.0, 0.03, 0.004, 0.2, 5.0
    phi, gam, gamb = discretize(k, a, tau, h)
    s = np.array([0.1, -0.5])
    m, w = s
    dt = h / 20000
    for _ in range(20000):  # explicit Euler with a tiny step
        m, w = m + dt * (u - m) / tau, w + dt * (k * m - a * w + bias)
    np.testing.assert_allclose(phi @ s + gam * u + gamb * bias, [m, w], rtol=1e-4)


def test_px4_rate_control_integrator_and_anti_windup() -> None:
    c = Px4RateAxis(p=0.1, i=1.0, d=0.0, ff=0.0, int_lim=0.3, output_limit=1.0, h=0.01, legacy=False)
    c.step(1.0, 0.0)  # e = 1 rad/s: i_factor = 1 - (1/6.98)^2
    assert c.integrator == pytest.approx((1 - (1 / math.radians(400)) ** 2) * 0.01)
    big = Px4RateAxis(p=10.0, i=1.0, d=0.0, ff=0.0, int_lim=0.3, output_limit=1.0, h=0.01, legacy=False)
    assert big.step(1.0, 0.0) == 1.0 and big.integrator == 0.0  # saturated upwards: no positive integration
    for _ in range(10000):
        c.step(1.0, 0.0)
    assert c.integrator == pytest.approx(0.3)  # clamped at MC_RR_INT_LIM


def test_px4_legacy_integrator_keeps_only_values_under_its_limit() -> None:
    c = Px4RateAxis(p=0.0, i=1.0, d=0.0, ff=0.0, int_lim=0.3, output_limit=1.0, h=0.125, legacy=True)
    for _ in range(2):
        c.step(1.0, 0.0)
    assert c.integrator == 0.25
    for _ in range(3):  # 0.375 is not < 0.3 (RATES_I_LIMIT): the integrator keeps 0.25
        c.step(1.0, 0.0)
    assert c.integrator == 0.25
    assert c.step(-1.0, 0.0) == 0.25  # the integrator acts at once on a new error's command (P = 0)
    assert c.integrator == 0.125


def test_butterworth_is_px4s_lowpass2p() -> None:
    b0, b1, b2, a1, a2 = butterworth2(30.0, 800.0)
    assert b0 + b1 + b2 == pytest.approx(1 + a1 + a2)  # unit DC gain
    assert butterworth2(0.0, 800.0) == (1.0, 0.0, 0.0, 0.0, 0.0)
    assert butterworth2(500.0, 800.0) == (1.0, 0.0, 0.0, 0.0, 0.0)  # above Nyquist: none


# --- gains from logs -----------------------------------------------------------------------------------

def test_gains_from_a_modern_log_scale_by_k() -> None:
    """The SITL log's MC_ROLLRATE_K = 1.05 multiplies P, I and D (RateControl), not FF."""
    params = read_log_params(SITL)
    fields, sources, _ = gains_from_px4(params)
    assert fields["controller"] == "px4-rate-control"
    assert fields["roll_p"] == pytest.approx(params["MC_ROLLRATE_P"] * 1.05)
    assert fields["roll_i"] == pytest.approx(params["MC_ROLLRATE_I"] * 1.05)
    assert fields["pitch_p"] == pytest.approx(params["MC_PITCHRATE_P"])
    assert fields["dgyro_cutoff"] == params["IMU_DGYRO_CUTOFF"]
    assert "MC_ROLLRATE_K" in sources["roll_p"]


def test_gains_from_a_legacy_log() -> None:
    """pyulog's sample.ulg (PX4 of 2016-17): no MC_RR_INT_LIM or _K, so the legacy controller, 0.3 limit."""
    fields, _sources, notes = gains_from_px4(read_log_params(LEGACY_PARAMS))
    assert fields["controller"] == "px4-legacy"
    assert fields["roll_p"] == pytest.approx(0.14) and fields["pitch_i"] == pytest.approx(0.09)
    assert fields["roll_int_lim"] == 0.3 and fields["dgyro_cutoff"] == 0.0
    assert notes == []  # MC_TPA_BREAK = 1: no attenuation
    _, _, notes = gains_from_px4({**read_log_params(LEGACY_PARAMS), "MC_TPA_BREAK": 0.6})
    assert "attenuation" in notes[0]


# --- the fit -------------------------------------------------------------------------------------------

def test_fit_recovers_the_synthetic_twin(fitted: dict) -> None:
    twin = fitted["toml"]["quadrotor-rate"]
    for axis in AXES:
        for term, tol in TOLERANCE.items():
            true = getattr(TRUE_TWIN, f"{axis}_{term}")
            got = twin[f"{axis}_{term}"]
            err = abs(got - true) / (abs(true) if term in ("gain", "motor_tau", "damping") else 1.0)
            assert err <= tol, f"{axis}_{term}: {got} vs {true}"
        assert twin[f"{axis}_p"] == pytest.approx(PX4_PARAMS[f"MC_{axis.upper()}RATE_P"])  # the log's gains


def test_fit_report_beats_the_baseline_on_held_out_data(fitted: dict) -> None:
    report = fitted["json"]
    assert report["segments_s"][0][0] == pytest.approx(2.0, abs=0.01)  # the land detector's flight
    for a in report["axes"]:
        assert set(a) >= {"axis", "r2_holdout", "nrmse_holdout", "baseline_r2_holdout", "baseline_delay_s",
                          "beats_baseline", "params"}
        assert a["r2_holdout"] > 0.99 and a["beats_baseline"] and a["problems"] == []
        assert a["r2_holdout"] > a["baseline_r2_holdout"]
    assert fitted["toml"]["validation"]["roll"]["beats_baseline"] is True
    assert "POOR FIT" not in fitted["output"] and "beats baseline" in fitted["output"]
    assert (fitted["dir"] / "twin.rrd").stat().st_size > 0


def test_replay_px4_run_reproduces_the_recorded_rates(synth: Path, fitted: dict, tmp_path: Path) -> None:
    from mcs_replay.jobs.replay import ReplayJob, run_replay_job
    from mcs_replay.signals import parse_signal_spec as sig

    job = ReplayJob(log=synth, plant="quadrotor-rate", plant_params=fitted["dir"] / "twin.toml",
                    setpoints=[sig(f"{a}_rate=vehicle_rates_setpoint.{a}") for a in AXES],
                    measured=[sig(f"{a}_rate=vehicle_angular_velocity.xyz[{i}]") for i, a in enumerate(AXES)],
                    out=tmp_path / "out.mcap", table=tmp_path / "out.csv")
    report = run_replay_job(job)
    rows = {(r["run"], r["axis"]): r for r in report.rows}
    assert {r["run"] for r in report.rows} == {"px4", "mcs", "recorded"}
    assert "twin twin.toml, fitted to synth: held out, roll R²" in rows[("px4", "roll_rate")]["plant_params"]
    assert "beats the baseline" in rows[("px4", "roll_rate")]["plant_params"]
    for a in AXES:
        assert rows[("px4", f"{a}_rate")]["r2_recorded"] >= 0.99
        assert math.isfinite(rows[("mcs", f"{a}_rate")]["iae"])
    assert (tmp_path / "out.mcap").stat().st_size > 0


def test_cli_replay_and_sweep_on_the_twin(synth: Path, fitted: dict, capsys: pytest.CaptureFixture) -> None:
    twin = str(fitted["dir"] / "twin.toml")
    sel = ["-s", "roll_rate=vehicle_rates_setpoint.roll", "-m", "roll_rate=vehicle_angular_velocity.xyz[0]"]
    r = runner.invoke(app, ["replay", str(synth), "--plant", "quadrotor-rate", "--plant-params", twin, *sel,
                            "-q"])
    assert r.exit_code == 0, r.output
    assert "r2_recorded" in r.output and "px4" in r.output and "mcs" in r.output
    r = runner.invoke(app, ["sweep", str(synth), "--plant", "quadrotor-rate", "--plant-params", twin, *sel,
                            "-f", "mcs:ratio=0.02:0.5:4", "-q"])
    assert r.exit_code == 0, r.output
    code, _, err = cli_in_process(capsys, "replay", str(synth), "--plant", "quadrotor-rate", *sel,
                                  "--frame", "ned")
    assert_one_line_error(code, err, "log's own frame", "drop --frame")


def test_pure_noise_is_reported_as_not_fitting(tmp_path: Path) -> None:
    folder = write_twin_folder(tmp_path / "noise", pure_noise=True, duration_s=30.0)
    r = runner.invoke(app, ["fit", str(folder), "--plant", "quadrotor-rate",
                            "--json", str(tmp_path / "n.json"), "-q"])
    assert r.exit_code == 0, r.output
    report = json.loads((tmp_path / "n.json").read_text())
    for a in report["axes"]:
        assert a["problems"], a["axis"]
        assert a["r2_holdout"] is None or a["r2_holdout"] < 0.5
    assert "POOR FIT" in r.output


def test_a_log_without_flight_is_an_error_naming_it(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    folder = write_twin_folder(tmp_path / "ground", duration_s=10.0)
    (folder / "flight_vehicle_land_detected_0.csv").write_text("timestamp,landed\n1000000,1\n5000000,1\n")
    code, _, err = cli_in_process(capsys, "fit", str(folder), "--plant", "quadrotor-rate", "-q")
    assert_one_line_error(code, err, str(folder), "never shows the vehicle in the air", "--start/--end")
    r = runner.invoke(app, ["fit", str(folder), "--plant", "quadrotor-rate", "--start", "2", "--end", "8",
                            "-q"])
    assert r.exit_code == 0, r.output  # a window given by hand is fitted as it is


def test_never_armed_log_is_an_error(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """Like pyulog's sample.ulg: no land detector, vehicle_status never armed."""
    folder = write_twin_folder(tmp_path / "bench", duration_s=10.0)
    (folder / "flight_vehicle_land_detected_0.csv").unlink()
    (folder / "flight_vehicle_status_0.csv").write_text("timestamp,arming_state\n1000000,0\n9000000,0\n")
    code, _, err = cli_in_process(capsys, "fit", str(folder), "--plant", "quadrotor-rate", "-q")
    assert_one_line_error(code, err, "never armed", "holds no flight")


def test_real_sitl_flight_is_fitted_on_its_flight_and_says_it_is_a_hover(tmp_path: Path) -> None:
    """The SITL take-off: flown 16.7-28.1 s by its land detector, rate setpoints of 0.4°/s: nothing to
    identify, and the fit says so instead of printing a confident twin."""
    r = runner.invoke(app, ["fit", str(SITL), "--plant", "quadrotor-rate", "--json", str(tmp_path / "s.json"),
                            "-o", str(tmp_path / "s.toml"), "-q"])
    assert r.exit_code == 0, r.output
    report = json.loads((tmp_path / "s.json").read_text())
    (seg,) = report["segments_s"]
    assert seg[0] == pytest.approx(16.7, abs=0.1) and seg[1] == pytest.approx(28.1, abs=0.1)
    assert report["segment_reason"] == "vehicle_land_detected.landed = 0"
    assert all(any("barely moves" in p for p in a["problems"]) for a in report["axes"])
    assert all(a["streams"]["measured"] == f"vehicle_angular_velocity.xyz[{i}]"
               for i, a in enumerate(report["axes"]))
    # this PX4 (v1.14) logs the rate controller's output as vehicle_torque_setpoint
    assert all(a["streams"]["command"] == f"vehicle_torque_setpoint.xyz[{i}]"
               for i, a in enumerate(report["axes"]))


def test_identify_axis_refuses_too_little_data() -> None:
    t = np.arange(100) * 0.004
    data = AxisData("roll", t, np.zeros(100), t[:30], np.ones(30), ((0, 100),), 0.1)
    with pytest.raises(InputError, match="too few"):
        identify_axis(data, 0.004, RateTwinParams())


def test_registry_entry() -> None:
    p = get_plant("quadrotor-rate")
    assert p.axes("rate") == ("roll_rate", "pitch_rate", "yaw_rate")
    assert p.frame_axes(None) == ()
    assert [r.label for r in p.paper_runs()] == ["px4", "mcs"]


def test_real_bench_log_is_never_armed_and_its_motors_were_off(tmp_path: Path,
                                                                 capsys: pytest.CaptureFixture) -> None:
    """pyulog's sample.ulg (the one real log with actuator_controls_0): refused as no flight; fitted by hand
    (--start/--end) on the legacy controller with the command, and said to be meaningless: thrust 0."""
    code, _, err = cli_in_process(capsys, "fit", str(BENCH), "--plant", "quadrotor-rate", "-q")
    assert_one_line_error(code, err, "never armed", "arming_state is 0 throughout", "--start/--end")
    code, out, err = cli_in_process(capsys, "fit", str(BENCH), "--plant", "quadrotor-rate", "--start", "0",
                                    "--end", "8", "--json", str(tmp_path / "b.json"), "-q")
    assert code == 0, err
    report = json.loads((tmp_path / "b.json").read_text())
    assert report["controller"] == "px4-legacy" and report["segment_reason"] == "--start/--end"
    assert any("motors were not running" in p for p in report["problems"])
    assert "POOR FIT: |vehicle_rates_setpoint.thrust| stays below" in out
    for i, a in enumerate(report["axes"]):
        assert a["command_used"] and a["streams"]["command"] == f"actuator_controls_0.control[{i}]"
        assert a["streams"]["measured"] == f"vehicle_attitude.{a['axis']}speed"


def test_fit_checks_its_outputs_before_reading(tmp_path: Path, capsys: pytest.CaptureFixture,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    import mcs_replay.io.readers as readers

    def never(*_a: object, **_k: object) -> None:
        raise AssertionError("the log was read")

    monkeypatch.setattr(readers, "read_signals", never)
    code, _, err = cli_in_process(capsys, "fit", str(SITL), "--plant", "quadrotor-rate", "-o",
                                  str(tmp_path / "t.toml"), "--rrd", str(tmp_path / "nodir" / "x.rrd"))
    assert_one_line_error(code, err, "nodir")
    assert not (tmp_path / "t.toml").exists()


HOPS = ROOT / "samples" / "px4_quad_hops.ulg"  # a real quad's two hops (robologs, MPL-2.0; samples/README.md)


def test_covered_segments_cut_where_a_stream_is_missing() -> None:
    from mcs_replay.jobs.twin import covered_segments
    from mcs_replay.signals import Signal

    s = 1_000_000_000
    late = Signal("sp", np.arange(3 * s, 10 * s, s // 50, dtype=np.int64), np.zeros(350))
    t = np.arange(0, 10 * s, s // 100, dtype=np.int64)
    holed = t[(t < 6 * s) | (t >= 6 * s + s // 2)]  # a 0.5 s dropout at 6 s
    rate = Signal("rate", holed, np.zeros(len(holed)))
    segs, notes = covered_segments([(1 * s, 9 * s)], {"sp": late, "rate": rate}, 0)
    assert segs == [(3 * s, 6 * s - s // 100), (6 * s + s // 2, 9 * s)]
    assert "sp has samples only at 3.00–9.98 s" in notes[0]
    assert "rate has samples only at 0.00–5.99 s, 6.50–9.99 s" in notes[1]
    segs, notes = covered_segments([(1 * s, 9 * s)], {"sp": late, "rate": rate}, 0, min_s=3.0)
    assert segs == [] and "shorter than 3 s: 3.00–5.99 s, 6.50–9.00 s" in notes[-1]


def test_a_stream_that_starts_late_is_not_held_back_over_the_flight(tmp_path: Path) -> None:
    """The synthetic flight with its setpoint topic logged from 20 s only: the fit must start there, not
    hold the first logged setpoint back over 2-20 s."""
    folder = write_twin_folder(tmp_path / "late", duration_s=40.0)
    f = folder / "flight_vehicle_rates_setpoint_0.csv"
    lines = f.read_text().splitlines()
    f.write_text("\n".join([lines[0], *(ln for ln in lines[1:] if int(ln.split(",")[0]) >= 21_000_000)])
                 + "\n")
    r = runner.invoke(app, ["fit", str(folder), "--plant", "quadrotor-rate", "--json",
                            str(tmp_path / "j.json"), "-q"])
    assert r.exit_code == 0, r.output
    report = json.loads((tmp_path / "j.json").read_text())
    ((a, b),) = report["segments_s"]
    assert a == pytest.approx(20.0, abs=0.01) and b == pytest.approx(38.0, abs=0.01)
    assert any("vehicle_rates_setpoint.roll has samples only at" in n for n in report["notes"])


def test_real_hops_without_logged_setpoints_are_refused_saying_why(capsys: pytest.CaptureFixture) -> None:
    """The land detector has it in the air at 1.83-3.53 s and 5.08-6.06 s, but the rate setpoints were
    logged from 3.86 s only, and the second hop is under a second: nothing to fit, and the error says
    all of it (it used to fit the first hop on a setpoint held back from 3.86 s)."""
    code, _, err = cli_in_process(capsys, "fit", str(HOPS), "--plant", "quadrotor-rate", "-q")
    assert_one_line_error(code, err, str(HOPS), "1.83–3.53 s, 5.08–6.06 s",
                          "vehicle_rates_setpoint.roll has samples only at 3.86–9.06 s",
                          "shorter than 1 s: 5.08–6.06 s", "--start/--end")


def test_real_hop_chosen_by_hand_is_fitted_on_the_rate_alone(tmp_path: Path) -> None:
    out = tmp_path / "hop.json"
    r = runner.invoke(app, ["fit", str(HOPS), "--plant", "quadrotor-rate", "--start", "4.7",
                            "--end", "6.7", "--json", str(out)])
    assert r.exit_code == 0, r.output
    report = json.loads(out.read_text())
    assert report["segments_s"] == [[4.7, 6.7]] and report["rate_hz"] == 800.0  # IMU_GYRO_RATEMAX
    for i, a in enumerate(report["axes"]):
        assert "command" not in a["streams"]
        assert a["streams"]["measured"] == f"vehicle_angular_velocity.xyz[{i}]"
        assert math.isfinite(a["r2_holdout"]) and math.isfinite(a["baseline_r2_holdout"])
        # every axis is judged, and a poor one is said to be poor
        assert (a["r2_holdout"] >= 0.5) or any("below 0.5" in p for p in a["problems"])
    assert "fitted on the rate alone" in r.output


def test_replay_on_the_twin_needs_only_the_log_and_the_twin(synth: Path, fitted: dict,
                                                            tmp_path: Path) -> None:
    """No -s, -m, --rate or --start/--end: the streams by their PX4 names, the twin's own rate, the flight."""
    table = tmp_path / "t.csv"
    r = runner.invoke(app, ["replay", str(synth), "--plant", "quadrotor-rate", "--plant-params",
                            str(fitted["dir"] / "twin.toml"), "--table", str(table)])
    assert r.exit_code == 0, r.output
    assert "streams from their PX4 names: roll_rate=vehicle_rates_setpoint.roll" in r.output
    assert "roll_rate=vehicle_angular_velocity.xyz[0]" in r.output
    assert "replaying the flight, 2.00–58.00 s (vehicle_land_detected.landed = 0)" in r.output
    assert "ticks at 250 Hz" in r.output  # the rate in the twin (the synthetic flight's controller)
    import csv

    rows = {(row["run"], row["axis"]): row for row in csv.DictReader(table.open())}
    for a in AXES:
        assert float(rows[("px4", f"{a}_rate")]["r2_recorded"]) >= 0.99


def test_replay_at_the_twins_rate_by_default(synth: Path, fitted: dict, tmp_path: Path) -> None:
    """A twin fitted at 500 Hz replays at 500 Hz unless --rate says otherwise (its delay and D are per
    tick)."""
    twin = tmp_path / "t500.toml"
    text = (fitted["dir"] / "twin.toml").read_text()
    twin.write_text(text.replace("control_rate = 250", "control_rate = 500"))
    assert "control_rate = 500" in twin.read_text()
    r = runner.invoke(app, ["replay", str(synth), "--plant", "quadrotor-rate", "--plant-params", str(twin),
                            "--start", "10", "--end", "12"])
    assert r.exit_code == 0, r.output
    assert "1000 ticks at 500 Hz" in r.output or "1001 ticks at 500 Hz" in r.output
    assert "replaying the flight" not in r.output


def test_replay_without_setpoints_on_a_paper_plant_is_one_line(capsys: pytest.CaptureFixture) -> None:
    heli = ROOT / "samples" / "helicopter_telemetry.csv"
    code, _, err = cli_in_process(capsys, "replay", str(heli), "--plant", "helicopter")
    assert_one_line_error(code, err, str(heli), "needs setpoints", "-s AXIS=SELECTOR", "angle")
