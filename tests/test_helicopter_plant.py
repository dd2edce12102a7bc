"""The 1-DOF helicopter plant: parameters, physics sanity, integrator, closed loop, samples."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from pathlib import Path

import numpy as np
import pytest

from mcs_replay.exceptions import InputError
from mcs_replay.plants.helicopter import (
    ADC_MAX,
    HelicopterParams,
    adc_reading,
    angle_from_reading,
    derivatives,
    equilibrium_duty,
    reading_from_angle,
    rest_state,
    rk4_step,
    simulate_open_loop,
)

from .conftest import SAMPLES, load_sample_generator

gen = load_sample_generator()
P = HelicopterParams()


# --- parameters ------------------------------------------------------------------------------------

def test_from_mapping_overrides_and_keeps_the_rest():
    p = HelicopterParams.from_mapping({"mass_load": 0.012, "motor_time_constant": 0.05})
    assert p.mass_load == 0.012 and p.motor_time_constant == 0.05
    assert p.arm_motor == 0.245 and p.supply_voltage == 6.4
    assert HelicopterParams.from_mapping(p.to_dict()) == p
    assert isinstance(HelicopterParams.from_mapping({"arm_load": 1}).arm_load, float)
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.mass_load = 0.1  # type: ignore[misc]


def test_from_mapping_rejects_unknown_key_naming_it_and_the_valid_ones():
    with pytest.raises(InputError) as info:
        HelicopterParams.from_mapping({"mass_lod": 0.01}, source="plant.toml")
    msg = str(info.value)
    assert "mass_lod" in msg and "plant.toml" in msg
    for name in HelicopterParams.field_names():
        assert name in msg


@pytest.mark.parametrize("mapping", [{"mass_motor": -0.01}, {"motor_time_constant": 0.0},
                                     {"gravity": float("nan")}, {"arm_motor": "long"},
                                     {"stop_low": 1.0, "stop_high": 0.5}, {"driver_drop": 7.0}])
def test_from_mapping_rejects_bad_values(mapping):
    with pytest.raises(InputError):
        HelicopterParams.from_mapping(mapping)


def test_every_parameter_is_documented_with_a_unit():
    doc = HelicopterParams.__doc__
    for name in HelicopterParams.field_names():
        block = doc.split(f"    {name} : float\n", 1)
        assert len(block) == 2, name
        first_line = block[1].strip().splitlines()[0]
        assert any(u in first_line for u in ("m", "kg", "V", "s", "N", "rad")), (name, first_line)


# --- sensor and angle convention ------------------------------------------------------------------

def test_angle_convention_and_stops_readings():
    assert reading_from_angle(0.0, P) == pytest.approx(0.4)
    assert reading_from_angle(P.pot_angle_at_one, P) == pytest.approx(1.0)
    assert float(angle_from_reading(0.2, P)) == pytest.approx(-54.0 * math.pi / 180.0)
    assert float(angle_from_reading(0.6, P)) == pytest.approx(54.0 * math.pi / 180.0)
    lo, hi = reading_from_angle([P.stop_low, P.stop_high], P)
    assert lo < 0.2 and hi > 0.6  # every set point of the paper is reachable
    y = np.linspace(0, 1, 11)
    np.testing.assert_allclose(reading_from_angle(angle_from_reading(y, P), P), y, atol=1e-15)


def test_adc_is_12_bit_and_noise_is_seeded():
    theta = np.linspace(P.stop_low, P.stop_high, 101)
    clean = adc_reading(theta, P)
    np.testing.assert_allclose(clean * ADC_MAX, np.round(clean * ADC_MAX), atol=1e-9)
    assert np.max(np.abs(clean - reading_from_angle(theta, P))) <= 0.5 / ADC_MAX + 1e-12
    a = adc_reading(theta, P, np.random.default_rng(3), 1.0 / ADC_MAX)
    b = adc_reading(theta, P, np.random.default_rng(3), 1.0 / ADC_MAX)
    np.testing.assert_array_equal(a, b)
    assert 0 < np.mean(a != clean) < 1
    with pytest.raises(InputError):
        adc_reading(theta, P, None, 1e-3)


# --- physics sanity --------------------------------------------------------------------------------

def _hand_equilibrium_duty(theta: float, p: HelicopterParams) -> float:
    """The torque balance written out from the masses, independently of the module."""
    moment = p.mass_motor * p.arm_motor + p.mass_lever * (p.arm_motor - p.arm_load) / 2 \
        - p.mass_load * p.load_radius  # kg·m
    torque = p.gravity * moment * math.cos(theta)  # N·m
    speed = math.sqrt(torque / p.arm_motor / p.thrust_coefficient)  # rad/s
    return speed / p.motor_speed_constant / (p.supply_voltage - p.driver_drop)


@pytest.mark.parametrize("y", [0.2, 0.3, 0.4, 0.6])
def test_equilibrium_duty_matches_torque_balance_and_holds(y):
    theta = float(angle_from_reading(y, P))
    d = float(equilibrium_duty(theta, P))
    assert d == pytest.approx(_hand_equilibrium_duty(theta, P), rel=1e-12)
    assert 0.3 < d < 0.7
    speed = P.motor_speed_constant * P.motor_voltage_max * d
    state = np.array([theta, 0.0, speed])
    np.testing.assert_allclose(derivatives(state, d, P), 0.0, atol=1e-9)
    held = simulate_open_loop(state, np.full(400, d), 0.005, P)  # 2 s
    assert np.max(np.abs(held[:, 0] - theta)) < 1e-9
    up = simulate_open_loop(state, np.full(40, d + 0.08), 0.005, P)
    down = simulate_open_loop(state, np.full(40, d - 0.08), 0.005, P)
    assert up[-1, 0] > theta + 1e-3 and down[-1, 0] < theta - 1e-3
    # a nudge smaller than the dry friction barely creeps (tanh-smoothed stiction)
    nudge = simulate_open_loop(state, np.full(40, d + 0.002), 0.005, P)
    assert 0.0 < nudge[-1, 0] - theta < 1e-3


def test_level_hover_is_near_mid_pwm_and_thrust_is_plausible():
    assert float(equilibrium_duty(0.0, P)) == pytest.approx(0.555, abs=0.01)
    assert 0.15 < P.thrust_max < 0.35  # N: 15-35 gf for an 8520-class motor with a 55 mm prop
    assert P.inertia == pytest.approx(1.163e-3, rel=1e-3)


def test_stops_hold():
    rest = rest_state(P)
    assert rest[0] == P.stop_low
    off = simulate_open_loop(rest, np.zeros(400), 0.005, P)
    assert np.all(off[:, 0] == P.stop_low) and np.all(off[:, 1] == 0.0)
    full = simulate_open_loop(rest, np.ones(600), 0.005, P)  # 3 s at full thrust
    assert np.all(full[:, 0] >= P.stop_low) and np.all(full[:, 0] <= P.stop_high)
    arrived = np.nonzero(full[:, 0] == P.stop_high)[0]
    assert arrived.size and np.all(full[arrived[0]:, 0] == P.stop_high)
    assert np.all(full[arrived[0] + 1:, 1] == 0.0)
    # too little thrust to lift: stays on the lower stop
    weak = simulate_open_loop(rest, np.full(400, 0.5 * float(equilibrium_duty(P.stop_low, P))), 0.005, P)
    assert np.all(weak[:, 0] == P.stop_low)


def test_energy_is_conserved_without_friction_and_decays_with_it():
    free = dataclasses.replace(P, viscous_friction=0.0, coulomb_friction=0.0)

    def energy(s, p):
        return 0.5 * p.inertia * s[..., 1] ** 2 + p.gravity_moment * np.sin(s[..., 0])

    s0 = np.array([-0.6, 2.0, 0.0])  # thrown upwards, motor off
    traj = simulate_open_loop(s0, np.zeros(60), 0.005, free)  # 0.3 s, stays off the stops
    assert np.all((traj[:, 0] > free.stop_low) & (traj[:, 0] < free.stop_high))
    e = energy(traj, free)
    assert np.max(np.abs(e - e[0])) < 1e-9 * abs(e[0]) + 1e-12
    damped = simulate_open_loop(s0, np.zeros(60), 0.005, P)
    ed = energy(damped, P)
    assert np.all(np.diff(ed) < 0.0)


def test_rk4_converges_at_fourth_order():
    theta0 = 0.0
    d = float(equilibrium_duty(theta0, P)) * 1.15
    s0 = np.array([theta0, 0.5, P.motor_speed_constant * P.motor_voltage_max * d / 1.15])

    def final(dt, t_end=0.4):
        s = s0.copy()
        for _ in range(round(t_end / dt)):
            s = rk4_step(s, d, dt, P)
        return s

    ref = final(1e-4)
    assert P.stop_low < ref[0] < P.stop_high and abs(ref[1]) > 0.1  # moving, off the stops
    errs = [np.max(np.abs(final(dt) - ref) / np.array([1.0, 1.0, 1000.0])) for dt in (4e-3, 2e-3, 1e-3)]
    assert errs[2] < 1e-6  # 1 ms physics steps are accurate
    assert errs[0] / errs[1] > 10 and errs[1] / errs[2] > 10  # ~16 for a 4th-order method


def test_derivatives_batch_like_single_states():
    states = np.array([[0.1, 0.5, 1500.0], [-0.7, -1.0, 300.0], [0.9, 0.0, 2500.0]])
    duties = np.array([0.2, 0.55, 0.9])
    batch = derivatives(states, duties, P)
    for i in range(3):
        np.testing.assert_allclose(batch[i], derivatives(states[i], duties[i], P), rtol=1e-15)
    stepped = rk4_step(states, duties, 1e-3, P)
    for i in range(3):
        np.testing.assert_allclose(stepped[i], rk4_step(states[i], duties[i], 1e-3, P), rtol=1e-15)


# --- closed loop with the paper's gains (Sec. IV) --------------------------------------------------

@pytest.fixture(scope="module")
def runs():
    sp = gen.step_setpoint()
    conv = gen.simulate_pid(sp, gen.H0, gen.CONVENTIONAL_GAINS, P, derivative="error",
                            derivative_tau=gen.DERIVATIVE_TAU, rng=np.random.default_rng(7),
                            sensor_noise_sigma=gen.SENSOR_NOISE_SIGMA)
    mcs_run = gen.simulate_pid(sp, gen.H0, gen.MCS_GAINS, P, derivative="mcs", mcs_h=gen.MCS_H,
                               derivative_tau=gen.DERIVATIVE_TAU, rng=np.random.default_rng(7),
                               sensor_noise_sigma=gen.SENSOR_NOISE_SIGMA)
    return conv, mcs_run


def _settled(run, tol=0.025):
    """Per step: the reading is within ``tol`` of the set point for the last 0.5 s of the segment."""
    n = run.setpoint.shape[0]
    seg = n // 5
    out = []
    for i in range(1, 5):
        y = run.measured[(i + 1) * seg - 100:(i + 1) * seg]
        out.append(bool(np.all(np.abs(y - run.setpoint[i * seg]) < tol)) and float(np.ptp(y)) < 0.02)
    return out


def test_step_sequence_is_the_papers():
    sp = gen.step_setpoint()
    assert sp.shape == (2450,)
    np.testing.assert_array_equal(sp[::490], [0.2, 0.6, 0.3, 0.6, 0.3])
    assert np.count_nonzero(np.diff(sp)) == 4


def test_conventional_pid_is_stable_with_visible_overshoot(runs):
    conv, _ = runs
    assert np.all(np.isfinite(conv.state))
    assert np.all(conv.state[:, 0] < P.stop_high)  # never slammed into the upper stop
    m = gen.step_metrics(conv)
    assert max(m.overshoot_pct) > 2.0  # visible overshoot (Fig. 7(a))
    assert max(m.overshoot_pct) < 25.0
    assert all(_settled(conv))
    assert min(m.settling_s[1:]) < 2.0  # 5 % band reached within two seconds on later steps
    assert 100.0 < m.cumulative_error < 250.0


def test_mcs_pid_is_stable_with_small_overshoot_and_less_error(runs):
    conv, mcs_run = runs
    assert mcs_run.reference[0] == mcs_run.measured[0]  # Algorithm 1: q[0] = measured state
    assert np.all(np.abs(np.diff(mcs_run.reference)) < 0.04)  # smooth: no tick moves 10 % of a step
    assert np.all(mcs_run.state[:, 0] < P.stop_high)
    m, mc = gen.step_metrics(mcs_run), gen.step_metrics(conv)
    assert max(m.overshoot_pct) < 10.0
    assert all(_settled(mcs_run))
    assert m.cumulative_error < 0.95 * mc.cumulative_error


def _linear_loop_radius(p: HelicopterParams, y0: float, gains, tau: float, h0: float = 0.005) -> float:
    """Spectral radius of the PID loop linearized about hover at reading y0 (plant held over each tick)."""
    from scipy.linalg import expm

    p = dataclasses.replace(p, coulomb_friction=0.0)  # moving lever: dry friction adds no damping
    theta = float(angle_from_reading(y0, p))
    d0 = float(equilibrium_duty(theta, p))
    x0 = np.array([theta, 0.0, p.motor_speed_constant * p.motor_voltage_max * d0])
    eps = 1e-6
    a = np.column_stack([(derivatives(x0 + eps * e, d0, p) - derivatives(x0 - eps * e, d0, p)) / (2 * eps)
                         for e in np.eye(3)])
    b = (derivatives(x0, d0 + eps, p) - derivatives(x0, d0 - eps, p)) / (2 * eps)
    m = np.zeros((4, 4))
    m[:3, :3], m[:3, 3] = a, b
    em = expm(m * h0)
    ad, bd = em[:3, :3], em[:3, 3] * 0.5  # duty = (u + 1)/2
    kp, ki, kd = gains
    span = p.pot_angle_at_one - p.pot_angle_at_zero
    # loop state (x[3], I, D, e_prev); each row: the new value as a linear map of the old state
    e = np.r_[-1.0 / span, 0, 0, 0, 0, 0]
    integ = np.r_[0, 0, 0, 1.0, 0, 0] + h0 * e
    deriv = (tau * np.r_[0, 0, 0, 0, 1.0, 0] + e - np.r_[0, 0, 0, 0, 0, 1.0]) / (tau + h0)
    u = kp * e + ki * integ + kd * deriv
    t = np.zeros((6, 6))
    t[:3, :3] = ad
    t[:3] += np.outer(bd, u)
    t[3], t[4], t[5] = integ, deriv, e
    return float(np.max(np.abs(np.linalg.eigvals(t))))


@pytest.mark.parametrize("y0", [0.2, 0.4, 0.6])
def test_linearized_loop_is_stable_only_with_the_unfiltered_derivative(y0):
    # Why the samples differentiate with a plain backward difference (generator's DERIVATIVE_TAU)
    assert _linear_loop_radius(P, y0, gen.CONVENTIONAL_GAINS, 0.0) < 1.0
    assert _linear_loop_radius(P, y0, gen.MCS_GAINS, 0.0) < 1.0
    assert _linear_loop_radius(P, y0, gen.CONVENTIONAL_GAINS, 0.02) > 1.0


def test_simulate_pid_rejects_unknown_derivative():
    with pytest.raises(InputError):
        gen.simulate_pid(np.zeros(3), 0.005, (1.0, 0.0, 0.0), P, derivative="bogus")


# --- the committed samples -------------------------------------------------------------------------

def test_helicopter_csv_is_what_the_generator_writes(tmp_path):
    text = (SAMPLES / "helicopter_telemetry.csv").read_text()
    lines = text.splitlines()
    assert lines[0] == "t,setpoint,angle,u"
    rows = np.array([[float(v) for v in line.split(",")] for line in lines[1:]])
    assert rows.shape == (2450, 4)
    np.testing.assert_allclose(rows[:, 0], np.arange(2450) * 0.005, atol=1e-9)
    np.testing.assert_array_equal(rows[:, 1], gen.step_setpoint())
    np.testing.assert_allclose(rows[:, 2] * ADC_MAX, np.round(rows[:, 2] * ADC_MAX), atol=1e-5)
    assert np.all(np.abs(rows[:, 3]) <= 1.0)
    heli_rng, _ = np.random.default_rng(gen.SEED).spawn(2)
    out = tmp_path / "h.csv"
    gen.write_helicopter_csv(out, gen.helicopter_run(heli_rng))
    if out.read_bytes() != (SAMPLES / "helicopter_telemetry.csv").read_bytes():
        # Byte-identical on the machine that generated it; elsewhere libm/SIMD may differ in the last
        # bit, which can flip an ADC count and perturb the closed loop a little -- but not more.
        new_rows = np.loadtxt(out, delimiter=",", skiprows=1)
        np.testing.assert_array_equal(new_rows[:, :2], rows[:, :2])
        assert np.max(np.abs(new_rows[:, 2] - rows[:, 2])) < 0.01, \
            "samples/helicopter_telemetry.csv is stale: run python samples/generate_samples.py"


def test_joystick_mcap_content_and_reproducibility(tmp_path):
    from mcap.reader import make_reader

    path = SAMPLES / "joystick_session.mcap"
    assert path.stat().st_size < 2_000_000
    with path.open("rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count > 0
        assert {ci.compression for ci in summary.chunk_indexes} == {"zstd"}
        topics = {c.topic: c for c in summary.channels.values()}
        assert set(topics) == {"/joy", "/attitude"}
        for c in topics.values():
            assert c.message_encoding == "json"
            assert summary.schemas[c.schema_id].encoding == "jsonschema"
        times: dict[str, list[int]] = {"/joy": [], "/attitude": []}
        for _, channel, message in reader.iter_messages(log_time_order=False):
            msg = json.loads(message.data)
            stamp = msg["header"]["stamp"]
            assert stamp["sec"] * 1_000_000_000 + stamp["nanosec"] == message.log_time
            if channel.topic == "/joy":
                assert len(msg["axes"]) == 4 and all(-1.0 <= a <= 1.0 for a in msg["axes"])
            else:
                assert abs(msg["roll"]) < 1.0 and abs(msg["pitch"]) < 1.0
            times[channel.topic].append(message.log_time)
    joy = np.diff(np.array(times["/joy"])) / 1e6
    assert np.all(joy > 0) and 19.0 < joy.mean() < 21.0 and 0.5 < joy.std() < 6.0  # ms, jittered 50 Hz
    assert (times["/joy"][-1] - times["/joy"][0]) / 1e9 == pytest.approx(60.0, abs=0.5)
    att = np.diff(np.array(times["/attitude"])) / 1e6
    assert np.allclose(att, 10.0)
    # the generator is deterministic: two runs, identical bytes
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    for out in (a, b):
        _, joy_rng = np.random.default_rng(gen.SEED).spawn(2)
        gen.write_joystick_mcap(out, joy_rng)
    assert hashlib.sha256(a.read_bytes()).digest() == hashlib.sha256(b.read_bytes()).digest()
    # ... and writes what is committed (the same messages; bytes may differ with another zstd build)
    assert _messages(a) == _messages(path), \
        "samples/joystick_session.mcap is stale: run python samples/generate_samples.py"


def _messages(path: Path) -> list[tuple[str, int, bytes]]:
    from mcap.reader import make_reader

    with path.open("rb") as fh:
        return [(c.topic, m.log_time, m.data) for _, c, m in make_reader(fh).iter_messages()]
