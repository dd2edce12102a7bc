"""PX4's multicopter rate controller, one axis: the gains from a log's parameters, and one tick of it.

Two firmware generations are modelled, chosen by the twin's ``controller``
(:class:`~mcs_replay.plants.rate_twin.RateTwinParams`), each from the source of
PX4-Autopilot named here (``e`` the rate error ``ω_sp - ω``, ``h`` the tick):

``px4-legacy`` -- PX4 up to v1.8, ``src/modules/mc_att_control/mc_att_control_main.cpp``,
``MulticopterAttitudeControl::control_attitude_rates``::

    u = P·e + D·(ω_prev - ω)/h + I + FF·ω_sp
    I' = I + K_i·e·h,  kept only if |I'| < 0.3 and |u| < 0.3   (RATES_I_LIMIT)

The firmware also freezes the integrator when the thrust setpoint is below
``MIN_TAKEOFF_THRUST`` (0.2), when a motor is at a limit, and while
``|u| >= thrust``; the twin has no thrust, so it assumes flight (integrator
running) and takes "a motor at a limit" as ``|u|`` at the output limit. The
throttle PID attenuation (``MC_TPA_BREAK``/``MC_TPA_SLOPE``) scales P by
``clip(1 - slope (|thrust| - break), 0, 1)``; it is 1 for every thrust when
``MC_TPA_BREAK`` = 1 (the default), and is not modelled otherwise (the fit says
so).

``px4-rate-control`` -- PX4 v1.9 and later, ``src/lib/rate_control/rate_control.cpp``,
``RateControl::update`` and ``updateIntegral``::

    u = P·e + I - D·α + FF·ω_sp,   α the rate derivative low-passed at IMU_DGYRO_CUTOFF
    e_i = min(e, 0) if u is at +limit, max(e, 0) if at -limit, else e
    I' = clip(I + max(0, 1 - (e_i / 400°/s)²)·K_i·e_i·h, ±INT_LIM)

with the gains ``MC_ROLLRATE_P/I/D`` × ``MC_ROLLRATE_K`` (and pitch, yaw),
``MC_*RATE_FF`` and ``MC_RR_INT_LIM``/``MC_PR_INT_LIM``/``MC_YR_INT_LIM``. The
firmware's derivative comes from ``vehicle_angular_acceleration`` (a
second-order Butterworth on the differentiated gyro, ``IMU_DGYRO_CUTOFF``;
``MC_DTERM_CUTOFF`` in v1.9-v1.10); the twin applies the same filter to its own
rate. The allocator's saturation flags are taken as the command at the output
limit on the same tick.

Both add, for a run that asks for it, the generator's angular acceleration
through the twin's control effectiveness: ``u += k_ff·q̇/K`` (``kff``, the
run's gain; 0 for the firmware itself).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

__all__ = ["LEGACY_INT_LIMIT", "RATE_I_FACTOR", "Px4RateAxis", "butterworth2", "gains_from_px4"]

LEGACY_INT_LIMIT = 0.3
"""``RATES_I_LIMIT`` of the legacy controller: the integrator and the output bound for integrating, unit
command."""
RATE_I_FACTOR = math.radians(400.0)
"""rad/s: the rate error at which ``RateControl``'s integrator gain falls to zero (``i_factor``)."""

_AXIS_PARAM = {"roll": "ROLLRATE", "pitch": "PITCHRATE", "yaw": "YAWRATE"}
_INT_LIM_PARAM = {"roll": "MC_RR_INT_LIM", "pitch": "MC_PR_INT_LIM", "yaw": "MC_YR_INT_LIM"}


def gains_from_px4(params: Mapping[str, float], axes: tuple[str, ...] = ("roll", "pitch", "yaw"),
                   *, source: str = "the log") -> tuple[dict[str, float | str], dict[str, str], list[str]]:
    """The twin's controller fields from a PX4 parameter set, with where each value came from.

    Parameters
    ----------
    params : Mapping
        PX4 parameter name -> value (a ULog's, or a parameter file's).
    axes : tuple of str
        The axes to read.
    source : str
        Named in the sources (``the log``, a file name).

    Returns
    -------
    tuple
        ``(fields, sources, notes)``: :class:`~mcs_replay.plants.rate_twin.RateTwinParams` field -> value
        (with ``controller`` and ``dgyro_cutoff``), field -> ``"PARAM = value (source)"`` or why a default
        was taken, and notes on firmware behaviour the twin does not model for these parameters.
    """
    fields: dict[str, float | str] = {}
    sources: dict[str, str] = {}
    notes: list[str] = []
    modern = any(k in params
                 for k in ("MC_RR_INT_LIM", "MC_ROLLRATE_K", "IMU_DGYRO_CUTOFF", "MC_DTERM_CUTOFF"))
    fields["controller"] = "px4-rate-control" if modern else "px4-legacy"
    sources["controller"] = ("MC_RR_INT_LIM / MC_ROLLRATE_K present" if modern
                             else "no MC_RR_INT_LIM or MC_ROLLRATE_K: PX4 up to v1.8")
    for axis in axes:
        stem = f"MC_{_AXIS_PARAM[axis]}"
        k_name = f"{stem}_K"
        k = float(params.get(k_name, 1.0))
        for g in ("P", "I", "D", "FF"):
            name = f"{stem}_{g}"
            key = f"{axis}_{g.lower()}"
            if name not in params:
                sources[key] = f"{name} not in {source}: the default"
                continue
            v = float(params[name])
            scaled = g != "FF" and k_name in params
            fields[key] = v * k if scaled else v
            sources[key] = (f"{name} = {v:g} × {k_name} = {k:g} ({source})" if scaled
                            else f"{name} = {v:g} ({source})")
        lim = _INT_LIM_PARAM[axis]
        if modern and lim in params:
            fields[f"{axis}_int_lim"] = float(params[lim])
            sources[f"{axis}_int_lim"] = f"{lim} = {float(params[lim]):g} ({source})"
        elif not modern:
            fields[f"{axis}_int_lim"] = LEGACY_INT_LIMIT
            sources[f"{axis}_int_lim"] = "RATES_I_LIMIT = 0.3 (fixed in the legacy firmware)"
    if modern:
        for name in ("IMU_DGYRO_CUTOFF", "MC_DTERM_CUTOFF"):
            if name in params:
                fields["dgyro_cutoff"] = float(params[name])
                sources["dgyro_cutoff"] = f"{name} = {float(params[name]):g} ({source})"
                break
    else:
        fields["dgyro_cutoff"] = 0.0
        sources["dgyro_cutoff"] = "the legacy controller differentiates the rate unfiltered"
    brk = params.get("MC_TPA_BREAK", params.get("MC_TPA_BREAK_P"))
    if brk is not None and float(brk) < 1.0:
        notes.append(f"throttle PID attenuation is on (MC_TPA_BREAK = {float(brk):g}): the twin does not "
                     "model it (it has no thrust), so above that thrust its P is too high")
    return fields, sources, notes


def butterworth2(cutoff_hz: float, rate_hz: float) -> tuple[float, float, float, float, float]:
    """PX4's ``LowPassFilter2p`` coefficients (second-order Butterworth, bilinear transform).

    Parameters
    ----------
    cutoff_hz : float
        Cut-off, Hz; <= 0 or at or above Nyquist: a pass-through.
    rate_hz : float
        Sampling rate, Hz.

    Returns
    -------
    tuple of float
        ``(b0, b1, b2, a1, a2)``; a pass-through is ``(1, 0, 0, 0, 0)``.
    """
    if cutoff_hz <= 0.0 or cutoff_hz >= rate_hz / 2.0:
        return 1.0, 0.0, 0.0, 0.0, 0.0
    ohm = math.tan(math.pi * cutoff_hz / rate_hz)
    c = 1.0 + 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm
    b0 = ohm * ohm / c
    return (b0, 2.0 * b0, b0, 2.0 * (ohm * ohm - 1.0) / c,
            (1.0 - 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm) / c)


@dataclass
class Px4RateAxis:
    """One axis of the rate controller, one tick at a time: the plain reference of the compiled loop."""

    p: float
    """Proportional gain, unit command per rad/s."""
    i: float
    """Integral gain, unit command per rad."""
    d: float
    """Derivative gain, unit command per rad/s²."""
    ff: float
    """Feed-forward on the rate setpoint, unit command per rad/s."""
    int_lim: float
    """Integrator limit, unit command."""
    output_limit: float
    """Command saturation, unit command."""
    h: float
    """The tick, s."""
    legacy: bool
    """The legacy controller (else ``RateControl``)."""
    lpf: tuple[float, float, float, float, float] = (1.0, 0.0, 0.0, 0.0, 0.0)
    """The derivative's low-pass (:func:`butterworth2`)."""
    integrator: float = 0.0
    """The integrator's state, unit command."""
    _prev: float | None = None
    _d1: float = 0.0
    _d2: float = 0.0

    def step(self, setpoint: float, rate: float, feedforward: float = 0.0) -> float:
        """One tick: the command for this rate setpoint (rad/s) and measured rate (rad/s).

        Parameters
        ----------
        setpoint, rate : float
            rad/s.
        feedforward : float
            Added to the command before saturation, unit command (a run's ``kff·q̇/K``).

        Returns
        -------
        float
            The saturated command, unit command.
        """
        e = setpoint - rate
        dw = 0.0 if self._prev is None else (rate - self._prev) / self.h
        self._prev = rate
        if self.legacy:
            u = self.p * e - self.d * dw + self.integrator + self.ff * setpoint + feedforward
            cand = self.integrator + self.i * e * self.h
            if abs(cand) < self.int_lim and abs(u) < self.int_lim and abs(u) < self.output_limit:
                self.integrator = cand
        else:
            b0, b1, b2, a1, a2 = self.lpf
            d0 = dw - self._d1 * a1 - self._d2 * a2
            alpha = d0 * b0 + self._d1 * b1 + self._d2 * b2
            self._d2, self._d1 = self._d1, d0
            u = self.p * e + self.integrator - self.d * alpha + self.ff * setpoint + feedforward
            ei = e
            if u >= self.output_limit:
                ei = min(ei, 0.0)
            elif u <= -self.output_limit:
                ei = max(ei, 0.0)
            fac = ei / RATE_I_FACTOR
            fac = max(0.0, 1.0 - fac * fac)
            cand = self.integrator + fac * self.i * ei * self.h
            if math.isfinite(cand):
                self.integrator = min(max(cand, -self.int_lim), self.int_lim)
        return min(max(u, -self.output_limit), self.output_limit)
