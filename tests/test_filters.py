"""The reference generators: fast equals reference, the paper's lemmas, stability, parameters."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mcs_replay.exceptions import FilterParameterError, McsReplayWarning, UnstableFilterError
from mcs_replay.filters import (
    D1,
    D2,
    FILTERS,
    bd,
    bd_reference,
    fd,
    fd_reference,
    mcs,
    mcs_poles,
    mcs_reference,
)

REFERENCES = {"mcs": mcs_reference, "bd": bd_reference, "fd": fd_reference}


def assert_close_rel(fast, ref, rel=1e-12, scales=(0.0, 0.0, 0.0)):
    """Max |fast - ref| <= rel x the output's scale: max |ref|, or the given scale of its terms."""
    for name, a, b, extra in zip(("q", "qd", "qdd"), fast, ref, scales, strict=True):
        scale = max(float(np.max(np.abs(b))), extra, 1e-300)
        err = float(np.max(np.abs(a - b)))
        assert err <= rel * scale, f"{name}: max error {err:g} > {rel:g} x {scale:g}"


def random_inputs(seed: int, n: int = 3000) -> np.ndarray:
    rng = np.random.default_rng(seed)
    kind = seed % 3
    if kind == 0:
        return np.cumsum(rng.normal(size=n))  # random walk
    if kind == 1:
        return np.repeat(rng.uniform(-5, 5, size=n // 50 + 1), 50)[:n]  # steps
    return rng.normal(size=n) * 1e3 + np.sin(np.arange(n) * 0.01)  # noise on a sine


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("ratio", [0.005, 0.025, 0.06, D1, D2, 0.49])
def test_mcs_fast_equals_reference(seed, ratio):
    x = random_inputs(seed)
    q0 = float(np.random.default_rng(seed + 100).normal())
    assert_close_rel(mcs(x, 0.01, ratio=ratio, q0=q0), mcs_reference(x, 0.01, ratio=ratio, q0=q0))


@settings(max_examples=40, deadline=None)
@given(
    x=st.lists(st.floats(-1e6, 1e6), min_size=1, max_size=300),
    ratio=st.floats(0.001, 0.5),
    h0=st.floats(1e-4, 0.1),
    q0=st.floats(-1e6, 1e6),
)
def test_mcs_fast_equals_reference_property(x, ratio, h0, q0):
    x = np.array(x)
    ref = mcs_reference(x, h0, ratio=ratio, q0=q0)
    # Where the outputs cancel (q̈ at ratio 0.5 is exactly 0), the reference's rounding is relative
    # to the terms Algorithm 1 adds up (lines 7 and 8), not to the result: measure against those.
    h = h0 / ratio
    e = np.abs(x[1:] - ref.q[:-1]) if x.size > 1 else np.zeros(1)
    v = np.abs(ref.qd[:-1]) if x.size > 1 else np.zeros(1)
    qd_terms = float(np.max(6 * h0**2 / h**3 * e + 6 * h0 * e / h**2 + v))
    qdd_terms = float(np.max(12 * h0 / h**3 * e + 6 / h**2 * e + 12 * h0 / h**2 * v + 6 / h * v))
    assert_close_rel(mcs(x, h0, ratio=ratio, q0=q0), ref, scales=(0.0, qd_terms, qdd_terms))


@pytest.mark.parametrize("name", ["bd", "fd"])
@pytest.mark.parametrize("seed", range(3))
def test_baselines_fast_equal_reference(name, seed):
    x = random_inputs(seed)
    params = {"tau": 0.008, "tau2": 1.4e-4} if name == "fd" else {}
    fast = FILTERS[name](x, 0.01, q0=0.5, **params)
    assert_close_rel(fast, REFERENCES[name](x, 0.01, q0=0.5, **params))


@pytest.mark.parametrize("ratio", [0.01, 0.06, D1, 0.3, D2])
def test_lemma1_one_step_from_rest(ratio):
    # q[0] = 0, qd[0] = 0, then the setpoint steps to X: q[1] = λ1 X, λ1 = 3r² - 2r³
    X = 2.5
    out = mcs_reference(np.array([0.0, X]), 0.005, ratio=ratio, q0=0.0)
    lam1 = 3 * ratio**2 - 2 * ratio**3
    assert out.q[1] == pytest.approx(lam1 * X, rel=1e-14)
    assert 0 < lam1 < 1
    fast = mcs(np.array([0.0, X]), 0.005, ratio=ratio, q0=0.0)
    assert fast.q[1] == pytest.approx(lam1 * X, rel=1e-14)


def test_lemma2_derivative_is_difference_quotient():
    # at r = 1/2 - √3/6: 6r - 6r² = 1, and q̇[k+1] = (x[k+1] - q[k]) / h for every k
    assert 6 * D1 - 6 * D1**2 == pytest.approx(1.0, abs=1e-15)
    r2 = 0.5 + math.sqrt(3) / 6  # the other root, removed by Lemma 3's remark
    assert 6 * r2 - 6 * r2**2 == pytest.approx(1.0, abs=1e-15)
    h0 = 0.005
    h = h0 / D1
    x = random_inputs(0, 500)
    for impl in (mcs, mcs_reference):
        out = impl(x, h0, ratio="d1", q0=0.1)
        np.testing.assert_allclose(out.qd[1:], (x[1:] - out.q[:-1]) / h, rtol=1e-10,
                                   atol=1e-12 * np.max(np.abs(out.qd)))


def test_lemma3_second_derivative_is_difference_quotient():
    # at r = 5/12: 6 - 12 r = 1, and q̈[k+1] = ((x[k+1] - q[k]) / h - q̇[k]) / h   (eq. 21)
    assert 6 - 12 * D2 == pytest.approx(1.0, abs=1e-15)
    h0 = 0.01
    h = h0 / D2
    x = random_inputs(1, 500)
    out = mcs(x, h0, ratio="d2", q0=-0.3)
    expect = ((x[1:] - out.q[:-1]) / h - out.qd[:-1]) / h
    np.testing.assert_allclose(out.qdd[1:], expect, rtol=1e-10, atol=1e-12 * np.max(np.abs(expect)))


def test_initial_state_and_no_added_delay():
    x = np.array([1.0, 1.0, 3.0, 3.0])
    out = mcs(x, 0.01, ratio=0.2, q0=0.25)
    assert (out.q[0], out.qd[0], out.qdd[0]) == (0.25, 0.0, 0.0)
    # tick k+1 already reacts to x[k+1]: the step at index 2 moves q[2]
    base = mcs(np.array([1.0, 1.0, 1.0, 1.0]), 0.01, ratio=0.2, q0=0.25)
    assert out.q[1] == base.q[1] and out.q[2] != base.q[2]
    assert mcs(x, 0.01).q[0] == 1.0  # default q0 = x[0]


@pytest.mark.parametrize("ratio", [0.01, 0.06, 0.1, D1, 0.3, D2, 0.45])
def test_steady_state_closed_forms(ratio):
    """Closed forms derived from the two-state recursion (see the README's filter notes).

    On a ramp x = a t, q lags by exactly h - h0 and q̇ = a. On a parabola x = t²/2 (ẍ = 1),
    q̈ settles at (1 - 2r)/(1 - r), not at 1: q̈ fits the true second derivative better as the
    ratio gets smaller, as the paper's remark after Lemma 3 says.
    """
    h0 = 0.01
    h = h0 / ratio
    t = np.arange(30000) * h0
    out = mcs(0.8 * t, h0, ratio=ratio)
    assert out.qd[-1] == pytest.approx(0.8, rel=1e-9)
    assert (0.8 * t[-1] - out.q[-1]) / 0.8 == pytest.approx(h - h0, rel=1e-7)
    out = mcs(t * t / 2, h0, ratio=ratio)
    assert out.qdd[-1] == pytest.approx((1 - 2 * ratio) / (1 - ratio), rel=1e-6)


def test_mcs_tracks_constant_and_ramp():
    h0 = 0.01
    n = 5000
    out = mcs(np.full(n, 2.0), h0, ratio=0.06, q0=0.0)
    assert out.q[-1] == pytest.approx(2.0, abs=1e-9) and abs(out.qd[-1]) < 1e-9
    slope = 0.7
    ramp = slope * np.arange(n) * h0
    out = mcs(ramp, h0, ratio=0.06)
    assert out.qd[-1] == pytest.approx(slope, rel=1e-9)
    assert abs(out.qdd[-1]) < 1e-9


@pytest.mark.parametrize("r", np.linspace(0.001, 0.999, 40))
def test_poles_inside_unit_circle_for_ratio_in_0_1(r):
    assert np.max(np.abs(mcs_poles(r))) < 1.0


def test_poles_equal_the_recursion():
    # the free response of Algorithm 1 (the reference loop) decays at the slowest pole's rate
    r, h0 = 0.06, 0.01
    out = mcs_reference(np.zeros(200), h0, ratio=r, q0=1.0)  # free response from (1, 0)
    p = np.sort(np.abs(mcs_poles(r)))
    # the free response decays at the slowest pole's rate
    rate = (out.q[150] / out.q[149])
    assert rate == pytest.approx(p[-1], rel=1e-6)


@pytest.mark.parametrize("ratio", [1.0, 1.2, 2.0, 0.0, -0.1])
def test_ratio_outside_unit_interval_refused_with_pole_magnitude(ratio):
    with pytest.raises(UnstableFilterError) as e:
        mcs(np.zeros(5), 0.01, ratio=ratio)
    mag = float(np.max(np.abs(mcs_poles(ratio))))
    assert f"{mag:.6g}" in str(e.value) and "magnitude" in str(e.value)
    assert mag >= 1.0


def test_ratio_above_half_warns_about_sign_change():
    with pytest.warns(McsReplayWarning, match="changes sign"):
        mcs(np.zeros(5), 0.01, ratio=0.7)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        mcs(np.zeros(5), 0.01, ratio=0.4)


def test_h_and_ratio_are_alternatives():
    x = random_inputs(2, 200)
    a = mcs(x, 0.005, h=0.05)
    b = mcs(x, 0.005, ratio=0.1)
    np.testing.assert_allclose(a.q, b.q, rtol=1e-13)
    with pytest.raises(FilterParameterError, match="not both"):
        mcs(x, 0.005, h=0.05, ratio=0.1)
    with pytest.raises(FilterParameterError):
        mcs(x, 0.005, h=-1.0)
    assert mcs(x, 0.005, ratio="d1").q[5] == mcs(x, 0.005, ratio=D1).q[5]


def test_bad_common_arguments():
    with pytest.raises(FilterParameterError):
        mcs(np.array([]), 0.01)
    with pytest.raises(FilterParameterError):
        bd(np.zeros(3), 0.0)
    with pytest.raises(FilterParameterError):
        fd(np.zeros(3), 0.01, tau=-1.0)
    with pytest.raises(FilterParameterError):
        mcs(np.zeros(3), 0.01, q0=float("nan"))


def test_bd_closed_form():
    h0 = 0.1
    x = np.array([0.0, 1.0, 3.0, 6.0])
    o = bd(x, h0, q0=0.0)
    np.testing.assert_allclose(o.qd, [0.0, 10.0, 20.0, 30.0])
    np.testing.assert_allclose(o.qdd, [0.0, 100.0, 100.0, 100.0])
    np.testing.assert_array_equal(o.q, x)


def test_fd_step_response_closed_form():
    # backward Euler of s/(1 + τ s) on a unit step: qd[k] = (1/(τ+h0)) (τ/(τ+h0))^k
    h0, tau = 0.01, 0.02
    x = np.ones(50)
    o = fd(x, h0, tau=tau, tau2=0.0, q0=0.0)
    k = np.arange(50)
    np.testing.assert_allclose(o.qd, (1 / (tau + h0)) * (tau / (tau + h0)) ** k, rtol=1e-12)
    # tau = 0 is the backward difference
    np.testing.assert_allclose(fd(x, h0, tau=0.0, tau2=0.0, q0=0.0).qd, bd(x, h0, q0=0.0).qd)
    np.testing.assert_allclose(fd(x, h0, tau=0.0, tau2=0.0, q0=0.0).qdd, bd(x, h0, q0=0.0).qdd)
    # a ramp's filtered derivative settles at the slope
    ramp = 0.5 * np.arange(2000) * h0
    assert fd(ramp, h0, tau=tau).qd[-1] == pytest.approx(0.5, rel=1e-9)


def test_every_registered_filter_has_the_common_call():
    x = random_inputs(0, 100)
    for name, f in FILTERS.items():
        out = f(x, 0.01)
        assert out._fields == ("q", "qd", "qdd"), name
        assert all(a.shape == x.shape and a.dtype == np.float64 for a in out)
        assert f.describe(0.01, {}) is not None


@pytest.mark.parametrize(("name", "params"), [
    ("mcs", {"ratio": 0.06}), ("mcs", {"h": 0.05}), ("bd", {}), ("fd", {}),
    ("fd", {"tau": 0.008, "tau2": 1.4e-4}),
])
@pytest.mark.parametrize("seed", range(3))
def test_linear_form_equals_the_filter(name, params, seed):
    """The state-space form the closed loops use is the same generator, padded or not."""
    from mcs_replay.filters import run_linear_form

    x = random_inputs(seed, 1000)
    f = FILTERS[name]
    form = f.linear_form(0.01, 0.3, params)
    expect = f(x, 0.01, q0=0.3, **params)
    assert_close_rel(run_linear_form(form, x), expect, rel=1e-11)
    assert_close_rel(run_linear_form(form.padded(4), x), expect, rel=1e-11)


PLAIN_KERNELS = [  # (module, kernel name, filter, parameter sets)
    ("_mcs", "_mcs_kernel", "mcs", [{}, {"ratio": 0.06}, {"ratio": 0.49}]),
    ("_fd", "_fd_kernel", "fd", [{}, {"tau": 0.008, "tau2": 1.4e-4}]),
    ("_cf2", "_cf2_kernel", "cf2", [{}, {"hold": 1}, {"wn": 200.0, "zeta": 0.3}]),
    ("_levant", "_levant_kernel", "levant", [{}, {"L": 5.0, "substeps": 3}]),
]


@pytest.mark.parametrize(("module", "kernel", "name", "param_sets"), PLAIN_KERNELS)
@pytest.mark.parametrize("seed", range(3))
def test_plain_kernel_equals_compiled_to_the_bit(monkeypatch, module, kernel, name, param_sets, seed):
    # small jobs run the kernels as plain Python (filters/_jit.py): the same numbers as numba's, every bit
    import importlib

    mod = importlib.import_module(f"mcs_replay.filters.{module}")
    k = getattr(mod, kernel)
    x = random_inputs(seed, 2000)
    x[::97] *= 1e-300 if seed == 2 else 1.0  # subnormal-range values among the rest
    for params in param_sets:
        outs = []
        for impl in (k.py_func, k.compiled()):
            monkeypatch.setattr(mod, kernel, impl)
            outs.append(FILTERS[name](x, 0.005, q0=0.25, **params))
        for a, b in zip(*outs, strict=True):
            assert np.array_equal(a.view(np.int64), b.view(np.int64)), (name, params)


def test_small_jobs_run_plain_then_numba_takes_over():
    # in a fresh process: a small call never imports numba; past the budget the compiled kernel runs
    import subprocess
    import sys

    code = ("import sys, numpy as np; from mcs_replay.filters import mcs, _jit; "
            "x = np.cumsum(np.ones(1000)); a = mcs(x, 0.01); print('numba' in sys.modules); "
            "b = mcs(np.cumsum(np.ones(_jit.PLAIN_BUDGET + 1)), 0.01); print('numba' in sys.modules); "
            "c = mcs(x, 0.01); print(bool((a.q == c.q).all() and (a.qdd == c.qdd).all()))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "True", "True"]


@pytest.mark.parametrize(("ticks", "numba_loaded"), [(400, False), (600, True)])
def test_a_job_past_the_plain_budget_compiles_every_kernel(ticks, numba_loaded):
    # budget 1000 units: 2 generators x 400 ticks run plain; x 600 ticks compile both (none runs plain first)
    import os
    import subprocess
    import sys

    code = ("import sys, numpy as np\n"
            "from mcs_replay.filters import _jit\n"
            "from mcs_replay.pipeline import run_pipeline\n"
            "from mcs_replay.signals import Signal, SignalPair\n"
            "from mcs_replay.spec import parse_filter_specs\n"
            f"t = np.arange({ticks}, dtype=np.int64) * 10_000_000\n"
            "run_pipeline([SignalPair(Signal('a', t, np.sin(t / 1e9)))], parse_filter_specs(['mcs', 'fd']))\n"
            "print('numba' in sys.modules, _jit._PLAIN_USED[0])")
    env = {**os.environ, "MCS_REPLAY_PLAIN_BUDGET": "1000"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    loaded, used = out.stdout.split()
    assert loaded == str(numba_loaded) and int(used) == (1000 if numba_loaded else 2 * ticks)
