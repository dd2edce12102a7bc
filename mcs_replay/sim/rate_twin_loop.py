"""The rate-loop twin's closed loop: a rate setpoint per body axis through PX4's rate controller and the
identified plant (:mod:`mcs_replay.plants.rate_twin`, :mod:`mcs_replay.controllers.px4_rate`).

Each tick ``k`` (period ``h``), per axis: the controller reads the twin's rate
``ω_k`` (plus sensor noise), computes the command ``u_k`` from the run's
reference ``q_k`` (the rate setpoint, shaped by the run's generator) and, for a
run with ``kff`` > 0, the feed-forward ``kff·q̇_k/K``; the command, saturated,
plus process noise, enters the delay line; the plant advances over the tick
with the delayed command held (exact discretization, :func:`~mcs_replay.plants.rate_twin.discretize`).
The delay ``T_d = (n + f) h`` is read between stored commands:
``u_d = (1 - f) u_{k-n} + f u_{k-n-1}``.

**Start.** The twin starts in trim at the first tick: at the measured rate
(``initial``, else the first setpoint), with the motor state and the
integrator that hold it there against the bias -- the state of a vehicle
already flying, which a log cut at ``--start`` is.

**Frame.** The twin lives in the log's own body frame (PX4: FRD), where it was
identified; nothing is converted.

Signals of a :class:`~mcs_replay.sim.SimBatch` (axis ``A`` = ``roll``, ``pitch``, ``yaw``):
``A_rate`` (rad/s, the twin's body rate), ``ref_A_rate`` (rad/s, the rate
setpoint the controller got: the generator's q), ``ref_A_acc`` (rad/s², the
generator's q̇), ``u_A`` (unit command, saturated, before noise), ``i_A`` (unit
command, the integrator). Axes without a setpoint are not simulated: their
signals are NaN.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Collection, Mapping, Sequence

import numpy as np

from ..controllers.px4_rate import Px4RateAxis, butterworth2
from ..exceptions import InputError, McsReplayError, McsReplayWarning
from ..filters._jit import jit_kernel
from ..plants.rate_twin import AXES, RateTwinParams, discretize
from ..spec import parse_filter_spec
from . import CompareMode, Noise, Run, SimBatch, check_loop_arguments

__all__ = ["DIVERGED_RATE", "GAIN_DOCS", "RATE_AXES", "SIGNALS", "closed_loop_axis", "paper_runs",
           "simulate_rate_twin", "simulate_rate_twin_reference"]

RATE_AXES: tuple[str, ...] = tuple(f"{a}_rate" for a in AXES)
"""The setpoint axes: ``roll_rate``, ``pitch_rate``, ``yaw_rate`` (rad/s, body frame)."""

DIVERGED_RATE = 100.0
"""rad/s: a twin's rate beyond this (5700°/s, three times PX4's highest ``MC_ACRO_*_MAX``) is a divergence."""

GAIN_DOCS: dict[str, str] = {
    "kff": "angular-acceleration feed-forward through the twin's gain, u += kff·q̇/K (0: none, 1: full), 1",
}
"""The run gains the twin's loop takes."""

SIGNALS: dict[str, str] = {}
for _a in AXES:
    SIGNALS[f"{_a}_rate"] = f"rad/s: the twin's {_a} rate (body frame of the log)"
    SIGNALS[f"ref_{_a}_rate"] = f"rad/s: the {_a} rate setpoint the controller got (the generator's q)"
    SIGNALS[f"ref_{_a}_acc"] = f"rad/s²: the generator's q̇ of the {_a} rate"
    SIGNALS[f"u_{_a}"] = f"unit command: the {_a} torque command, saturated (PX4 actuator_controls_0.control)"
    SIGNALS[f"i_{_a}"] = f"unit command: the {_a} rate integrator"
del _a


def paper_runs() -> tuple[Run, Run]:
    """The twin's default runs: ``px4`` (the recorded setpoint, as the firmware had it) and ``mcs``.

    ``px4``: ``fd:tau=0`` (q is the setpoint itself) and no feed-forward: the
    log's own controller on the twin, the check that the twin reproduces the
    flight. ``mcs``: MCS with the paper's inner-loop ratio h0/h = 0.060 (the
    quadrotor's attitude loop, Table II), its q as the rate setpoint and q̇ fed
    forward through the twin's gain (``kff = 1``).

    Returns
    -------
    tuple of Run
        ``(px4, mcs)``.
    """
    return (Run("px4", parse_filter_spec("fd:tau=0"), {"kff": 0.0}),
            Run("mcs", parse_filter_spec("mcs:ratio=0.06"), {"kff": 1.0}))


def run_kff(run: Run) -> float:
    """The run's ``kff`` (default 0 for ``fd:tau=0`` runs named ``px4``, 1 for every other generator).

    Parameters
    ----------
    run : Run
        The run.

    Raises
    ------
    InputError
        If the run has a gain the twin does not take, or ``kff`` is not a finite number >= 0.
    """
    for k in run.gains:
        if k not in GAIN_DOCS:
            raise InputError(f"the twin takes no gain {k!r} (gains: {', '.join(GAIN_DOCS)})",
                             where=f"run {run.label!r}")
    v = float(run.gains.get("kff", 0.0 if run.label == "px4" else 1.0))
    if not (math.isfinite(v) and v >= 0.0):
        raise InputError(f"kff must be a finite number >= 0, got {v!r}", where=f"run {run.label!r}")
    return v


def _axis_arrays(params: RateTwinParams, h: float) -> dict[str, np.ndarray]:
    phi = np.zeros((3, 2, 2))
    gam = np.zeros((3, 2))
    gamb = np.zeros((3, 2))
    ctl = np.zeros((3, 8))  # p, i, d, ff, int_lim, bias, gain, delay in ticks
    for j, a in enumerate(AXES):
        p = params.axis(a)
        phi[j], gam[j], gamb[j] = discretize(p["gain"], p["damping"], p["motor_tau"], h)
        ctl[j] = (p["p"], p["i"], p["d"], p["ff"], p["int_lim"], p["bias"], p["gain"], p["delay"] / h)
    return {"phi": phi, "gam": gam, "gamb": gamb, "ctl": ctl,
            "lpf": np.array(butterworth2(params.dgyro_cutoff, 1.0 / h))}


def _trim(params: RateTwinParams, axis: str, q0: float, ff0: float, omega0: float) -> tuple[float, float]:
    """The motor state and integrator that hold ``omega0`` steady against the bias (clipped to the limits)."""
    p = params.axis(axis)
    m0 = (p["damping"] * omega0 - p["bias"]) / p["gain"]
    m0 = min(max(m0, -params.output_limit), params.output_limit)
    i0 = m0 - p["p"] * (q0 - omega0) - p["ff"] * q0 - ff0
    return m0, min(max(i0, -p["int_lim"]), p["int_lim"])


@jit_kernel
def _twin_kernel(ref, ff, active, phi, gam, gamb, ctl, lpf, legacy, out_lim, h, m0, i0, w0,
                 sensor, process, out, diverged_at):  # pragma: no cover - compiled; the reference is tested
    nb, _, n = ref.shape
    nbuf = 0
    for j in range(3):
        nbuf = max(nbuf, int(ctl[j, 7]) + 2)
    buf = np.zeros(nbuf)
    for b in range(nb):
        diverged_at[b] = -1
        for j in range(3):
            if not active[j]:
                continue
            p, ki, kd, kf, ilim, bias, _g, dticks = ctl[j]
            nd = int(dticks)  # dticks >= 0: the floor
            fd = dticks - nd
            m = m0[b, j]
            w = w0[j]
            integ = i0[b, j]
            for s in range(nbuf):
                buf[s] = m0[b, j]
            prev = 0.0
            first = True
            d1 = 0.0
            d2 = 0.0
            dead = False
            for k in range(n):
                if dead:
                    out[b, j, 0, k] = np.nan
                    out[b, j, 1, k] = np.nan
                    out[b, j, 2, k] = np.nan
                    continue
                out[b, j, 0, k] = w
                wm = w + sensor[k, j]
                e = ref[b, j, k] - wm
                dw = 0.0 if first else (wm - prev) / h
                first = False
                prev = wm
                if legacy:
                    u = p * e - kd * dw + integ + kf * ref[b, j, k] + ff[b, j, k]
                    cand = integ + ki * e * h
                    if abs(cand) < ilim and abs(u) < ilim and abs(u) < out_lim:
                        integ = cand
                else:
                    d0 = dw - d1 * lpf[3] - d2 * lpf[4]
                    alpha = d0 * lpf[0] + d1 * lpf[1] + d2 * lpf[2]
                    d2 = d1
                    d1 = d0
                    u_pre = p * e + integ - kd * alpha + kf * ref[b, j, k] + ff[b, j, k]
                    u = u_pre
                    ei = e
                    if u_pre >= out_lim:
                        ei = min(ei, 0.0)
                    elif u_pre <= -out_lim:
                        ei = max(ei, 0.0)
                    fac = ei / 6.981317007977318  # RATE_I_FACTOR, rad/s
                    fac = max(0.0, 1.0 - fac * fac)
                    cand = integ + fac * ki * ei * h
                    if math.isfinite(cand):
                        integ = min(max(cand, -ilim), ilim)
                u = min(max(u, -out_lim), out_lim)
                out[b, j, 1, k] = u
                out[b, j, 2, k] = integ
                # the delay line: slot k % nbuf holds the command of tick k
                buf[k % nbuf] = u + process[k, j]
                ia = k - nd
                ib = ia - 1
                ua = buf[ia % nbuf] if ia >= 0 else m0[b, j]
                ub = buf[ib % nbuf] if ib >= 0 else m0[b, j]
                ud = (1.0 - fd) * ua + fd * ub
                mn = phi[j, 0, 0] * m + phi[j, 0, 1] * w + gam[j, 0] * ud + gamb[j, 0] * bias
                wn = phi[j, 1, 0] * m + phi[j, 1, 1] * w + gam[j, 1] * ud + gamb[j, 1] * bias
                m = mn
                w = wn
                if not (abs(w) <= 100.0):  # DIVERGED_RATE
                    if diverged_at[b] < 0 or k + 1 < diverged_at[b]:
                        diverged_at[b] = k + 1
                    dead = True


def _prepare(setpoints: Mapping[str, np.ndarray], h0: float, runs: Sequence[Run], params: RateTwinParams,
             mode: CompareMode | str, noise: Noise, t_ns: np.ndarray | None,
             initial: Mapping[str, float] | None) -> dict:
    for name in setpoints:
        if name not in RATE_AXES:
            raise InputError(f"{name!r} is not an axis of the twin ({', '.join(RATE_AXES)})",
                             where="setpoints")
    if not setpoints:
        raise InputError("no setpoint to replay", where="setpoints")
    xs = {k: np.asarray(v, dtype=np.float64) for k, v in setpoints.items()}
    n = len(next(iter(xs.values())))
    if any(v.shape != (n,) for v in xs.values()):
        raise InputError("the setpoints must all have the same shape (n,)", where="setpoints")
    if n < 2:
        raise InputError(f"need at least 2 ticks, got {n}", where="setpoints")
    if not all(np.isfinite(v).all() for v in xs.values()):
        raise InputError("setpoints must be finite", where="setpoints")
    h0, _, mode, runs, t = check_loop_arguments(n, h0, runs, substeps=1, params=params,
                                                params_type=RateTwinParams, mode=mode, noise=noise, t_ns=t_ns)
    if abs(1.0 / h0 - params.control_rate) > 0.01 * params.control_rate:
        warnings.warn(f"the twin was identified at {params.control_rate:g} Hz and runs at {1 / h0:g} Hz: its "
                      "delay and D term are per tick, so its figures hold at its own rate (--rate "
                      f"{params.control_rate:g})", McsReplayWarning, stacklevel=3)
    nb = len(runs)
    active = np.array([f"{a}_rate" in xs for a in AXES])
    ref = np.zeros((nb, 3, n))
    acc = np.zeros((nb, 3, n))
    ff = np.zeros((nb, 3, n))
    m0 = np.zeros((nb, 3))
    i0 = np.zeros((nb, 3))
    w0 = np.zeros(3)
    for j, a in enumerate(AXES):
        x = xs.get(f"{a}_rate")
        if x is None:
            continue
        w0[j] = float(initial.get(f"{a}_rate", x[0])) if initial else float(x[0])
        gain = params.axis(a)["gain"]
        for b, run in enumerate(runs):
            kff = run_kff(run)
            try:
                o = run.filter.filter(x, h0, q0=float(x[0]), **run.filter.params)
            except McsReplayError as exc:
                raise exc.at(where=f"run {run.label!r}") from None
            ref[b, j] = o.q
            acc[b, j] = o.qd
            ff[b, j] = kff * o.qd / gain
            m0[b, j], i0[b, j] = _trim(params, a, float(o.q[0]), float(ff[b, j, 0]), w0[j])
    rng = np.random.default_rng(noise.seed)
    sensor = rng.normal(0.0, noise.sensor, (n, 3)) if noise.sensor > 0 else np.zeros((n, 3))
    process = rng.normal(0.0, noise.process, (n, 3)) if noise.process > 0 else np.zeros((n, 3))
    return {"n": n, "h0": h0, "mode": mode, "runs": runs, "t": t, "active": active, "ref": ref, "acc": acc,
            "ff": ff, "m0": m0, "i0": i0, "w0": w0, "sensor": sensor, "process": process,
            **_axis_arrays(params, h0)}


def _batch(s: dict, out: np.ndarray, diverged_at: np.ndarray, params: RateTwinParams,
           signals: Collection[str] | None) -> SimBatch:
    for b in np.flatnonzero(diverged_at >= 0):  # every axis of a diverged run ends where the first did
        out[b, :, :, diverged_at[b]:] = np.nan
    sig: dict[str, np.ndarray] = {}
    for j, a in enumerate(AXES):
        if not s["active"][j]:  # an axis without a setpoint: NaN (null in an MCAP channel)
            out[:, j] = np.nan
            s["ref"][:, j] = np.nan
            s["acc"][:, j] = np.nan
        for name, arr in ((f"{a}_rate", out[:, j, 0]), (f"ref_{a}_rate", s["ref"][:, j]),
                          (f"ref_{a}_acc", s["acc"][:, j]), (f"u_{a}", out[:, j, 1]),
                          (f"i_{a}", out[:, j, 2])):
            if signals is None or name in signals:
                sig[name] = np.ascontiguousarray(arr)
    return SimBatch(s["t"], s["runs"], s["mode"], sig, diverged_at,
                    model={"controller": params.controller, "twin_rate_hz": f"{params.control_rate:g}"})


def simulate_rate_twin(setpoints: Mapping[str, np.ndarray], h0: float, runs: Sequence[Run], *,
                       params: RateTwinParams, mode: CompareMode | str = CompareMode.FAIR,
                       noise: Noise | None = None, t_ns: np.ndarray | None = None,
                       initial: Mapping[str, float] | None = None,
                       signals: Collection[str] | None = None) -> SimBatch:
    """Run a batch of closed loops of the twin over the same rate setpoints (compiled kernel).

    Parameters
    ----------
    setpoints : Mapping
        Axis (``roll_rate``, ``pitch_rate``, ``yaw_rate``; any subset) -> shape (n,), rad/s, body frame:
        the setpoint held at each tick.
    h0 : float
        The tick, s.
    runs : sequence of Run
        The runs: any generator; gains: ``kff`` (:data:`GAIN_DOCS`).
    params : RateTwinParams
        The twin.
    mode : CompareMode or str
        Accepted for the registry's sake: the twin's controller uses the measured rate in either mode.
    noise : Noise, optional
        Sensor noise on the rate (rad/s), process noise on the command (unit command).
    t_ns : numpy.ndarray, optional
        Shape (n,), int64: the ticks, ns.
    initial : Mapping, optional
        Axis -> the rate at the first tick, rad/s (default: the first setpoint).
    signals : collection of str, optional
        The signals to keep (default: all of :data:`SIGNALS` for the axes given).

    Returns
    -------
    SimBatch
        Signals as in the module docstring.
    """
    noise = noise or Noise()
    s = _prepare(setpoints, h0, runs, params, mode, noise, t_ns, initial)
    out = np.zeros((len(s["runs"]), 3, 3, s["n"]))
    diverged_at = np.full(len(s["runs"]), -1, dtype=np.int64)
    _twin_kernel(s["ref"], s["ff"], s["active"], s["phi"], s["gam"], s["gamb"], s["ctl"], s["lpf"],
                 params.controller == "px4-legacy", params.output_limit, s["h0"], s["m0"], s["i0"], s["w0"],
                 s["sensor"], s["process"], out, diverged_at)
    return _batch(s, out, diverged_at, params, signals)


def simulate_rate_twin_reference(setpoints: Mapping[str, np.ndarray], h0: float, runs: Sequence[Run], *,
                                 params: RateTwinParams, mode: CompareMode | str = CompareMode.FAIR,
                                 noise: Noise | None = None, t_ns: np.ndarray | None = None,
                                 initial: Mapping[str, float] | None = None) -> SimBatch:
    """The plain reference of :func:`simulate_rate_twin`: one tick at a time, the controller as
    :class:`~mcs_replay.controllers.px4_rate.Px4RateAxis`, the plant by its discretization.

    Parameters
    ----------
    setpoints, h0, runs, params, mode, noise, t_ns, initial
        As :func:`simulate_rate_twin`.

    Returns
    -------
    SimBatch
        The same signals.
    """
    noise = noise or Noise()
    s = _prepare(setpoints, h0, runs, params, mode, noise, t_ns, initial)
    n, h = s["n"], s["h0"]
    out = np.zeros((len(s["runs"]), 3, 3, n))
    diverged_at = np.full(len(s["runs"]), -1, dtype=np.int64)
    for b in range(len(s["runs"])):
        for j, a in enumerate(AXES):
            if not s["active"][j]:
                continue
            p = params.axis(a)
            ctl = Px4RateAxis(p["p"], p["i"], p["d"], p["ff"], p["int_lim"], params.output_limit, h,
                              legacy=params.controller == "px4-legacy", lpf=tuple(s["lpf"]),
                              integrator=float(s["i0"][b, j]))
            delay = p["delay"] / h
            nd = math.floor(delay)
            fd = delay - nd
            hist: list[float] = []
            state = np.array([s["m0"][b, j], s["w0"][j]])
            for k in range(n):
                out[b, j, 0, k] = state[1]
                u = ctl.step(s["ref"][b, j, k], state[1] + s["sensor"][k, j], s["ff"][b, j, k])
                out[b, j, 1, k], out[b, j, 2, k] = u, ctl.integrator
                hist.append(u + s["process"][k, j])
                ua = hist[k - nd] if k - nd >= 0 else s["m0"][b, j]
                ub = hist[k - nd - 1] if k - nd - 1 >= 0 else s["m0"][b, j]
                ud = (1.0 - fd) * ua + fd * ub
                state = s["phi"][j] @ state + s["gam"][j] * ud + s["gamb"][j] * p["bias"]
                if not abs(state[1]) <= DIVERGED_RATE:
                    if diverged_at[b] < 0 or k + 1 < diverged_at[b]:
                        diverged_at[b] = k + 1
                    break
    return _batch(s, out, diverged_at, params, None)


def closed_loop_axis(setpoint: np.ndarray, h0: float, params: RateTwinParams, axis: str,
                     omega0: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The twin's rate and command on one axis under the recorded setpoint (no generator, no noise).

    What the fit simulates for every trial of the parameters, and what the ``px4`` run is.

    Parameters
    ----------
    setpoint : numpy.ndarray
        Shape (n,), rad/s: the rate setpoint held at each tick.
    h0 : float
        The tick, s.
    params : RateTwinParams
        The twin.
    axis : str
        ``roll``, ``pitch`` or ``yaw``.
    omega0 : float, optional
        The rate at the first tick (default the first setpoint).

    Returns
    -------
    tuple of numpy.ndarray
        ``(rate, command)``, each shape (n,): rad/s and unit command (NaN after a divergence).
    """
    j = AXES.index(axis)
    x = np.ascontiguousarray(setpoint, dtype=np.float64)
    n = len(x)
    active = np.zeros(3, dtype=np.bool_)
    active[j] = True
    ref = np.zeros((1, 3, n))
    ref[0, j] = x
    ff = np.zeros((1, 3, n))
    w0 = np.zeros(3)
    w0[j] = float(x[0]) if omega0 is None else float(omega0)
    m0 = np.zeros((1, 3))
    i0 = np.zeros((1, 3))
    m0[0, j], i0[0, j] = _trim(params, axis, float(x[0]), 0.0, w0[j])
    arr = _axis_arrays(params, h0)
    out = np.zeros((1, 3, 3, n))
    div = np.full(1, -1, dtype=np.int64)
    zeros = np.zeros((n, 3))
    _twin_kernel(ref, ff, active, arr["phi"], arr["gam"], arr["gamb"], arr["ctl"], arr["lpf"],
                 params.controller == "px4-legacy", params.output_limit, h0, m0, i0, w0, zeros, zeros, out,
                 div)
    return out[0, j, 0], out[0, j, 1]
