"""Regenerate the synthetic sample logs next to this script, byte for byte.

    python samples/generate_samples.py

writes ``helicopter_telemetry.csv`` (the 1-DOF helicopter of the paper's
Section IV under its conventional PID, simulated), ``joystick_session.mcap``
(a synthetic pilot joystick session with a simulated attitude response, JSON)
and ``joystick_session_ros2.mcap`` (the same session as a ROS 2 bag: CDR
``sensor_msgs/msg/Joy`` and ``geometry_msgs/msg/PoseStamped``) and
``attitude_session_protobuf.mcap`` (the same session as a robot publishing
Foxglove protobuf messages: the attitude command and the measured attitude,
each a ``foxglove.PoseInFrame``). Every
random number comes from ``numpy.random.default_rng(SEED)``-derived streams and
no wall-clock time is written, so two runs give identical files.

The module also holds the minimal PID loop (:func:`simulate_pid`) used to make
the helicopter sample and by ``tests/test_helicopter_plant.py``. It is a
scaffold for the samples, not the controller core: the physics lives in
:mod:`mcs_replay.plants.helicopter` and is only called from here.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
from pathlib import Path
from typing import NamedTuple

import numpy as np

HERE = Path(__file__).resolve().parent
if str(HERE.parent) not in sys.path:  # run as a script from a source checkout
    sys.path.insert(0, str(HERE.parent))

from mcs_replay.exceptions import InputError  # noqa: E402
from mcs_replay.filters import mcs  # noqa: E402
from mcs_replay.orientation import euler_to_quaternion  # noqa: E402
from mcs_replay.plants.helicopter import (  # noqa: E402
    ADC_MAX,
    HelicopterParams,
    adc_reading,
    rest_state,
    rk4_step,
)

SEED = 20221124
"""Master seed (the paper's DOI date, 2022-11-24); each sample draws from its own child stream."""

H0 = 0.005
"""Controller tick period of the rig, s (paper, Sec. IV: 200 Hz)."""
DURATION = 12.25
"""Length of the paper's step experiment, s."""
STEP_LEVELS = (0.2, 0.6, 0.3, 0.6, 0.3)
"""Set points of the paper's step experiment, normalized pot reading, in equal segments."""
CONVENTIONAL_GAINS = (28.0, 2.5, 15.0)
"""(kp, ki, kd) of the paper's conventional PID (Sec. IV)."""
MCS_GAINS = (45.0, 4.5, 20.0)
"""(kp, ki, kd) of the paper's MCS-based PID (Sec. IV)."""
MCS_H = 0.05
"""The MCS horizon h the paper used on the helicopter, s."""
SENSOR_NOISE_SIGMA = 1.0 / ADC_MAX
"""Analog noise on the normalized pot reading before the ADC: 1 LSB rms."""
DERIVATIVE_TAU = 0.0
"""Time constant τ of the derivative filter s/(1 + τ s), s; 0 = plain backward difference (used here).

On this plant the paper's gains leave a lightly damped ~4.5 Hz mode (ζ ≈ 0.09 with
the backward difference); a derivative filter with τ >= 5 ms pushes it onto or
outside the unit circle (τ = 0.02 s, Table II's τ1, gives a saturation-bounded
limit cycle), so the samples differentiate without a filter.
"""
SUBSTEPS = 5
"""RK4 steps per 5 ms tick: 1 ms physics steps."""


# --------------------------------------------------------------------------------------------------
# Minimal closed loop (scaffold for the samples and tests; not the controller core)
# --------------------------------------------------------------------------------------------------

def step_setpoint(levels: tuple[float, ...] = STEP_LEVELS, duration: float = DURATION,
                  h0: float = H0) -> np.ndarray:
    """The paper's step sequence sampled at the ticks: equal segments, one level each.

    Parameters
    ----------
    levels : tuple of float
        The set points in order, normalized reading.
    duration : float
        Total length, s.
    h0 : float
        Tick period, s.

    Returns
    -------
    numpy.ndarray
        Shape (n,), n = round(duration / h0): the set point at tick k (t = k h0).
    """
    n = round(duration / h0)
    seg = n // len(levels)
    idx = np.minimum(np.arange(n) // seg, len(levels) - 1)
    return np.asarray(levels, dtype=np.float64)[idx]


def pwm_duty(u: float) -> float:
    """Eq. (25) with the paper's constants, then the 12-bit PWM register: u in [-1, 1] -> duty.

    ``PWM = (PWMmax - PWMmin)/(umax - umin) u + PWMnull`` with 1, 0, 1, -1, 0.5,
    i.e. ``(u + 1)/2``, multiplied by 4095 and rounded (the paper's "multiplied
    by 2^12 - 1"), so the duty is a multiple of 1/4095.

    Parameters
    ----------
    u : float
        Controller output, dimensionless, in [-1, 1].

    Returns
    -------
    float
        Duty cycle in [0, 1].
    """
    pwm = (1.0 - 0.0) / (1.0 - (-1.0)) * u + 0.5
    return round(min(max(pwm, 0.0), 1.0) * ADC_MAX) / ADC_MAX


class ClosedLoop(NamedTuple):
    """One closed-loop run, one row per controller tick.

    Attributes
    ----------
    t : numpy.ndarray
        Shape (n,): tick time, s, from 0.
    setpoint : numpy.ndarray
        Shape (n,): the raw set point, normalized reading.
    reference : numpy.ndarray
        Shape (n,): what the controller tracked (the set point, or MCS's q).
    measured : numpy.ndarray
        Shape (n,): the ADC reading the controller used, normalized (multiples of 1/4095).
    u : numpy.ndarray
        Shape (n,): the controller output sent, in [-1, 1].
    duty : numpy.ndarray
        Shape (n,): the PWM duty applied over the tick, in [0, 1].
    state : numpy.ndarray
        Shape (n, 3): the true plant state at the tick (theta rad, omega rad/s, motor speed rad/s).
    """

    t: np.ndarray
    setpoint: np.ndarray
    reference: np.ndarray
    measured: np.ndarray
    u: np.ndarray
    duty: np.ndarray
    state: np.ndarray


def simulate_pid(setpoint: np.ndarray, h0: float, gains: tuple[float, float, float],
                 params: HelicopterParams, *, derivative: str = "error", derivative_tau: float = 0.0,
                 mcs_h: float = MCS_H, substeps: int = SUBSTEPS, rng: np.random.Generator | None = None,
                 sensor_noise_sigma: float = 0.0, state0: np.ndarray | None = None) -> ClosedLoop:
    """Close the loop around the helicopter with the paper's PID, one tick at a time.

    At tick k the controller reads the ADC (``y[k]``), computes ``u[k]``,
    and the duty ``pwm_duty(u[k])`` is held until tick k+1 while the plant is
    integrated with ``substeps`` RK4 steps. With ``e[k] = r[k] - y[k]``::

        I[k] = I[k-1] + h0 e[k]                     (forward Euler, no anti-windup)
        u[k] = clip(kp e[k] + ki I[k] + kd D[k], -1, 1)

    ``derivative="error"`` (conventional PID): ``r = setpoint`` and ``D`` is
    the derivative of the error, through ``s/(1 + τ s)`` discretized by
    backward Euler, ``D[k] = (τ D[k-1] + e[k] - e[k-1]) / (τ + h0)`` -- with
    τ = 0 the plain backward difference ``(e[k] - e[k-1])/h0``.
    ``derivative="mcs"`` (MCS-based PID): ``r = q`` of the MCS generator run
    with horizon ``mcs_h`` from ``q[0] = y[0]``, and ``D = q̇[k] - ẏ[k]``
    with ``ẏ`` the same filtered difference of the reading. No feed-forward
    (the paper uses none on the helicopter). Both start with ``e[-1] = e[0]``,
    ``I = 0``.

    Parameters
    ----------
    setpoint : numpy.ndarray
        Shape (n,): the set point at each tick, normalized reading.
    h0 : float
        Tick period, s.
    gains : tuple of float
        (kp, ki, kd) on the normalized error: 1, 1/s, s.
    params : HelicopterParams
        The plant.
    derivative : {"error", "mcs"}
        Which PID (above).
    derivative_tau : float
        τ of the derivative filter, s; 0 = backward difference.
    mcs_h : float
        MCS horizon h, s (``derivative="mcs"`` only).
    substeps : int
        RK4 steps per tick.
    rng : numpy.random.Generator, optional
        Noise source; needed when ``sensor_noise_sigma`` > 0.
    sensor_noise_sigma : float
        Analog noise on the normalized reading before the 12-bit ADC.
    state0 : numpy.ndarray, optional
        Shape (3,): the initial state; default the motor off, lever on its stop.

    Returns
    -------
    ClosedLoop
        Every tick's signals.

    Raises
    ------
    InputError
        If ``derivative`` is neither "error" nor "mcs".
    """
    if derivative not in ("error", "mcs"):
        raise InputError(f"derivative must be 'error' or 'mcs', got {derivative!r}", where="simulate_pid")
    kp, ki, kd = (float(g) for g in gains)
    sp = np.asarray(setpoint, dtype=np.float64)
    n = sp.shape[0]
    s = rest_state(params) if state0 is None else np.array(state0, dtype=np.float64)
    dt = h0 / substeps
    tau = float(derivative_tau)
    ref = np.empty(n)
    meas = np.empty(n)
    u_out = np.empty(n)
    duty_out = np.empty(n)
    states = np.empty((n, 3))
    q = qd = None
    integral = 0.0
    dfilt = 0.0
    prev = 0.0
    for k in range(n):
        states[k] = s
        y = float(adc_reading(s[0], params, rng, sensor_noise_sigma))
        if derivative == "mcs":
            if q is None:
                q, qd, _ = mcs(sp, h0, h=mcs_h, q0=y)
            r = float(q[k])
            track = y  # differentiate the measurement; q̇ comes from the spline
        else:
            r = float(sp[k])
            track = r - y  # differentiate the error
        if k == 0:
            prev = track
        dfilt = (tau * dfilt + (track - prev)) / (tau + h0)
        prev = track
        e = r - y
        d_term = float(qd[k]) - dfilt if derivative == "mcs" else dfilt
        integral += h0 * e
        u = min(max(kp * e + ki * integral + kd * d_term, -1.0), 1.0)
        duty = pwm_duty(u)
        ref[k], meas[k], u_out[k], duty_out[k] = r, y, u, duty
        for _ in range(substeps):
            s = rk4_step(s, duty, dt, params)
    t = np.arange(n) * h0
    return ClosedLoop(t, sp.copy(), ref, meas, u_out, duty_out, states)


class StepMetrics(NamedTuple):
    """Step-response figures of one closed-loop run of the step sequence.

    Attributes
    ----------
    overshoot_pct : tuple of float
        Per step after the first segment: peak excursion past the new set
        point, % of the step size (0 if none).
    settling_s : tuple of float
        Per step: time after the step until the reading stays within
        ``band`` x step size of the set point, s (the segment length if never).
    cumulative_error : float
        The paper's figure as we read it: the sum over ticks of |setpoint - reading|, normalized units.
    """

    overshoot_pct: tuple[float, ...]
    settling_s: tuple[float, ...]
    cumulative_error: float


def step_metrics(run: ClosedLoop, segments: int = len(STEP_LEVELS), band: float = 0.05) -> StepMetrics:
    """Overshoot, settling time and cumulative error of a run of the step sequence.

    Parameters
    ----------
    run : ClosedLoop
        A run of :func:`step_setpoint`'s sequence.
    segments : int
        Number of equal segments.
    band : float
        Settling band, fraction of the step size.

    Returns
    -------
    StepMetrics
        The figures for the steps into segments 2..``segments``.
    """
    n = run.setpoint.shape[0]
    seg = n // segments
    h0 = float(run.t[1] - run.t[0])
    overs, settles = [], []
    for i in range(1, segments):
        a, b = i * seg, min((i + 1) * seg, n)
        old, new = run.setpoint[a - 1], run.setpoint[a]
        size = abs(new - old)
        y = run.measured[a:b]
        past = np.sign(new - old) * (y - new)
        overs.append(float(max(0.0, past.max()) / size * 100.0))
        outside = np.nonzero(np.abs(y - new) > band * size)[0]
        settles.append(float((outside[-1] + 1) * h0) if outside.size else 0.0)
    cum = float(np.sum(np.abs(run.setpoint - run.measured)))
    return StepMetrics(tuple(overs), tuple(settles), cum)


# --------------------------------------------------------------------------------------------------
# helicopter_telemetry.csv
# --------------------------------------------------------------------------------------------------

def helicopter_run(rng: np.random.Generator, params: HelicopterParams | None = None) -> ClosedLoop:
    """The run behind ``helicopter_telemetry.csv``: the conventional PID on the step sequence.

    Parameters
    ----------
    rng : numpy.random.Generator
        The sensor-noise stream.
    params : HelicopterParams, optional
        The plant; default ``HelicopterParams()``.

    Returns
    -------
    ClosedLoop
        2450 ticks at 200 Hz.
    """
    p = HelicopterParams() if params is None else params
    return simulate_pid(step_setpoint(), H0, CONVENTIONAL_GAINS, p, derivative="error",
                        derivative_tau=DERIVATIVE_TAU, substeps=SUBSTEPS, rng=rng,
                        sensor_noise_sigma=SENSOR_NOISE_SIGMA)


def _num(x: float) -> str:
    return format(float(x), ".10g")


def write_helicopter_csv(path: Path, run: ClosedLoop) -> None:
    """Write ``t,setpoint,angle,u`` (s, normalized, normalized, dimensionless), one row per tick.

    Parameters
    ----------
    path : pathlib.Path
        The file to write.
    run : ClosedLoop
        The run; ``angle`` is its ADC reading.
    """
    lines = ["t,setpoint,angle,u"]
    for k in range(run.t.shape[0]):
        lines.append(f"{k * H0:.3f},{_num(run.setpoint[k])},{_num(run.measured[k])},{_num(run.u[k])}")
    path.write_bytes(("\n".join(lines) + "\n").encode("ascii"))


# --------------------------------------------------------------------------------------------------
# joystick_session.mcap
# --------------------------------------------------------------------------------------------------

JOY_RATE = 50.0
"""Nominal /joy rate, Hz."""
ATT_RATE = 100.0
"""/attitude rate, Hz."""
SESSION = 60.0
"""Session length, s."""
START_NS = 1_700_000_000_000_000_000
"""Fixed epoch of the session (2023-11-14T22:13:20Z); no wall clock is read."""
ANGLE_SCALE = 0.5
"""Stick deflection 1 commands this attitude, rad (roll, pitch) or this yaw rate, rad/s."""
WN = 12.0
"""Natural frequency of the simulated attitude loop, rad/s."""
ZETA = 0.6
"""Damping ratio of the simulated attitude loop."""

JOY_SCHEMA = {
    "title": "sensor_msgs/Joy",
    "description": "Joystick state, like ROS 2 sensor_msgs/msg/Joy (JSON-encoded).",
    "type": "object",
    "properties": {
        "header": {
            "type": "object",
            "properties": {
                "stamp": {
                    "type": "object",
                    "properties": {"sec": {"type": "integer"}, "nanosec": {"type": "integer"}},
                    "required": ["sec", "nanosec"],
                },
                "frame_id": {"type": "string"},
            },
            "required": ["stamp"],
        },
        "axes": {
            "type": "array",
            "description": "[roll, pitch, yaw, throttle], each in [-1, 1]",
            "items": {"type": "number", "minimum": -1, "maximum": 1},
            "minItems": 4,
            "maxItems": 4,
        },
        "buttons": {"type": "array", "items": {"type": "integer", "minimum": 0, "maximum": 1}},
    },
    "required": ["header", "axes", "buttons"],
}

ATTITUDE_SCHEMA = {
    "title": "Attitude",
    "description": "Measured vehicle attitude, Euler angles in rad (yaw wrapped to [-pi, pi)).",
    "type": "object",
    "properties": {
        "header": JOY_SCHEMA["properties"]["header"],
        "roll": {"type": "number"},
        "pitch": {"type": "number"},
        "yaw": {"type": "number"},
    },
    "required": ["header", "roll", "pitch", "yaw"],
}


def stick_commands(t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Noise-free stick positions of the synthetic session.

    A scripted sequence per axis of holds, flicks (steps out and back within
    0.2-0.6 s), larger steps and ramps, at random times from ``rng``; the
    throttle is a slow profile around mid-stick.

    Parameters
    ----------
    t : numpy.ndarray
        Shape (n,): time from the session start, s (any sampling).
    rng : numpy.random.Generator
        Chooses the events (draw order fixed, so the profile is reproducible).

    Returns
    -------
    numpy.ndarray
        Shape (n, 4): roll, pitch, yaw, throttle in [-1, 1].
    """
    out = np.zeros((t.shape[0], 4))
    for axis in range(3):
        x = np.zeros_like(t)
        clock = 1.0 + rng.uniform(0.0, 1.0)
        level = 0.0
        while clock < SESSION - 2.0:
            kind = rng.choice(["flick", "step", "ramp", "hold"], p=[0.35, 0.25, 0.25, 0.15])
            if kind == "flick":
                amp = rng.choice([-1.0, 1.0]) * rng.uniform(0.4, 1.0)
                width = rng.uniform(0.2, 0.6)
                sel = (t >= clock) & (t < clock + width)
                x[sel] = level + amp
                clock += width
            elif kind == "step":
                new = rng.uniform(-0.6, 0.6)
                sel = t >= clock
                x[sel] = new
                level = new
            elif kind == "ramp":
                dur = rng.uniform(0.8, 3.0)
                new = rng.uniform(-0.8, 0.8)
                sel = (t >= clock) & (t < clock + dur)
                x[sel] = level + (new - level) * (t[sel] - clock) / dur
                x[t >= clock + dur] = new
                level = new
                clock += dur
            else:
                x[t >= clock] = level
            clock += rng.uniform(0.8, 3.5)
            if rng.uniform() < 0.3:  # return to centre now and then
                x[t >= clock] = 0.0
                level = 0.0
        out[:, axis] = x
    out[:, 3] = 0.1 + 0.25 * np.sin(2.0 * np.pi * t / 41.0) + 0.1 * np.sin(2.0 * np.pi * t / 13.0)
    return np.clip(out, -1.0, 1.0)


def joy_times(rng: np.random.Generator) -> np.ndarray:
    """Receive times of the /joy messages: 50 Hz with a few ms of jitter, strictly increasing.

    Parameters
    ----------
    rng : numpy.random.Generator
        Jitter source.

    Returns
    -------
    numpy.ndarray
        Shape (n,), int64: ns since the session start.
    """
    n = int(SESSION * JOY_RATE)
    nominal = np.arange(n) * (1e9 / JOY_RATE)
    jitter = rng.normal(0.0, 1.5e6, n) + rng.exponential(0.7e6, n)  # ~1.5 ms gaussian + late deliveries
    t = np.round(nominal + np.clip(jitter, -5e6, 8e6)).astype(np.int64)
    t[0] = max(t[0], 0)
    for k in range(1, n):  # never backwards, at least 1 ms apart
        t[k] = max(t[k], t[k - 1] + 1_000_000)
    return t


def attitude_response(t_att: np.ndarray, joy_t: np.ndarray, joy_axes: np.ndarray,
                      rng: np.random.Generator) -> np.ndarray:
    """Simulated measured attitude: a second-order closed loop driven by the last received stick.

    Roll and pitch follow ``ANGLE_SCALE * stick`` through
    ``wn² / (s² + 2 ζ wn s + wn²)``; yaw follows a commanded rate
    ``ANGLE_SCALE * stick`` (rad/s) through the same filter, integrated and
    wrapped to [-π, π). Integrated exactly (zero-order hold on the command) on
    a 1 ms grid, then sampled at the attitude times with ~2 mrad of noise.

    Parameters
    ----------
    t_att : numpy.ndarray
        Shape (m,), int64: attitude sample times, ns since the session start.
    joy_t : numpy.ndarray
        Shape (n,), int64: /joy receive times, ns.
    joy_axes : numpy.ndarray
        Shape (n, 4): the axes as published (noisy).
    rng : numpy.random.Generator
        Measurement-noise source.

    Returns
    -------
    numpy.ndarray
        Shape (m, 3): roll, pitch, yaw, rad.
    """
    from scipy.linalg import expm

    dt = 1e-3
    grid_ns = np.arange(0, int(t_att[-1]) + 1_000_000, 1_000_000, dtype=np.int64)
    idx = np.searchsorted(joy_t, grid_ns, side="right") - 1
    cmd = np.where(idx[:, None] >= 0, joy_axes[np.maximum(idx, 0), :3], 0.0) * ANGLE_SCALE
    a = np.array([[0.0, 1.0], [-WN * WN, -2.0 * ZETA * WN]])
    b = np.array([0.0, WN * WN])
    m = np.zeros((3, 3))
    m[:2, :2] = a
    m[:2, 2] = b
    em = expm(m * dt)
    ad, bd = em[:2, :2], em[:2, 2]
    x = np.zeros((3, 2))
    resp = np.empty((grid_ns.shape[0], 3))
    for k in range(grid_ns.shape[0]):
        resp[k] = x[:, 0]
        x = x @ ad.T + cmd[k][:, None] * bd[None, :]
    yaw = np.concatenate(([0.0], np.cumsum(resp[:-1, 2]) * dt))
    att = np.column_stack((resp[:, 0], resp[:, 1], yaw))
    pick = (t_att // 1_000_000).astype(np.int64)
    out = att[pick] + rng.normal(0.0, 2.0e-3, (t_att.shape[0], 3))
    out[:, 2] = (out[:, 2] + math.pi) % (2.0 * math.pi) - math.pi
    return out


def _stamp(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


class JoystickSession(NamedTuple):
    """The synthetic joystick session behind both joystick samples (JSON and ROS 2).

    Attributes
    ----------
    joy_t : numpy.ndarray
        Shape (n,), int64: /joy stamps, ns since the session start.
    axes : numpy.ndarray
        Shape (n, 4): roll, pitch, yaw, throttle sticks as published, in [-1, 1], 4 decimals.
    buttons : numpy.ndarray
        Shape (n, 8), int64: 0/1.
    att_t : numpy.ndarray
        Shape (m,), int64: attitude stamps, ns since the session start (every 10 ms from 3 ms).
    att : numpy.ndarray
        Shape (m, 3): measured roll, pitch, yaw, rad (yaw wrapped to [-π, π)).
    """

    joy_t: np.ndarray
    axes: np.ndarray
    buttons: np.ndarray
    att_t: np.ndarray
    att: np.ndarray


def joystick_session(rng: np.random.Generator) -> JoystickSession:
    """Draw the synthetic session: stick events, /joy jitter, sensor noise, button presses, attitude.

    Parameters
    ----------
    rng : numpy.random.Generator
        The joystick child stream; split here into five streams (commands, jitter, stick
        noise, attitude noise, buttons) in a fixed order.

    Returns
    -------
    JoystickSession
        The session's samples.
    """
    rng_cmd, rng_jit, rng_noise, rng_att, rng_btn = rng.spawn(5)
    joy_t = joy_times(rng_jit)
    axes = stick_commands(joy_t / 1e9, rng_cmd)
    axes = np.clip(axes + rng_noise.normal(0.0, 0.004, axes.shape), -1.0, 1.0)
    axes = np.round(axes, 4)
    buttons = np.zeros((joy_t.shape[0], 8), dtype=np.int64)
    for _ in range(12):  # short presses
        k = int(rng_btn.integers(0, joy_t.shape[0] - 20))
        buttons[k:k + int(rng_btn.integers(3, 15)), int(rng_btn.integers(0, 8))] = 1
    att_t = np.arange(0, int(SESSION * 1e9), int(1e9 / ATT_RATE), dtype=np.int64) + 3_000_000
    att = attitude_response(att_t, joy_t, axes, rng_att)
    return JoystickSession(joy_t, axes, buttons, att_t, att)


def write_joystick_mcap(path: Path, rng: np.random.Generator) -> None:
    """Write the synthetic joystick session: /joy (~50 Hz) and /attitude (100 Hz), JSON, zstd chunks.

    Parameters
    ----------
    path : pathlib.Path
        The file to write.
    rng : numpy.random.Generator
        Source of the stick events, jitter and noise.
    """
    from mcap.writer import CompressionType, Writer

    joy_t, axes, buttons, att_t, att = joystick_session(rng)
    events = [(int(t), 0, k) for k, t in enumerate(joy_t)] + [(int(t), 1, k) for k, t in enumerate(att_t)]
    events.sort()
    with path.open("wb") as fh:
        writer = Writer(fh, compression=CompressionType.ZSTD, chunk_size=256 * 1024)
        writer.start(profile="", library="mcs-replay samples/generate_samples.py")
        joy_schema = writer.register_schema("sensor_msgs/Joy", "jsonschema",
                                            json.dumps(JOY_SCHEMA, sort_keys=True).encode())
        att_schema = writer.register_schema("Attitude", "jsonschema",
                                            json.dumps(ATTITUDE_SCHEMA, sort_keys=True).encode())
        joy_ch = writer.register_channel("/joy", "json", joy_schema)
        att_ch = writer.register_channel("/attitude", "json", att_schema)
        seq = [0, 0]
        for t, which, k in events:
            stamp_ns = START_NS + t
            if which == 0:
                msg = {"header": {"stamp": _stamp(stamp_ns), "frame_id": "joy"},
                       "axes": [float(v) for v in axes[k]], "buttons": [int(v) for v in buttons[k]]}
                ch = joy_ch
            else:
                msg = {"header": {"stamp": _stamp(stamp_ns), "frame_id": "base_link"},
                       "roll": round(float(att[k, 0]), 6), "pitch": round(float(att[k, 1]), 6),
                       "yaw": round(float(att[k, 2]), 6)}
                ch = att_ch
            writer.add_message(ch, log_time=stamp_ns, publish_time=stamp_ns, sequence=seq[which],
                               data=json.dumps(msg, separators=(",", ":")).encode())
            seq[which] += 1
        writer.finish()


# --------------------------------------------------------------------------------------------------
# joystick_session_ros2.mcap
# --------------------------------------------------------------------------------------------------

ROS2_SEPARATOR = "=" * 80
"""The line between the definitions of a rosbag2 schema (``ros2msg``: the type, then each dependency)."""

ROS2_TIME = """\
# This message communicates ROS Time defined here:
# https://design.ros2.org/articles/clock_and_time.html

# The seconds component, valid over all int32 values.
int32 sec

# The nanoseconds component, valid in the range [0, 1e9), to be added to the seconds component.
# e.g.
# The time -1.7 seconds is represented as {sec: -2, nanosec: 3e8}
# The time 1.7 seconds is represented as {sec: 1, nanosec: 7e8}
uint32 nanosec
"""
ROS2_HEADER = """\
# Standard metadata for higher-level stamped data types.
# This is generally used to communicate timestamped data
# in a particular coordinate frame.

# Two-integer timestamp that is expressed as seconds and nanoseconds.
builtin_interfaces/Time stamp

# Transform frame with which this data is associated.
string frame_id
"""
ROS2_JOY = """\
# Reports the state of a joystick's axes and buttons.

# The timestamp is the time at which data is received from the joystick.
std_msgs/Header header

# The axes measurements from a joystick.
float32[] axes

# The buttons measurements from a joystick.
int32[] buttons
"""
ROS2_POSE_STAMPED = """\
# A Pose with reference coordinate frame and timestamp

std_msgs/Header header
Pose pose
"""
ROS2_POSE = """\
# A representation of pose in free space, composed of position and orientation.

Point position
Quaternion orientation
"""
ROS2_POINT = """\
# This contains the position of a point in free space
float64 x
float64 y
float64 z
"""
ROS2_QUATERNION = """\
# This represents an orientation in free space in quaternion form.

float64 x 0
float64 y 0
float64 z 0
float64 w 1
"""


def ros2_msgdef(text: str, dependencies: list[tuple[str, str]]) -> str:
    """A ROS 2 message definition as rosbag2 stores it in a ``ros2msg`` schema.

    The type's own ``.msg`` text, then for each type it uses (depth first, each
    once) a line of 80 ``=``, ``MSG: pkg/Type`` and that type's text.

    Parameters
    ----------
    text : str
        The ``.msg`` text of the type.
    dependencies : list of (str, str)
        ``(pkg/Type, .msg text)`` of every type it uses, directly or not.

    Returns
    -------
    str
        The concatenated definition.
    """
    parts = [text.rstrip("\n")]
    for name, body in dependencies:
        parts.append(f"{ROS2_SEPARATOR}\nMSG: {name}\n{body.rstrip(chr(10))}")
    return "\n".join(parts) + "\n"


JOY_MSGDEF = ros2_msgdef(ROS2_JOY, [("std_msgs/Header", ROS2_HEADER), ("builtin_interfaces/Time", ROS2_TIME)])
"""``sensor_msgs/msg/Joy`` with its dependencies, as rosbag2 writes it."""
POSE_STAMPED_MSGDEF = ros2_msgdef(ROS2_POSE_STAMPED, [
    ("std_msgs/Header", ROS2_HEADER), ("builtin_interfaces/Time", ROS2_TIME),
    ("geometry_msgs/Pose", ROS2_POSE), ("geometry_msgs/Point", ROS2_POINT),
    ("geometry_msgs/Quaternion", ROS2_QUATERNION)])
"""``geometry_msgs/msg/PoseStamped`` with its dependencies, as rosbag2 writes it."""
HOVER_POSITION = (0.0, 0.0, 1.0)
"""The /pose position of the ROS 2 sample, m: held (the session simulates attitude only)."""


def quaternion_zyx(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Unit quaternions of Z-Y-X Euler angles, body to world, shape (n, 4): w, x, y, z (the package's own
    :func:`mcs_replay.orientation.euler_to_quaternion`)."""
    return euler_to_quaternion(roll, pitch, yaw)


def recorder_log_times(stamps: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """When a recorder logs messages stamped ``stamps``: 1 ms plus an exponential delay, in order.

    Parameters
    ----------
    stamps : numpy.ndarray
        Shape (n,), int64: the messages' header stamps, ns, increasing.
    rng : numpy.random.Generator
        Delay source.

    Returns
    -------
    numpy.ndarray
        Shape (n,), int64, ns: ``stamp + 1 ms + Exp(0.5 ms)`` (capped at 4 ms), strictly
        increasing (one publisher, delivered in order).
    """
    delay = 1_000_000 + np.minimum(rng.exponential(0.5e6, stamps.shape[0]), 3e6)
    t = stamps + np.round(delay).astype(np.int64)
    for k in range(1, t.shape[0]):
        t[k] = max(t[k], t[k - 1] + 1)
    return t


def write_joystick_ros2_mcap(path: Path, rng: np.random.Generator) -> None:
    """Write the joystick session as a ROS 2 bag would: ``sensor_msgs/msg/Joy`` and a ``PoseStamped``.

    The same session as :func:`write_joystick_mcap` (give it the same stream):
    /joy carries the same sticks (as float32) and buttons, /pose the same
    measured attitude as a quaternion (Z-Y-X of roll, pitch, yaw), at a held
    position. Header stamps are the JSON sample's stamps; each log_time is
    its stamp plus a small recorder delay, so ``--time-source header`` and
    ``log`` differ by about 1.5 ms.

    Parameters
    ----------
    path : pathlib.Path
        The file to write (CDR messages, ``ros2msg`` schemas, zstd chunks).
    rng : numpy.random.Generator
        The joystick stream (as for the JSON sample); one more child of it draws the delays.
    """
    from mcap.writer import CompressionType
    from mcap_ros2.writer import Writer

    joy_t, axes, buttons, att_t, att = joystick_session(rng)
    rng_delay = rng.spawn(1)[0]
    rng_joy_delay, rng_pose_delay = rng_delay.spawn(2)
    joy_stamp = START_NS + joy_t
    pose_stamp = START_NS + att_t
    joy_log = recorder_log_times(joy_stamp, rng_joy_delay)
    pose_log = recorder_log_times(pose_stamp, rng_pose_delay)
    q = quaternion_zyx(att[:, 0].round(6), att[:, 1].round(6), att[:, 2].round(6))
    events = ([(int(t), 0, k) for k, t in enumerate(joy_log)]
              + [(int(t), 1, k) for k, t in enumerate(pose_log)])
    events.sort()
    with path.open("wb") as fh:
        writer = Writer(fh, chunk_size=256 * 1024, compression=CompressionType.ZSTD)
        joy_schema = writer.register_msgdef("sensor_msgs/msg/Joy", JOY_MSGDEF)
        pose_schema = writer.register_msgdef("geometry_msgs/msg/PoseStamped", POSE_STAMPED_MSGDEF)
        seq = [0, 0]
        px, py, pz = HOVER_POSITION
        for t, which, k in events:
            if which == 0:
                msg = {"header": {"stamp": _stamp(int(joy_stamp[k])), "frame_id": "joy"},
                       "axes": [float(v) for v in axes[k]], "buttons": [int(v) for v in buttons[k]]}
                writer.write_message("/joy", joy_schema, msg, log_time=t, publish_time=t, sequence=seq[0])
            else:
                w, x, y, z = (float(v) for v in q[k])
                msg = {"header": {"stamp": _stamp(int(pose_stamp[k])), "frame_id": "map"},
                       "pose": {"position": {"x": px, "y": py, "z": pz},
                                "orientation": {"x": x, "y": y, "z": z, "w": w}}}
                writer.write_message("/pose", pose_schema, msg, log_time=t, publish_time=t, sequence=seq[1])
            seq[which] += 1
        writer.finish()


# --------------------------------------------------------------------------------------------------
# attitude_session_protobuf.mcap


def attitude_command(joy_t: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """The attitude the sticks command: roll and pitch ``ANGLE_SCALE * stick``, yaw the integral of
    the commanded yaw rate ``ANGLE_SCALE * stick`` (rad/s, held between /joy messages), wrapped.

    Parameters
    ----------
    joy_t : numpy.ndarray
        Shape (n,), int64: /joy stamps, ns since the session start.
    axes : numpy.ndarray
        Shape (n, 4): the sticks as published.

    Returns
    -------
    numpy.ndarray
        Shape (n, 3): roll, pitch, yaw commanded at each /joy stamp, rad.
    """
    rate = axes[:, 2] * ANGLE_SCALE
    dt = np.diff(joy_t.astype(np.float64)) / 1e9
    yaw = np.concatenate(([0.0], np.cumsum(rate[:-1] * dt)))
    yaw = (yaw + math.pi) % (2.0 * math.pi) - math.pi
    return np.column_stack((axes[:, 0] * ANGLE_SCALE, axes[:, 1] * ANGLE_SCALE, yaw))


def write_attitude_protobuf_mcap(path: Path, rng: np.random.Generator) -> None:
    """Write the joystick session as Foxglove protobuf messages: the attitude command and the attitude.

    /attitude_setpoint carries the attitude the sticks command
    (:func:`attitude_command`) at each /joy stamp, /attitude the measured
    attitude of the JSON sample; both are
    ``foxglove.PoseInFrame`` with the orientation as a quaternion (Z-Y-X) at a
    held position, ``timestamp`` the stamp, log_time the stamp plus a recorder
    delay (as for the ROS 2 sample).

    Parameters
    ----------
    path : pathlib.Path
        The file to write (protobuf messages, FileDescriptorSet schemas, zstd chunks).
    rng : numpy.random.Generator
        The joystick stream (as for the JSON sample); one more child of it draws the delays.
    """
    from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
    from mcap.writer import CompressionType
    from mcap_protobuf.writer import Writer

    joy_t, axes, _buttons, att_t, att = joystick_session(rng)
    rng_sp_delay, rng_pose_delay = rng.spawn(1)[0].spawn(2)
    sp_stamp = START_NS + joy_t
    pose_stamp = START_NS + att_t
    sp_log = recorder_log_times(sp_stamp, rng_sp_delay)
    pose_log = recorder_log_times(pose_stamp, rng_pose_delay)
    cmd = attitude_command(joy_t, axes).round(6)
    q_sp = quaternion_zyx(cmd[:, 0], cmd[:, 1], cmd[:, 2])
    q_pose = quaternion_zyx(att[:, 0].round(6), att[:, 1].round(6), att[:, 2].round(6))
    events = sorted([(int(t), 0, k) for k, t in enumerate(sp_log)]
                    + [(int(t), 1, k) for k, t in enumerate(pose_log)])
    px, py, pz = HOVER_POSITION
    with path.open("wb") as fh:
        writer = Writer(fh, chunk_size=256 * 1024, compression=CompressionType.ZSTD)
        seq = [0, 0]
        for t, which, k in events:
            stamp, q, topic = ((int(sp_stamp[k]), q_sp[k], "/attitude_setpoint") if which == 0
                               else (int(pose_stamp[k]), q_pose[k], "/attitude"))
            msg = PoseInFrame(frame_id="map")
            msg.timestamp.seconds, msg.timestamp.nanos = divmod(stamp, 1_000_000_000)
            msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = px, py, pz
            w, x, y, z = (float(v) for v in q)
            o = msg.pose.orientation
            o.x, o.y, o.z, o.w = x, y, z, w
            writer.write_message(topic, msg, log_time=t, publish_time=t, sequence=seq[which])
            seq[which] += 1
        writer.finish()


# --------------------------------------------------------------------------------------------------

def main(argv: list[str] | None = None) -> int:
    """Write the four synthetic samples into ``--out`` (default: this script's folder) and print their sha256.

    Parameters
    ----------
    argv : list of str, optional
        Command-line arguments; default ``sys.argv[1:]``.

    Returns
    -------
    int
        Exit status (0).
    """
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=HERE,
                    help="folder to write into (default: next to this script)")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    heli_rng, joy_rng = np.random.default_rng(SEED).spawn(2)
    run = helicopter_run(heli_rng)
    csv_path = args.out / "helicopter_telemetry.csv"
    write_helicopter_csv(csv_path, run)
    mcap_path = args.out / "joystick_session.mcap"
    write_joystick_mcap(mcap_path, joy_rng)
    ros2_path = args.out / "joystick_session_ros2.mcap"
    write_joystick_ros2_mcap(ros2_path, np.random.default_rng(SEED).spawn(2)[1])  # the same session
    pb_path = args.out / "attitude_session_protobuf.mcap"
    write_attitude_protobuf_mcap(pb_path, np.random.default_rng(SEED).spawn(2)[1])
    for p in (csv_path, mcap_path, ros2_path, pb_path):
        digest = hashlib.sha256(p.read_bytes()).hexdigest()
        print(f"{digest}  {p.name}  ({p.stat().st_size} bytes)")
    m = step_metrics(run)
    print("conventional PID: overshoot % " + ", ".join(f"{v:.1f}" for v in m.overshoot_pct)
          + "; settling (5 %) s " + ", ".join(f"{v:.2f}" for v in m.settling_s)
          + f"; cumulative |e| {m.cumulative_error:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
