"""A multicopter's rate loop, one body axis at a time: the twin identified from a PX4 log.

Where the paper's quadrotor (:mod:`.quadrotor`) is a Crazyflie with the
paper's gains, this plant is the pilot's own vehicle, reduced to what its log
can tell: for each body axis (roll, pitch, yaw, PX4's FRD body frame), the
normalized torque command ``u`` the rate controller sent (PX4's
``actuator_controls_0.control[0..2]``, in [-1, 1]) and the body rate ``ω``
the gyro measured (rad/s). The model of one axis::

    u_d(t) = u(t - T_d)                 pure delay, s
    ṁ      = (u_d - m) / τ_m            first-order motor (ESC + rotor speed) lag
    ω̇      = K m - a ω + b              rigid body about the axis

- ``K`` (rad/s² per unit command), the control effectiveness: what a full
  torque command does to the body (arm length, thrust curve and inertia
  together -- the log cannot tell them apart, so they are not separated).
- ``a`` (1/s), the rate damping: rotor drag and blade flapping oppose a body
  rate (small on most multicopters, large on yaw, where the drag torque acts).
- ``τ_m`` (s), the motor lag: a rotor's speed follows its command with the
  time constant of motor, ESC and propeller inertia.
- ``T_d`` (s), the pure delay: the gyro's filters, the ESC protocol and the
  PWM period, lumped; it also takes the sub-tick timing between the logged
  topics.
- ``b`` (rad/s²), a constant disturbance: an off-centre battery, a mismatched
  motor, a yaw trim -- what PX4's integrator holds against in the log.

Why this order and no more: a rate loop's bandwidth is set by how hard a
command turns the body (``K``) and by what stands between the command and the
gyro (motor lag and delay); these are the terms a log's command and rate can
tell apart. Cross-coupling between axes, the thrust dependence of ``K`` and the
gyroscopic terms are left out: they matter in flips and at the edges of the
thrust range, and where a flight goes there the twin's held-out figures show it.

The axes are independent: one axis's parameters never touch another's. The
model is linear, so its exact discretization with the command held over a tick
(zero-order hold) is used, not an integrator (:func:`discretize`). This module
holds only the plant; the controller is :mod:`mcs_replay.controllers.px4_rate`,
the loop :mod:`mcs_replay.sim.rate_twin_loop`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..exceptions import InputError
from ._params import PlantParams

__all__ = ["AXES", "CONTROLLERS", "PLANT_TERMS", "RateTwinParams", "discretize"]

AXES: tuple[str, ...] = ("roll", "pitch", "yaw")
"""The body axes, in PX4's order (``control[0..2]``, ``xyz[0..2]``)."""

PLANT_TERMS: tuple[str, ...] = ("gain", "damping", "motor_tau", "delay", "bias")
"""The plant's terms of one axis: ``<axis>_<term>`` in :class:`RateTwinParams`."""

CONTROLLERS: tuple[str, ...] = ("px4-legacy", "px4-rate-control")
"""The firmware rate controllers modelled (:mod:`mcs_replay.controllers.px4_rate`)."""


@dataclass(frozen=True)
class RateTwinParams(PlantParams):
    """The rate-loop twin: plant and controller of each axis, SI units.

    Defaults: a 250-class quadrotor on PX4's default rate gains (v1.12
    ``MC_*RATE_*`` defaults), with a plant of plausible size (K = 150 rad/s²
    roll and pitch, 50 yaw; 30 ms motor lag; 8 ms delay). A twin is meant to
    come from ``mcs-replay fit --plant quadrotor-rate``; the defaults only let
    the plant run before one exists.

    Attributes
    ----------
    roll_gain : float
        rad/s². Control effectiveness K of roll: angular acceleration per unit command.
    roll_damping : float
        1/s. Rate damping a of roll.
    roll_motor_tau : float
        s. Motor lag τ_m of roll.
    roll_delay : float
        s. Pure delay T_d of roll.
    roll_bias : float
        rad/s². Constant disturbance b of roll.
    pitch_gain : float
        rad/s². K of pitch.
    pitch_damping : float
        1/s. a of pitch.
    pitch_motor_tau : float
        s. τ_m of pitch.
    pitch_delay : float
        s. T_d of pitch.
    pitch_bias : float
        rad/s². b of pitch.
    yaw_gain : float
        rad/s². K of yaw.
    yaw_damping : float
        1/s. a of yaw.
    yaw_motor_tau : float
        s. τ_m of yaw.
    yaw_delay : float
        s. T_d of yaw.
    yaw_bias : float
        rad/s². b of yaw.
    roll_p : float
        s. Proportional gain of roll, unit command per rad/s (PX4: ``MC_ROLLRATE_P`` × ``MC_ROLLRATE_K``).
    roll_i : float
        1. Integral gain of roll, unit command per rad (``MC_ROLLRATE_I`` × ``MC_ROLLRATE_K``).
    roll_d : float
        s². Derivative gain of roll, unit command per rad/s² (``MC_ROLLRATE_D`` × ``MC_ROLLRATE_K``).
    roll_ff : float
        s. Feed-forward gain of roll on the rate setpoint (``MC_ROLLRATE_FF``).
    roll_int_lim : float
        1. Integrator limit of roll, unit command (``MC_RR_INT_LIM``; 0.3 in the legacy controller).
    pitch_p : float
        s. P of pitch (``MC_PITCHRATE_P`` × ``MC_PITCHRATE_K``).
    pitch_i : float
        1. I of pitch.
    pitch_d : float
        s². D of pitch.
    pitch_ff : float
        s. FF of pitch.
    pitch_int_lim : float
        1. Integrator limit of pitch (``MC_PR_INT_LIM``).
    yaw_p : float
        s. P of yaw (``MC_YAWRATE_P`` × ``MC_YAWRATE_K``).
    yaw_i : float
        1. I of yaw.
    yaw_d : float
        s². D of yaw.
    yaw_ff : float
        s. FF of yaw.
    yaw_int_lim : float
        1. Integrator limit of yaw (``MC_YR_INT_LIM``).
    output_limit : float
        1. The command's saturation, ±, unit command (the mixer's normalized range: 1).
    dgyro_cutoff : float
        Hz. Cut-off of the low-pass on the rate derivative of the D term (PX4's ``IMU_DGYRO_CUTOFF``,
        second-order Butterworth; 0: none). The legacy controller has none.
    control_rate : float
        Hz. The rate the twin was identified at (its controller's tick rate); a replay at another rate
        is warned about, as the D term and the delay are per tick.
    controller : str
        The firmware controller, one of :data:`CONTROLLERS`: ``"px4-rate-control"`` (PX4 v1.9 and
        later, ``RateControl``) or ``"px4-legacy"`` (PX4 up to v1.8, ``mc_att_control``'s
        ``control_attitude_rates``). An option, not a number.
    """

    KIND: ClassVar[str] = "quadrotor-rate"
    CHOICES: ClassVar[dict[str, tuple[str, ...]]] = {"controller": CONTROLLERS}

    roll_gain: float = 150.0
    roll_damping: float = 0.0
    roll_motor_tau: float = 0.03
    roll_delay: float = 0.008
    roll_bias: float = 0.0
    pitch_gain: float = 150.0
    pitch_damping: float = 0.0
    pitch_motor_tau: float = 0.03
    pitch_delay: float = 0.008
    pitch_bias: float = 0.0
    yaw_gain: float = 50.0
    yaw_damping: float = 0.0
    yaw_motor_tau: float = 0.03
    yaw_delay: float = 0.008
    yaw_bias: float = 0.0
    roll_p: float = 0.15
    roll_i: float = 0.2
    roll_d: float = 0.003
    roll_ff: float = 0.0
    roll_int_lim: float = 0.3
    pitch_p: float = 0.15
    pitch_i: float = 0.2
    pitch_d: float = 0.003
    pitch_ff: float = 0.0
    pitch_int_lim: float = 0.3
    yaw_p: float = 0.2
    yaw_i: float = 0.1
    yaw_d: float = 0.0
    yaw_ff: float = 0.0
    yaw_int_lim: float = 0.3
    output_limit: float = 1.0
    dgyro_cutoff: float = 30.0
    control_rate: float = 250.0
    controller: str = "px4-rate-control"

    def __post_init__(self) -> None:
        positive = ([f"{a}_{t}" for a in AXES for t in ("gain", "motor_tau")]
                    + ["output_limit", "control_rate"])
        non_negative = ([f"{a}_{t}" for a in AXES for t in ("damping", "delay")]
                        + [f"{a}_{g}" for a in AXES for g in ("p", "i", "d", "ff", "int_lim")]
                        + ["dgyro_cutoff"])
        self._check_values(positive, non_negative)
        for a in AXES:
            if getattr(self, f"{a}_delay") > MAX_DELAY:
                raise InputError(f"must be at most {MAX_DELAY} s, got {getattr(self, f'{a}_delay')!r}",
                                 where=f"parameter '{a}_delay'")

    def axis(self, axis: str) -> dict[str, float]:
        """The plant terms and gains of one axis, by their short names (``gain``, ``p``, ...).

        Parameters
        ----------
        axis : str
            ``roll``, ``pitch`` or ``yaw``.
        """
        names = (*PLANT_TERMS, "p", "i", "d", "ff", "int_lim")
        return {n: float(getattr(self, f"{axis}_{n}")) for n in names}


MAX_DELAY = 0.25
"""s: the longest pure delay a twin may have (the loop's history buffer holds it)."""


def discretize(gain: float, damping: float, motor_tau: float,
               h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The exact zero-order-hold discretization of one axis over a tick.

    With the state ``s = (m, ω)``, ``ṡ = A s + B u_d + E b``, ``A = [[-1/τ_m, 0], [K, -a]]``,
    ``B = (1/τ_m, 0)``, ``E = (0, 1)``, and ``u_d`` and ``b`` held over the tick:
    ``s_{k+1} = Φ s_k + Γ u_d + Γ_b b``, by the matrix exponential of the augmented system.

    Parameters
    ----------
    gain, damping, motor_tau : float
        K (rad/s²), a (1/s), τ_m (s).
    h : float
        The tick, s.

    Returns
    -------
    tuple of numpy.ndarray
        ``Φ`` shape (2, 2), ``Γ`` shape (2,), ``Γ_b`` shape (2,).
    """
    from scipy.linalg import expm

    m = np.zeros((4, 4))
    m[0, 0] = -1.0 / motor_tau
    m[1, 0] = gain
    m[1, 1] = -damping
    m[0, 2] = 1.0 / motor_tau
    m[1, 3] = 1.0
    e = expm(m * h)
    return e[:2, :2].copy(), e[:2, 2].copy(), e[:2, 3].copy()
