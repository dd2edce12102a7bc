"""Metrics checked against hand-computable responses: first- and second-order steps, pure steps, clipping."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from mcs_replay.exceptions import McsReplayError
from mcs_replay.metrics import (
    METRICS,
    best_lag,
    closed_loop_metrics,
    overshoot_pct,
    rms,
    step_indices,
    step_metrics,
)

TAU = 0.5
H = 1e-3


def first_order(t: np.ndarray, tau: float = TAU) -> np.ndarray:
    return 1.0 - np.exp(-t / tau)


def istae_first_order(T: float, tau: float) -> float:
    """∫_0^T √t e^{-t/τ} dt = τ^{3/2} γ(3/2, T/τ), with γ(3/2, r) = (√π/2) erf(√r) - √r e^{-r}.

    (T → ∞: Γ(3/2) τ^{3/2} = (√π/2) τ^{3/2}.)
    """
    r = T / tau
    return tau ** 1.5 * (0.5 * math.sqrt(math.pi) * math.erf(math.sqrt(r)) - math.sqrt(r) * math.exp(-r))


# --------------------------------------------------------------------------------------------------
# First-order plant, unit step at t = 0 from y(0) = 0
# --------------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def first_order_run():
    t = np.arange(10001) * H                          # 0 .. 10 s = 20 τ
    return t, np.ones_like(t), first_order(t)


def test_first_order_step_times(first_order_run):
    t, x, y = first_order_run
    m = closed_loop_metrics(t, x, y)
    assert m["n_steps"] == 1.0
    assert m["overshoot_pct"] == 0.0
    # Linear interpolation between ticks: O(h²/τ) on an exponential.
    assert m["rise_time_s"] == pytest.approx(TAU * math.log(9.0), abs=H * H / TAU)
    assert m["settling_time_s"] == pytest.approx(TAU * math.log(50.0), abs=H * H / TAU)
    (step,) = step_metrics(t, x, y)
    assert step["tick"] == 0 and step["start_s"] == 0.0 and step["from"] == 0.0 and step["to"] == 1.0
    assert step["t10_s"] == pytest.approx(TAU * math.log(10.0 / 9.0), abs=H * H / TAU)
    assert step["t90_s"] == pytest.approx(TAU * math.log(10.0), abs=H * H / TAU)
    assert step["end_s"] == pytest.approx(10.0)


def test_first_order_integrals(first_order_run):
    t, x, y = first_order_run
    m = closed_loop_metrics(t, x, y)
    T = float(t[-1])
    # IAE = ∫ e^{-t/τ} dt = τ (1 - e^{-T/τ}); the trapezoid's error is h²/(12 τ).
    assert m["iae"] == pytest.approx(TAU * (1.0 - math.exp(-T / TAU)), abs=H * H / (6.0 * TAU))
    # ISTAE: √t is not smooth at 0, the trapezoid's error is |ζ(-1/2)| h^{3/2} ≈ 0.208 h^{3/2}.
    assert m["istae"] == pytest.approx(istae_first_order(T, TAU), abs=0.25 * H ** 1.5)
    assert abs(m["istae"] - istae_first_order(T, TAU)) > 0.15 * H ** 1.5   # the trapezoid, not exact
    # Sums over the ticks are geometric series: q = e^{-h/τ}, n ticks.
    n, q = t.size, math.exp(-H / TAU)
    assert m["cumulative_error"] == pytest.approx((1.0 - q ** n) / (1.0 - q), rel=1e-12)
    assert m["mse"] == pytest.approx((1.0 - q ** (2 * n)) / (n * (1.0 - q * q)), rel=1e-12)
    # On a uniform grid the trapezoid IAE is h·(Σ|e| - (|e0| + |e_end|)/2).
    e_end = math.exp(-T / TAU)
    assert m["iae"] == pytest.approx(H * (m["cumulative_error"] - 0.5 * (1.0 + e_end)), rel=1e-12)
    assert m["diverged"] == 0.0
    for key in ("effort_rms", "effort_tv", "saturation_s"):
        assert math.isnan(m[key])                     # no command given


def test_istae_time_is_from_the_first_tick(first_order_run):
    t, x, y = first_order_run
    a = closed_loop_metrics(t, x, y)
    b = closed_loop_metrics(t + 123.0, x, y)
    assert b["istae"] == pytest.approx(a["istae"], rel=1e-9)
    assert b["rise_time_s"] == pytest.approx(a["rise_time_s"], rel=1e-9)


def test_step_down_is_measured_like_a_step_up():
    t = np.arange(5001) * H
    x = np.zeros_like(t)
    y = 1.0 - first_order(t)                           # starts at 1, falls to the setpoint 0
    m = closed_loop_metrics(t, x, y)
    assert m["n_steps"] == 1.0 and m["overshoot_pct"] == 0.0
    assert m["rise_time_s"] == pytest.approx(TAU * math.log(9.0), abs=H * H / TAU)
    assert m["settling_time_s"] == pytest.approx(TAU * math.log(50.0), abs=H * H / TAU)


def test_segment_ending_before_settling_gives_nan():
    t = np.arange(1501) * H                            # 1.5 s < τ ln 50 ≈ 1.96 s
    m = closed_loop_metrics(t, np.ones_like(t), first_order(t))
    assert m["rise_time_s"] == pytest.approx(TAU * math.log(9.0), abs=H * H / TAU)
    assert math.isnan(m["settling_time_s"])
    t = np.arange(1001) * H                            # 1.0 s < τ ln 10 ≈ 1.15 s: 90 % never reached
    m = closed_loop_metrics(t, np.ones_like(t), first_order(t))
    assert math.isnan(m["rise_time_s"]) and math.isnan(m["settling_time_s"])


# --------------------------------------------------------------------------------------------------
# Pure step, second-order step, step sequences, sine
# --------------------------------------------------------------------------------------------------

def test_pure_step_response_has_zero_error():
    t = np.arange(1000) * 0.01
    x = np.where(t >= 2.0, 1.0, 0.0)
    m = closed_loop_metrics(t, x, x.copy())
    for key in ("overshoot_pct", "settling_time_s", "istae", "iae", "mse", "cumulative_error"):
        assert m[key] == 0.0, key
    assert m["n_steps"] == 1.0
    # A response that jumps with the setpoint rises within one tick: the ticks do not resolve its rise
    # time, so it is undefined with that reason (it used to be 0, the number a held staircase also gave).
    assert math.isnan(m["rise_time_s"]) and "within a tick" in m.undefined["rise_time_s"]
    (step,) = step_metrics(t, x, x)
    assert step["tick"] == 200 and step["start_s"] == pytest.approx(2.0)
    assert (step["from"], step["to"]) == (0.0, 1.0)


@pytest.mark.parametrize("zeta", [0.2, 0.3, 0.5])
def test_second_order_underdamped_step(zeta):
    wn = 10.0
    wd = wn * math.sqrt(1.0 - zeta ** 2)
    phi = math.acos(zeta)

    def y_of(t):
        return 1.0 - np.exp(-zeta * wn * t) / math.sqrt(1.0 - zeta ** 2) * np.sin(wd * t + phi)

    t = np.arange(5001) * H                            # 5 s, many settling times
    y = y_of(t)
    m = closed_loop_metrics(t, np.ones_like(t), y)
    os_frac = math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta ** 2))
    # The peak at π/ω_d falls between ticks; y is flat there, so the miss is O((ω_d h)²).
    assert m["overshoot_pct"] == pytest.approx(100.0 * os_frac, abs=100.0 * (wd * H) ** 2)
    # Rise and settling by root finding on the analytic response.
    tp = math.pi / wd
    t10 = brentq(lambda s: y_of(s) - 0.1, 0.0, tp)
    t90 = brentq(lambda s: y_of(s) - 0.9, 0.0, tp)
    assert m["rise_time_s"] == pytest.approx(t90 - t10, abs=1e-5)
    # Extrema at kπ/ω_d with |y - 1| = os^k; the last one outside 2 % is k*, the band is entered
    # for good between it and the next extremum.
    k_star = math.floor(math.log(0.02) / math.log(os_frac))
    ts = brentq(lambda s: abs(y_of(s) - 1.0) - 0.02, k_star * tp, (k_star + 0.5) * tp)
    assert m["settling_time_s"] == pytest.approx(ts, abs=1e-5)
    # The closed-loop overshoot agrees with the open-loop one on the same data.
    assert m["overshoot_pct"] == pytest.approx(overshoot_pct(np.ones_like(t), y, start_value=0.0))


def test_two_step_sequence_gives_two_entries():
    t = np.arange(10000) * H                           # 0 .. 10 s
    x = np.select([t >= 6.0, t >= 1.0], [0.5, 1.0], 0.0)
    y = np.zeros_like(t)
    for start, frm, to in ((1.0, 0.0, 1.0), (6.0, 1.0, 0.5)):
        seg = t >= start
        y[seg] = frm + (to - frm) * first_order(t[seg] - start)
    steps = step_metrics(t, x, y)
    assert len(steps) == 2
    for s, (start, frm, to) in zip(steps, ((1.0, 0.0, 1.0), (6.0, 1.0, 0.5)), strict=True):
        assert s["start_s"] == pytest.approx(start)
        assert (s["from"], s["to"]) == (frm, to)
        assert s["overshoot_pct"] == 0.0
        assert s["rise_time_s"] == pytest.approx(TAU * math.log(9.0), abs=H * H / TAU)
        assert s["settling_time_s"] == pytest.approx(TAU * math.log(50.0), abs=H * H / TAU)
    assert steps[0]["end_s"] == pytest.approx(6.0 - H)
    m = closed_loop_metrics(t, x, y)
    assert m["n_steps"] == 2.0
    assert m["rise_time_s"] == pytest.approx(TAU * math.log(9.0), abs=H * H / TAU)
    # The second step's IAE is half the first's (half the size): 1.5 τ less the tails past each segment,
    # plus the trapezoid's smear of each jump over the tick before it, h·|step|/2.
    iae = TAU * (1.0 - math.exp(-5.0 / TAU)) + 0.5 * TAU * (1.0 - math.exp(-(4.0 - H) / TAU))
    assert m["iae"] == pytest.approx(iae + 0.5 * H * (1.0 + 0.5), abs=H * H / TAU)


def test_aggregate_reports_worst_overshoot_and_mean_times():
    t = np.arange(4000) * 0.01
    x = np.select([t >= 30.0, t >= 20.0, t >= 10.0], [0.0, 1.0, 0.0], 1.0)
    y = x.copy()
    y[1000:1010] = -0.3                                # step 1 -> 0 at 10 s: 30 % overshoot
    y[2000:2005] = 1.1                                 # step 0 -> 1 at 20 s: 10 % overshoot
    steps = step_metrics(t, x, y)
    # A step at tick 0 too: the plant starts at x[0], so there is none there.
    assert [s["tick"] for s in steps] == [1000, 2000, 3000]
    assert [s["overshoot_pct"] for s in steps] == pytest.approx([30.0, 10.0, 0.0])
    # Last tick outside the 2 % band: 9 ticks (0.09 s) and 4 ticks after the step; the band's edge is
    # crossed between that tick (0.3 resp. 0.1 from the target, band 0.02) and the next (on target).
    settle = [0.09 + 0.01 * 0.28 / 0.30, 0.04 + 0.01 * 0.08 / 0.10, 0.0]
    assert [s["settling_time_s"] for s in steps] == pytest.approx(settle)
    m = closed_loop_metrics(t, x, y)
    assert m["overshoot_pct"] == pytest.approx(30.0)
    assert m["settling_time_s"] == pytest.approx(np.mean(settle))
    # The response jumps with the setpoint: rise not resolved by the ticks (undefined, not 0).
    assert math.isnan(m["rise_time_s"]) and m.undefined["rise_time_s"].startswith("step 1 of 3 (at 10.000 s)")


def test_sine_tracking_has_no_step_metrics():
    t = np.arange(2400) * 0.005                        # the paper's heli-sine at 200 Hz, 12 whole periods
    x = 0.3 * (np.sin(2.0 * np.pi * t) + 1.0)
    y = 0.3 * (np.sin(2.0 * np.pi * (t - 0.05)) + 1.0)
    # The plant starts 0.09 below the sine: a jump of 15 % of the range at tick 0, but into a moving
    # setpoint, so not a step.
    assert abs(x[0] - y[0]) > 0.1 * np.ptp(x)
    m = closed_loop_metrics(t, x, y)
    assert m["n_steps"] == 0.0 and step_metrics(t, x, y) == []
    for key in ("overshoot_pct", "rise_time_s", "settling_time_s"):
        assert math.isnan(m[key])
    # e = 0.6 sin(π f L) cos(2π f (t - L/2)) for the lag L: mean |cos| = 2/π, mean cos² = 1/2.
    amp = 0.6 * math.sin(math.pi * 0.05)
    assert m["cumulative_error"] == pytest.approx(t.size * amp * 2.0 / math.pi, rel=2e-3)
    assert m["mse"] == pytest.approx(amp ** 2 / 2.0, rel=2e-3)


# --------------------------------------------------------------------------------------------------
# Effort, saturation, divergence
# --------------------------------------------------------------------------------------------------

def test_effort_total_variation_and_rms_of_a_known_sequence():
    t = np.arange(5) * 0.1
    u = np.array([0.0, 1.0, -1.0, 2.0, 2.0])
    m = closed_loop_metrics(t, np.zeros(5), np.zeros(5), command=u)
    assert m["effort_tv"] == pytest.approx(1.0 + 2.0 + 3.0 + 0.0)
    assert m["effort_rms"] == pytest.approx(math.sqrt((0 + 1 + 1 + 4 + 4) / 5))
    assert math.isnan(m["saturation_s"])


def test_saturation_time_of_a_clipped_command():
    h = 1e-3
    t = np.arange(1001) * h                            # one period of 1 Hz
    u = np.clip(2.0 * np.sin(2.0 * np.pi * t), -1.0, 1.0)
    zeros = np.zeros_like(t)
    m = closed_loop_metrics(t, zeros, zeros, command=u, command_limits=(-1.0, 1.0))
    # |2 sin| >= 1 on [1/12, 5/12] and [7/12, 11/12]: 2/3 s, within a tick at each of 4 edges.
    assert m["saturation_s"] == pytest.approx(2.0 / 3.0, abs=4 * h)
    # The same from the simulation's flags, and their union with the command's.
    flags = (np.abs(u) >= 1.0).astype(np.int8)
    assert closed_loop_metrics(t, zeros, zeros, saturated=flags)["saturation_s"] == pytest.approx(
        m["saturation_s"])
    extra = np.zeros_like(flags)
    extra[450:550] = 1                                 # 0.1 s where the command is not clipped
    both = closed_loop_metrics(t, zeros, zeros, command=u, command_limits=(-1.0, 1.0), saturated=extra)
    assert both["saturation_s"] == pytest.approx(m["saturation_s"] + 100 * h)
    # Limits wider than the command: never saturated.
    wide = closed_loop_metrics(t, zeros, zeros, command=u, command_limits=(-5.0, 5.0))
    assert wide["saturation_s"] == 0.0


def test_diverged_on_nan_inf_and_bounds():
    t = np.arange(100) * 0.01
    x = np.ones_like(t)
    y = first_order(t, 0.1)
    assert closed_loop_metrics(t, x, y, bounds=(0.0, 1.0))["diverged"] == 0.0
    bad = y.copy()
    bad[60:] = np.nan
    m = closed_loop_metrics(t, x, bad)
    assert m["diverged"] == 1.0 and math.isnan(m["iae"])
    bad[60:] = np.inf
    assert closed_loop_metrics(t, x, bad)["diverged"] == 1.0
    past = y.copy()
    past[50] = 1.5
    assert closed_loop_metrics(t, x, past)["diverged"] == 0.0
    assert closed_loop_metrics(t, x, past, bounds=(0.0, 1.2))["diverged"] == 1.0


def test_bad_input_raises_the_package_error():
    t = np.arange(10) * 0.1
    with pytest.raises(McsReplayError, match="samples"):
        closed_loop_metrics(t, np.zeros(10), np.zeros(9))
    with pytest.raises(McsReplayError, match="increasing"):
        closed_loop_metrics(t[::-1], np.zeros(10), np.zeros(10))
    with pytest.raises(McsReplayError, match="needs the command"):
        closed_loop_metrics(t, np.zeros(10), np.zeros(10), command_limits=(-1.0, 1.0))
    with pytest.raises(McsReplayError, match="low < high"):
        closed_loop_metrics(t, np.zeros(10), np.zeros(10), bounds=(1.0, 0.0))


def test_metrics_table_describes_every_key():
    t = np.arange(10) * 0.1
    m = closed_loop_metrics(t, np.ones(10), np.zeros(10), command=np.zeros(10))
    assert [row.name for row in METRICS] == list(m)
    for name, unit, description, lower in METRICS:
        assert unit and description and lower in (True, False, None), name
        assert isinstance(m[name], float), name


# --------------------------------------------------------------------------------------------------
# Open-loop metrics (used by `mcs-replay filter`)
# --------------------------------------------------------------------------------------------------

def _smooth(t: np.ndarray) -> np.ndarray:
    return np.sin(2.0 * np.pi * 0.5 * t) + 0.5 * np.sin(2.0 * np.pi * 1.3 * t + 0.4)


@pytest.mark.parametrize("delay", [0.07, 0.075, 0.0])
def test_best_lag_recovers_the_delay(delay):
    h0 = 0.01
    t = np.arange(2000) * h0
    assert best_lag(_smooth(t), _smooth(t - delay), h0) == pytest.approx(delay, abs=1e-4)


def test_best_lag_of_a_constant_is_zero():
    assert best_lag(np.ones(100), np.zeros(100), 0.01) == 0.0


def test_open_loop_overshoot_and_steps():
    x = np.repeat([0.0, 1.0, 0.5], 100)
    assert step_indices(x).tolist() == [100, 200]
    q = x.copy()
    q[100:110] = 1.2                                   # 20 % past the 0 -> 1 step
    q[200:205] = 0.4                                   # 20 % past the 1 -> 0.5 step
    q[210:215] = 0.35                                  # 30 %
    assert overshoot_pct(x, q) == pytest.approx(30.0)
    assert overshoot_pct(x, x) == 0.0
    # A step at tick 0 only with start_value.
    y = np.ones(50)
    y[:5] = 1.5
    assert overshoot_pct(np.ones(50), y) == 0.0
    assert overshoot_pct(np.ones(50), y, start_value=0.0) == pytest.approx(50.0)


def test_rms():
    assert rms(np.array([3.0, -3.0, 3.0, -3.0])) == pytest.approx(3.0)
    assert math.isnan(rms(np.array([])))


@pytest.mark.parametrize("seed", range(4))
def test_forward_extremes_equal_a_window_by_window_search(seed):
    from mcs_replay.metrics import _forward_extremes

    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 400))
    x = np.round(rng.normal(size=n), 1)  # ties among the values too
    for m in sorted({1, 2, 3, n // 3 + 1, n // 2 + 1, n}):
        hi, lo = _forward_extremes(x, m)
        assert hi.tolist() == [float(np.max(x[i:i + m])) for i in range(n - m + 1)]
        assert lo.tolist() == [float(np.min(x[i:i + m])) for i in range(n - m + 1)]
