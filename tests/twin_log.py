"""A synthetic PX4 flight from a known rate-loop twin, as a ulog2csv folder with its parameter file.

The flight: on the ground (landed, disarmed-like zero setpoints) for ``ground_s``, then flown for the
rest but the last ``ground_s``, with pilot-like rate setpoints on every axis (steps held 0.2-1 s plus a
slow sine), closed through PX4's rate controller on the twin (:mod:`mcs_replay.sim.rate_twin_loop`), with
gyro noise. Topics and rates as a PX4 log has them: ``vehicle_rates_setpoint`` (the setpoint the
controller read, every tick), ``vehicle_angular_velocity.xyz`` (every other tick),
``actuator_controls_0.control[0..3]`` (at ``log_hz``), ``vehicle_land_detected.landed``. The log's gains
are written as a ``ulog_params`` csv file, so the fit reads them from the log like a real one.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mcs_replay.plants.rate_twin import AXES, RateTwinParams
from mcs_replay.sim import Noise, Run
from mcs_replay.sim.rate_twin_loop import simulate_rate_twin
from mcs_replay.spec import parse_filter_spec

TRUE_TWIN = RateTwinParams(
    roll_gain=180.0, roll_damping=2.0, roll_motor_tau=0.022, roll_delay=0.010, roll_bias=6.0,
    pitch_gain=160.0, pitch_damping=3.0, pitch_motor_tau=0.028, pitch_delay=0.012, pitch_bias=-4.0,
    yaw_gain=40.0, yaw_damping=6.0, yaw_motor_tau=0.040, yaw_delay=0.006, yaw_bias=1.5,
    roll_p=0.15, roll_i=0.2, roll_d=0.003, pitch_p=0.15, pitch_i=0.2, pitch_d=0.003,
    yaw_p=0.2, yaw_i=0.1, yaw_d=0.0, dgyro_cutoff=30.0, control_rate=250.0)
"""The twin the synthetic flight is flown on (a 250-class quad on PX4's default v1.12 gains)."""

PX4_PARAMS = {"MC_ROLLRATE_P": 0.15, "MC_ROLLRATE_I": 0.2, "MC_ROLLRATE_D": 0.003, "MC_ROLLRATE_FF": 0.0,
              "MC_ROLLRATE_K": 1.0, "MC_PITCHRATE_P": 0.15, "MC_PITCHRATE_I": 0.2, "MC_PITCHRATE_D": 0.003,
              "MC_PITCHRATE_FF": 0.0, "MC_PITCHRATE_K": 1.0, "MC_YAWRATE_P": 0.2, "MC_YAWRATE_I": 0.1,
              "MC_YAWRATE_D": 0.0, "MC_YAWRATE_FF": 0.0, "MC_YAWRATE_K": 1.0, "MC_RR_INT_LIM": 0.3,
              "MC_PR_INT_LIM": 0.3, "MC_YR_INT_LIM": 0.3, "IMU_DGYRO_CUTOFF": 30.0, "IMU_GYRO_RATEMAX": 250}
"""The log's parameters: the gains of :data:`TRUE_TWIN` as PX4 names them."""


def pilot_setpoints(n: int, h: float, rng: np.random.Generator, amplitude: float = 1.0) -> np.ndarray:
    """Rate setpoints, shape (n, 3), rad/s: steps held 0.2-1 s plus a slow sine, per axis."""
    out = np.zeros((n, 3))
    t = np.arange(n) * h
    for j in range(3):
        k = 0
        while k < n:
            d = max(1, int(rng.uniform(0.2, 1.0) / h))
            out[k:k + d, j] = rng.normal(0.0, amplitude * (0.5 if j == 2 else 1.0))
            k += d
        out[:, j] += 0.3 * amplitude * np.sin(2 * np.pi * 0.3 * t + j)
    return out


def write_twin_folder(folder: Path, *, duration_s: float = 60.0, ground_s: float = 2.0,
                      rate_hz: float = 250.0, log_hz: float = 125.0, seed: int = 3, noise: float = 0.02,
                      twin: RateTwinParams = TRUE_TWIN, pure_noise: bool = False,
                      name: str = "flight") -> Path:
    """Write the flight; return the folder.

    Parameters
    ----------
    folder : Path
        Created if missing.
    duration_s, ground_s : float
        The log's length and the time on the ground at each end, s.
    rate_hz, log_hz : float
        The controller's rate and the logging rate of setpoints and commands, Hz.
    seed : int
        The random setpoints' and noise's seed.
    noise : float
        Gyro noise, rad/s (in the loop and on the logged rate).
    twin : RateTwinParams
        The vehicle.
    pure_noise : bool
        Log noise instead of the flight's rate and command (a log that fits no twin).
    name : str
        The log's name (the files' prefix).
    """
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    h = 1.0 / rate_hz
    n = round(duration_s * rate_hz)
    t_us = 1_000_000 + np.round(np.arange(n) * h * 1e6).astype(np.int64)
    g = round(ground_s * rate_hz)
    sp = pilot_setpoints(n, h, rng)
    sp[:g] = 0.0
    sp[n - g:] = 0.0
    # the loop runs from take-off to touch-down only: on the ground PX4 holds the rate integrator (it updates
    # it only when not landed) and resets it at arming, and the ground holds the vehicle, so a flight starts
    # from rest with the integrator at 0, whatever the twin's bias
    air = slice(g, n - g)
    batch = simulate_rate_twin({f"{a}_rate": sp[air, j] for j, a in enumerate(AXES)}, h,
                               [Run("px4", parse_filter_spec("fd:tau=0"), {"kff": 0.0})], params=twin,
                               noise=Noise(sensor=noise, seed=seed))
    rate = np.zeros((n, 3))
    cmd = np.zeros((n, 3))
    rate[air] = np.stack([batch.signals[f"{a}_rate"][0] for a in AXES], axis=1)
    cmd[air] = np.stack([batch.signals[f"u_{a}"][0] for a in AXES], axis=1)
    rate += rng.normal(0.0, noise, (n, 3))
    if pure_noise:
        rate = rng.normal(0.0, 0.5, (n, 3))
        cmd = rng.normal(0.0, 0.1, (n, 3))
    step = max(1, round(rate_hz / log_hz))
    logged = np.arange(0, n, step)
    every2 = np.arange(0, n, 2)
    thrust = np.where((np.arange(n) >= g) & (np.arange(n) < n - g), 0.45, 0.0)

    def write(topic: str, rows: np.ndarray, cols: list[str], values: np.ndarray) -> None:
        lines = [",".join(["timestamp", *cols])]
        for i, r in zip(rows, values, strict=True):
            lines.append(",".join([str(int(t_us[i])), *(repr(float(v)) for v in r)]))
        (folder / f"{name}_{topic}_0.csv").write_text("\n".join(lines) + "\n")

    every = np.arange(n)  # the setpoint as the controller read it, every tick (a decimated log of it would
    # move its steps by up to a logging interval, which the fit would take for delay)
    write("vehicle_rates_setpoint", every, ["roll", "pitch", "yaw", "thrust_body[0]", "thrust_body[1]",
                                            "thrust_body[2]"],
          np.column_stack([sp, np.zeros(n), np.zeros(n), -thrust]))
    write("vehicle_angular_velocity", every2, ["xyz[0]", "xyz[1]", "xyz[2]"], rate[every2])
    write("actuator_controls_0", logged, ["control[0]", "control[1]", "control[2]", "control[3]"],
          np.column_stack([cmd[logged], thrust[logged]]))
    land = np.array([0, g, n - g])
    write("vehicle_land_detected", land, ["landed"], np.array([[1.0], [0.0], [1.0]]))
    (folder / f"{name}_params.csv").write_text("".join(f"{k},{v}\n" for k, v in PX4_PARAMS.items()))
    return folder
