"""``tune`` and ``fit``: end to end on the samples, outputs read back, bad input one line each."""

from __future__ import annotations

import json
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

import mcs_replay.cli.fit_cmd  # registers fit
import mcs_replay.cli.tune_cmds  # noqa: F401 - registers tune
from mcs_replay.exceptions import SpecError
from mcs_replay.jobs.fit import DEFAULT_FIT_PARAMS, fit_helicopter, simulate_segments
from mcs_replay.jobs.replay import ReplayJob, run_replay_job
from mcs_replay.jobs.tune import TuneJob, default_bounds, parse_bounds, run_tune_job
from mcs_replay.plants.helicopter import HelicopterParams, simulate_open_loop
from mcs_replay.signals import parse_signal_spec
from mcs_replay.sim.registry import get_plant, load_plant_params
from mcs_replay.spec import parse_run_spec
from mcs_replay.ticks import Window

from .conftest import SAMPLES, assert_one_line_error
from .conftest import cli_in_process as cli

HELI = SAMPLES / "helicopter_telemetry.csv"
JOY = SAMPLES / "joystick_session.mcap"


def printed_spec(out: str) -> str:
    (line,) = [ln for ln in out.splitlines() if ln.startswith("--run ")]
    m = re.fullmatch(r"--run '([^']+)'", line.strip())
    assert m, line
    return m.group(1)


# --------------------------------------------------------------------------------------------------
# tune
# --------------------------------------------------------------------------------------------------

def test_tune_helicopter_prints_a_spec_that_replays_to_the_reported_metric(tmp_path, capsys):
    js = tmp_path / "tune.json"
    code, out, err = cli(capsys, "tune", str(HELI), "-s", "setpoint", "-m", "angle", "--plant", "helicopter",
                         "--run", "mcs", "--params", "kp,kd,ratio", "--budget", "12", "--particles", "6",
                         "--end", "4", "--seed", "3", "--json", str(js))
    assert code == 0, err
    spec = printed_spec(out)
    parsed = parse_run_spec(spec, get_plant("helicopter").gain_docs)
    assert parsed.filter.name == "mcs" and set(parsed.filter.params) == {"ratio"}  # tuning ratio drops h
    assert set(parsed.gains) == {"kp", "kd"}
    data = json.loads(js.read_text())
    assert data["best"]["spec"] == spec and data["metric"] == "istae"
    assert data["evaluations"] == 13 and data["iterations"] == 2 and len(data["history"]) == 2
    assert data["best"]["value"] <= data["start"]["value"]
    bests = [h["best"] for h in data["history"]]
    assert bests == sorted(bests, reverse=True)  # best so far never gets worse
    lo, hi = default_bounds("ratio", 0.1)
    assert lo <= parsed.filter.params["ratio"] <= hi
    # the printed spec is exactly what was evaluated: replaying it gives the reported ISTAE, and the start
    # (the paper's mcs run) gives the reported "before"
    rep = run_replay_job(ReplayJob(log=HELI, setpoints=[parse_signal_spec("setpoint")], plant="helicopter",
                                   runs=[spec, "mcs"], window=Window(end_s=4.0)))
    got = {r["run"]: r["istae"] for r in rep.rows}
    assert got["mcs"] == data["best"]["value"]
    assert got["mcs_2"] == data["start"]["value"]
    assert f"before: {data['start']['value']:.6g}" in out and f"after:  {data['best']['value']:.6g}" in out


def test_tune_is_seeded_and_runs_on_the_quadrotor_attitude_mode_of_the_joystick_mcap():
    job = TuneJob(logs=[JOY], setpoints=[parse_signal_spec("roll=/joy.axes[0]*0.5"),
                                         parse_signal_spec("pitch=/joy.axes[1]*0.5")],
                  plant="quadrotor", setpoint_mode="attitude", run="mcs",
                  params=["kp_att", "kd_att", "ratio"],
                  bounds=parse_bounds("kp_att=20:120"), budget=6, particles=3, seed=5,
                  window=Window(end_s=6.0))
    a = run_tune_job(job)
    b = run_tune_job(job)
    assert a.best_spec == b.best_spec and a.best_value == b.best_value
    assert a.start == {"kp_att": 59.98, "kd_att": 18.35, "ratio": 0.06}  # Table II's MCS column
    assert a.best_value <= a.start_value and a.evaluations == 7
    assert {(r["log"], r["axis"]) for r in a.per_log} == {(str(JOY), "roll"), (str(JOY), "pitch")}
    assert a.start_value == pytest.approx(sum(r["start"] for r in a.per_log))  # summed over the axes
    assert 20 <= a.best["kp_att"] <= 120 and 0 <= a.best["kd_att"] <= 50
    parse_run_spec(a.best_spec, get_plant("quadrotor").gain_docs)


@pytest.mark.parametrize(("extra", "fragments"), [
    (["--params", "kp,kd", "--bounds", "kp=100:1"], ["--bounds", "inverted bounds 100 > 1"]),
    (["--params", "kp,zeta"], ["--params", "'zeta' is neither", "kp, ki, kd, h, ratio"]),
    (["--params", "kp", "--metric", "nonsense"], ["--metric", "unknown metric 'nonsense'", "istae"]),
    (["--params", "ratio", "--bounds", "ratio=0.1:1.5"], ["--bounds", "ratio=1.5 is rejected"]),
    (["--params", "kp", "--budget", "3", "--particles", "4"], ["--budget", "less than one swarm"]),
    (["--params", "kp", "--bounds", "kp=1"], ["--bounds", "is not NAME=LO:HI"]),
])
def test_tune_bad_input_is_one_line(capsys, extra, fragments):
    code, _, err = cli(capsys, "tune", str(HELI), "-s", "setpoint", "--plant", "helicopter", "--end", "1",
                       *extra)
    assert_one_line_error(code, err, *fragments)


def test_parse_bounds():
    assert parse_bounds("kp=1:100, ratio=0.005:0.5") == {"kp": (1.0, 100.0), "ratio": (0.005, 0.5)}
    assert parse_bounds(None) == {}
    for bad in ("kp=a:b", "kp=1:2,kp=3:4", "kp=2:1", "kp=1:inf"):
        with pytest.raises(SpecError):
            parse_bounds(bad)


# --------------------------------------------------------------------------------------------------
# fit
# --------------------------------------------------------------------------------------------------

def test_segment_kernel_is_the_plants_open_loop_simulation():
    p = HelicopterParams()
    rng = np.random.default_rng(0)
    seg, n_seg = 40, 3
    duty = rng.uniform(0.3, 0.9, seg * n_seg)
    theta0 = np.array([-1.1, 0.2, 0.9])  # the first near the lower stop, the last near the upper
    omega0 = np.array([0.0, 1.5, -2.0])
    got = simulate_segments(theta0, omega0, 0.0, duty, 0.005, p)
    speed = 0.0
    for s in range(n_seg):
        ref = simulate_open_loop(np.array([theta0[s], omega0[s], speed]), duty[s * seg:(s + 1) * seg],
                                 0.005, p)
        np.testing.assert_allclose(got[s * seg:(s + 1) * seg], ref[:-1, 0], rtol=0, atol=1e-12)
        speed = ref[-1, 2]  # the motor runs on across the segments


def test_fit_recovers_the_parameters_the_helicopter_sample_was_generated_with(tmp_path, capsys):
    """Start 20 % off (alternating signs) and recover within 5 standard errors and 2 %.

    The sample was made with HelicopterParams() and 1 LSB of sensor noise (samples/README.md). With that
    noise the fit's own standard errors (Jacobian at the solution, residual variance) are about 0.1 % for
    the thrust coefficient, 0.2 % for the balancing mass, 0.3 % for the motor time constant, 0.9 % for the
    Coulomb and 3 % for the viscous friction. The 12-bit quantization is not Gaussian noise and the
    segments' free starts take up some of the information, so the check allows 5 standard errors -- and,
    as the errors found are all below 0.5 %, never more than 2 %.
    """
    true = HelicopterParams()
    start = {n: getattr(true, n) * (1.2 if i % 2 == 0 else 0.8) for i, n in enumerate(DEFAULT_FIT_PARAMS)}
    start_toml = tmp_path / "start.toml"
    start_toml.write_text("".join(f"{k} = {v!r}\n" for k, v in start.items()))
    out_toml = tmp_path / "fitted.toml"
    code, out, err = cli(capsys, "fit", str(HELI), "--plant", "helicopter", "-m", "angle=angle", "-u", "u=u",
                         "--plant-params", str(start_toml), "-o", str(out_toml))
    assert code == 0, err
    fitted = load_plant_params(get_plant("helicopter"), out_toml)  # what replay --plant-params loads
    table = tomllib.loads(out_toml.read_text())
    assert set(table) == set(HelicopterParams.field_names())  # a flat table of numbers, every parameter
    m = re.search(r"residual RMS (\S+) \((\S+) LSB\), R² (\S+);", out)
    assert m, out
    rms_lsb, r2 = float(m.group(2)), float(m.group(3))
    assert r2 > 0.99 and rms_lsb < 1.2  # down to the sensor's noise (1 LSB) and quantization
    for name in DEFAULT_FIT_PARAMS:
        v, t = getattr(fitted, name), getattr(true, name)
        se = float(re.search(rf"^{name} = \S+  # fitted ± (\S+);", out_toml.read_text(), re.M).group(1))
        assert abs(v - t) <= 5 * se and abs(v / t - 1) < 0.02, (name, v, t, se)
    for name in set(HelicopterParams.field_names()) - set(DEFAULT_FIT_PARAMS):
        assert getattr(fitted, name) == getattr(true, name)  # held at the start's (the defaults)
    assert "thrust_gain" in out and "gravity_term" in out


def test_fit_more_parameters_on_a_window_from_a_close_start():
    import pandas as pd

    frame = pd.read_csv(HELI)
    true = HelicopterParams()
    names = ("thrust_coefficient", "pot_angle_at_zero", "pot_angle_at_one")
    start = HelicopterParams.from_mapping({n: getattr(true, n) * 1.02 for n in names})
    n = 1200  # the first 6 s
    r = fit_helicopter(frame["angle"].to_numpy()[:n], frame["u"].to_numpy()[:n], 0.005, names=names,
                       start=start)
    assert r.r2 > 0.99 and r.n_ticks == n and r.n_segments == 24
    for name in names:
        assert abs(r.fitted[name] - getattr(true, name)) <= 5 * r.stderr[name], name
        assert r.start[name] == pytest.approx(1.02 * getattr(true, name))
        assert r.default[name] == getattr(true, name)


def test_fit_bad_input_is_one_line(tmp_path, capsys):
    missing = tmp_path / "no_u.csv"
    missing.write_text("t,setpoint,angle\n" + "".join(f"{k * 0.005:.3f},0.2,0.16\n" for k in range(50)))
    code, _, err = cli(capsys, "fit", str(missing), "--plant", "helicopter", "-m", "angle", "-u", "u")
    assert_one_line_error(code, err, "no_u.csv", "'u'")
    code, _, err = cli(capsys, "fit", str(HELI), "--plant", "helicopter", "-m", "angle", "-u", "u",
                       "--params", "thrust,mass_load")
    assert_one_line_error(code, err, "--params", "'thrust' is not a helicopter parameter")
    code, _, err = cli(capsys, "fit", str(JOY), "--plant", "quadrotor", "-m", "/attitude.roll",
                       "-u", "/joy.axes[0]")
    assert_one_line_error(code, err, "--plant", "helicopter only")
    code, _, err = cli(capsys, "fit", str(HELI), "-m", "angle", "-u", "u", "-o", str(tmp_path / "p.json"))
    assert_one_line_error(code, err, "p.json", ".toml")
    assert not Path(tmp_path / "p.json").exists()
