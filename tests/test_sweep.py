"""``sweep``: grid parsing, the batched kernel against the filters, noise gains, sweeps end to end."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import mcs_replay.cli.sweep_cmds  # noqa: F401 - registers the command until the CLI package imports it
from mcs_replay.exceptions import InputError, McsReplayWarning, SpecError
from mcs_replay.filters import FILTERS, LinearForm, bd, cf2, fd, mcs, run_linear_form
from mcs_replay.filters.batch import (
    LANES,
    MAX_BATCH_ORDER,
    batch_stats,
    noise_gains,
    output_stats,
    ramp_lag,
    run_batch,
    run_batch_reference,
)
from mcs_replay.jobs.sweep import OPEN_LOOP_METRICS, SweepJob, aggregate_rows, run_sweep_job
from mcs_replay.jobs.sweep_grid import (
    check_settings,
    expand_grids,
    parse_gains,
    parse_grid_spec,
    parse_grid_values,
    parse_run_grid_spec,
)
from mcs_replay.metrics import best_lag
from mcs_replay.signals import parse_signal_spec
from mcs_replay.ticks import Window

from .conftest import SAMPLES, assert_one_line_error
from .conftest import cli_in_process as cli

HELI = SAMPLES / "helicopter_telemetry.csv"
JOY = SAMPLES / "joystick_session.mcap"
GAINS = ("kp", "ki", "kd")


# --------------------------------------------------------------------------------------------------
# Grids
# --------------------------------------------------------------------------------------------------

def test_linear_and_log_grids_lists_and_plain_values():
    g = parse_grid_spec("mcs:ratio=0.01:0.5:50")
    (ax,) = g.axes
    assert ax.key == "ratio" and len(ax.values) == 50 and g.size == 50
    np.testing.assert_allclose(ax.values, np.linspace(0.01, 0.5, 50), rtol=0, atol=1e-15)
    assert ax.values[0] == 0.01 and ax.values[-1] == 0.5
    (lg,) = parse_grid_spec("mcs:ratio=0.01:0.5:5:log").axes
    np.testing.assert_allclose(lg.values, np.geomspace(0.01, 0.5, 5))
    (li,) = parse_grid_spec("fd:tau=0.002|0.005|0.01").axes
    assert li.values == (0.002, 0.005, 0.01) and li.texts == ("0.002", "0.005", "0.01")
    (named,) = parse_grid_spec("mcs:ratio=d1|0.1").axes
    assert named.values[0] == pytest.approx(0.5 - 3**0.5 / 6) and named.texts == ("d1", "0.1")
    assert parse_grid_spec("mcs").size == 1 and parse_grid_spec("mcs").axes == ()


def test_several_gridded_parameters_make_their_product_with_unique_labels():
    g = parse_grid_spec("cf2:wn=10|20|30,zeta=0.7|1")
    s = expand_grids([g])
    assert len(s) == 6
    assert [x.label for x in s[:3]] == ["cf2[wn=10,zeta=0.7]", "cf2[wn=10,zeta=1]", "cf2[wn=20,zeta=0.7]"]
    assert s[1].filter.params == {"wn": 10.0, "zeta": 1.0} and s[1].index == (0, 1)
    # labels show the fewest digits (>= 3) that tell the values apart, and stay unique across grids
    labels = [x.label for x in expand_grids([parse_grid_spec("mcs:ratio=0.01:0.5:50"),
                                             parse_grid_spec("mcs:ratio=0.01|0.2"), parse_grid_spec("mcs"),
                                             parse_grid_spec("mcs")])]
    assert len(set(labels)) == len(labels)
    assert "mcs[ratio=0.0200]" not in labels and "mcs[ratio=0.02]" in labels
    assert labels[-2:] == ["mcs", "mcs_2"] and "mcs[ratio=0.01]_2" in labels
    # a label= replaces the name
    assert expand_grids([parse_grid_spec("mcs:ratio=0.1|0.2,label=fast")])[0].label == "fast[ratio=0.1]"


def test_integer_parameters_round_a_range_and_drop_repeats():
    (ax,) = parse_grid_spec("sg:window=5:10:20").axes
    assert ax.values == (5, 6, 7, 8, 9, 10) and all(isinstance(v, int) for v in ax.values)


def test_run_grids_take_gains_and_outer_keys():
    g = parse_run_grid_spec("mcs:ratio=0.01:0.2:10,kp=40|45", GAINS)
    s = expand_grids([g])
    assert len(s) == 20 and s[1].gains == {"kp": 45.0} and s[1].filter.params == {"ratio": 0.01}
    assert s[1].label == "mcs[ratio=0.01,kp=45]" and s[1].values == {"ratio": 0.01, "kp": 45.0}
    o = expand_grids([parse_run_grid_spec("mcs:ratio=0.06,outer_ratio=0.02|0.03", ["kp_att"])])
    assert o[0].outer is not None and o[0].outer.params == {"ratio": 0.02}
    assert parse_gains("kp=40, ki=4", GAINS) == {"kp": 40.0, "ki": 4.0}


@pytest.mark.parametrize(("text", "fragment"), [
    ("mcs:ratio=0.01:0.5", "is not a grid"),
    ("mcs:ratio=0.01:0.5:10:20:30", "is not a grid"),
    ("mcs:ratio=0.01:0.5:0", "is empty (count 0"),
    ("mcs:ratio=0.01:0.5:-3", "is empty"),
    ("mcs:ratio=0.01:0.5:2.5", "is not a whole number"),
    ("mcs:ratio=0.01:0.5:many", "is not a whole number"),
    ("mcs:ratio=0.5:0.01:10", "stop 0.01 < start 0.5"),
    ("mcs:ratio=0.5:0.01:10:log", "stop 0.01 < start 0.5"),
    ("mcs:ratio=0:0.5:10:log", "needs start > 0"),
    ("mcs:ratio=0.1:0.1:5", "one value 5 times"),
    ("mcs:ratio=0.1:0.2:3:cubic", "is not a scale"),
    ("mcs:ratio=0.1||0.2", "empty value"),
    ("mcs:ratio=a:0.2:3", "is not a number"),
    ("mcs:ratio=nan:0.2:3", "is not finite"),
    ("mcs:tau=0.1", "takes no 'tau'"),
    ("mcs:kp=40", "takes no 'kp'"),
    ("mcs:ratio=0.1,ratio=0.2", "given twice"),
    ("mcs:ratio", "is not key=value"),
    ("mcs:", "nothing after ':'"),
    ("nope:a=1", "unknown filter"),
    ("fd:tau=x|0.1", "is not a number"),
    ("sg:window=5.5", "whole number"),
])
def test_bad_grids_are_spec_errors_naming_the_spec(text, fragment):
    with pytest.raises(SpecError) as e:
        parse_grid_spec(text)
    assert fragment in str(e.value) and repr(text) in str(e.value)


def test_values_a_filter_refuses_are_named_with_the_setting():
    g = parse_grid_spec("mcs:ratio=0.3:1.2:10")
    with pytest.raises(SpecError, match=r"filter 'mcs:ratio=0.3:1.2:10': setting mcs\[ratio=1\]: ratio h0/h"):
        check_settings(expand_grids([g]), 0.01, [g])
    g = parse_grid_spec("mcs:ratio=0.1,h=0.1|0.2")
    with pytest.raises(SpecError, match="either ratio or h"):
        check_settings(expand_grids([g]), 0.01, [g])
    with pytest.raises(SpecError, match="'kq' is not a gain"):
        parse_gains("kq=1", GAINS)


def test_a_filter_warning_is_told_once_per_grid():
    g = parse_grid_spec("mcs:ratio=0.3:0.9:7")
    with pytest.warns(McsReplayWarning) as rec:
        eff = check_settings(expand_grids([g]), 0.01, [g])
    assert len(eff) == 7 and eff[0]["ratio"] == pytest.approx(0.3)
    assert len(rec) == 1 and "and 3 more settings like it" in str(rec[0].message)


@settings(max_examples=300, deadline=None)
@given(st.one_of(st.text(alphabet=st.sampled_from(list("mcsfdbgw:=,|.0123456789-elogratiuhxn ")),
                         max_size=40),
                 st.text(max_size=40),
                 st.from_regex(r"(mcs|fd|sg|cf2):(ratio|tau|window|wn|kp)=[-0-9.e]{1,6}(:[-0-9.e]{1,6}){0,4}"
                               r"(:log)?(\|[0-9.]{1,4}){0,3}", fullmatch=True)))
def test_any_text_parses_or_is_a_spec_error(text):
    for parse in (parse_grid_spec, lambda t: parse_run_grid_spec(t, GAINS)):
        try:
            g = parse(text)
        except SpecError:
            continue
        assert g.size == len(g.settings()) >= 1


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=30))
def test_any_value_text_parses_or_is_a_spec_error(text):
    try:
        values, texts = parse_grid_values(text, lambda t: float(t) if t.strip() else 1 / 0)
    except SpecError:
        return
    except (ValueError, ZeroDivisionError):
        return  # the parser handed in refused the value: its own error
    assert len(values) == len(texts) >= 1


@settings(max_examples=100, deadline=None)
@given(st.floats(-1e3, 1e3), st.floats(1e-3, 1e3), st.integers(2, 200))
def test_a_linear_range_has_count_values_from_start_to_stop(start, width, count):
    text = f"{start!r}:{start + width!r}:{count}"
    values, texts = parse_grid_values(text)
    assert len(set(texts)) == len(texts) == len(values)
    assert values[0] == start and values[-1] == pytest.approx(start + width)
    assert np.all(np.diff(values) > 0)


# --------------------------------------------------------------------------------------------------
# The batched kernel
# --------------------------------------------------------------------------------------------------

H0 = 0.01
Q0 = 0.3


def _signal(n=3000, seed=1):
    rng = np.random.default_rng(seed)
    x = np.repeat(rng.uniform(-1, 1, n // 50 + 1), 50)[:n] + 0.05 * np.sin(np.arange(n) * 0.02)
    return x + 0.01 * rng.standard_normal(n)


def _forms():
    out = [(f"mcs:{r}", FILTERS["mcs"].linear_form(H0, Q0, {"ratio": r}))
           for r in np.geomspace(0.01, 0.5, 11)]
    out += [("bd", FILTERS["bd"].linear_form(H0, Q0, {}))]
    out += [(f"fd:{t}", FILTERS["fd"].linear_form(H0, Q0, {"tau": t})) for t in (0.0, 0.005, 0.02)]
    out += [(f"cf2:{h}", FILTERS["cf2"].linear_form(H0, Q0, {"wn": 20.0, "hold": h})) for h in (0, 1)]
    return out


def _close(a, b):
    # each output of each setting to 1e-12 of its own largest magnitude
    scale = np.maximum(1.0, np.max(np.abs(b), axis=-1, keepdims=True))
    return float(np.max(np.abs(a - b) / scale))


def test_batched_kernel_equals_the_plain_recursion_and_the_filters():
    x = _signal()
    _, forms = zip(*_forms(), strict=True)
    assert len(forms) % LANES != 0  # the last block is padded
    got = run_batch(x, forms)
    assert got.shape == (len(forms), 3, x.size)
    assert _close(got, run_batch_reference(x, forms)) < 1e-12
    ratios = np.geomspace(0.01, 0.5, 11)
    direct = [mcs(x, H0, ratio=r, q0=Q0) for r in ratios] + [bd(x, H0, q0=Q0)]
    direct += [fd(x, H0, tau=t, q0=Q0) for t in (0.0, 0.005, 0.02)]
    direct += [cf2(x, H0, wn=20.0, hold=h, q0=Q0) for h in (0, 1)]
    assert _close(got, np.array([np.stack(d) for d in direct])) < 1e-12


def test_batched_stats_equal_the_stats_of_the_stored_outputs():
    x = _signal(2000, seed=2)
    for forms in ([f for _, f in _forms()[:11]], [f for _, f in _forms()[11:]]):
        st_ = batch_stats(x, H0, forms, keep_q=True)
        for j, f in enumerate(forms):
            out = run_linear_form(f, x)
            ref = output_stats(x, H0, out)
            for k, v in ref.items():
                assert getattr(st_, k)[j] == pytest.approx(v, rel=1e-12, abs=1e-12), k
            np.testing.assert_allclose(st_.q[j], out.q, rtol=0, atol=1e-12 * max(1.0, np.abs(out.q).max()))
    assert batch_stats(x, H0, forms).q is None


def test_the_kernel_refuses_long_forms_and_one_sample_has_no_jerk():
    sg = FILTERS["sg"].linear_form(H0, Q0, {"window": 25})
    assert sg.order > MAX_BATCH_ORDER
    with pytest.raises(SpecError, match="states"):
        batch_stats(_signal(100), H0, [sg])
    one = batch_stats(np.array([1.0]), H0, [FILTERS["mcs"].linear_form(H0, 0.0, {"ratio": 0.1})])
    assert np.isnan(one.rms_jerk[0]) and one.rms_error[0] == pytest.approx(1.0)


def _lyapunov_kron(form: LinearForm) -> np.ndarray:
    m = form.order
    P = np.linalg.solve(np.eye(m * m) - np.kron(form.A, form.A), np.outer(form.B, form.B).ravel())
    P = P.reshape(m, m)
    return np.sqrt(form.D**2 + np.einsum("ri,ij,rj->r", form.C, P, form.C))


@pytest.mark.parametrize("spec", ["mcs:ratio=0.06", "mcs:ratio=0.3", "fd:tau=0.02", "cf2:wn=20", "bd", "sg"])
def test_noise_gain_closed_form_matches_a_simulation(spec):
    """White noise of std 1 in: the measured std of q, q̇, q̈ is the closed form's within 3 %."""
    name, _, params = spec.partition(":")
    p = {k: float(v) for k, v in (kv.split("=") for kv in params.split(","))} if params else {}
    form = FILTERS[name].linear_form(H0, 0.0, p)
    gains = noise_gains(form)
    np.testing.assert_allclose(gains, _lyapunov_kron(form), rtol=1e-9)
    noise = np.random.default_rng(7).standard_normal(200_000)
    out = FILTERS[name](noise, H0, q0=0.0, **p)
    settle = 5000
    measured = np.array([np.std(o[settle:]) for o in out])
    np.testing.assert_allclose(measured, gains, rtol=0.03)


def test_noise_gains_of_known_filters():
    # backward differences: q̇ = (x[k] - x[k-1])/h0 has gain sqrt(2)/h0; q̈ sqrt(1 + 4 + 1)/h0²
    g = noise_gains(FILTERS["bd"].linear_form(H0, 0.0, {}))
    np.testing.assert_allclose(g, [1.0, np.sqrt(2) / H0, np.sqrt(6) / H0**2])
    # Savitzky–Golay: the norm of its coefficients, as the filter itself reports
    eff = FILTERS["sg"].describe(H0, {"window": 25})
    np.testing.assert_allclose(noise_gains(FILTERS["sg"].linear_form(H0, 0.0, {"window": 25})),
                               [eff["noise_gain_q"], eff["noise_gain_qd"], eff["noise_gain_qdd"]], rtol=1e-10)
    unstable = LinearForm(A=np.array([[1.0]]), B=np.array([1.0]), C=np.zeros((3, 1)), D=np.zeros(3),
                          s0=np.zeros(1))
    assert np.all(np.isinf(noise_gains(unstable)))


def test_ramp_lag_is_the_lag_best_lag_finds_on_a_ramp():
    form = FILTERS["mcs"].linear_form(H0, 0.0, {"ratio": 0.06})
    x = np.arange(4000) * H0 * 0.5
    q = run_linear_form(form, x).q
    assert best_lag(x, q, H0) == pytest.approx(ramp_lag(form) * H0, rel=1e-3)


# --------------------------------------------------------------------------------------------------
# Sweeps end to end
# --------------------------------------------------------------------------------------------------

def test_open_loop_sweep_on_the_csv_sample_table_read_back(capsys, tmp_path):
    table, summary, rrd = tmp_path / "t.csv", tmp_path / "s.csv", tmp_path / "s.rrd"
    code, out, err = cli(capsys, "sweep", str(HELI), "-s", "setpoint", "-m", "angle",
                         "-f", "mcs:ratio=0.01:0.5:20", "-f", "fd:tau=0.002|0.005|0.01",
                         "-f", "sg:window=5|25", "-f", "levant", "--table", str(table),
                         "--summary", str(summary), "--rrd", str(rrd), "--metric", "lag_s", "--jobs", "1")
    assert code == 0, err
    t = pd.read_csv(table)
    assert len(t) == 27 and set(t["log"]) == {str(HELI)} and t["setting"].is_unique  # 26 and the baseline
    assert t["setting"].iloc[-1] == "baseline fd"
    assert {"ratio", "tau", "window", *(m.name for m in OPEN_LOOP_METRICS)} <= set(t.columns)
    assert list(t.columns[:4]) == ["log", "setting", "filter", "axis"]
    mcs_rows = t[t["filter"] == "mcs"].sort_values("ratio")
    assert np.all(np.diff(mcs_rows["lag_s"]) < 0)            # a shorter horizon lags less
    assert np.all(np.diff(mcs_rows["noise_gain_qd"]) > 0)    # ... and passes more noise to q̇
    fd_rows = t[t["filter"] == "fd"]
    assert np.all(fd_rows["lag_s"] == 0) and np.all(fd_rows["rms_error"] == 0)  # fd's q is the setpoint
    # nonlinear: no closed form, measured (metrics.measured_noise_gains)
    gains = t.loc[t["setting"] == "levant", ["noise_gain_q", "noise_gain_qd", "noise_gain_qdd"]]
    assert (gains > 0).all(None)
    assert t.loc[t["setting"] == "sg[window=25]", "noise_gain_qd"].iloc[0] == pytest.approx(
        FILTERS["sg"].describe(1 / 200, {"window": 25})["noise_gain_qd"])
    s = pd.read_csv(summary)
    assert len(s) == 27 and s["n_logs"].eq(1).all()
    np.testing.assert_allclose(s["lag_s_mean"], t["lag_s"])
    # fd's lag is 0 by construction: the three fd settings and the baseline (fd) are not ranked by it
    assert "best setting per metric" in out and "top 10 of 23 by lag_s" in out
    assert rrd.stat().st_size > 0
    verify = subprocess.run([str(Path(sys.executable).with_name("rerun")), "rrd", "verify", str(rrd)],
                            capture_output=True, text=True)
    assert verify.returncode == 0, verify.stderr


def test_open_loop_sweep_on_the_mcap_sample_parquet_read_back(tmp_path):
    job = SweepJob(logs=[JOY], setpoints=[parse_signal_spec("roll=/joy.axes[0]*0.5")],
                   measured=[parse_signal_spec("roll=/attitude.roll")],
                   grids=["mcs:ratio=0.02:0.4:8:log", "cf2:wn=10|20,zeta=0.7|1"],
                   table=tmp_path / "t.parquet")
    report = run_sweep_job(job)
    t = pd.read_parquet(tmp_path / "t.parquet")
    assert len(t) == 13 and set(t["axis"]) == {"roll"} and (t["rate_hz"] == 50.0).all()  # and the baseline
    assert report.logs[0]["rate_reason"].startswith("median sample interval")
    got = t.set_index("setting")
    for r in report.rows:
        assert got.loc[r["setting"], "rms_error"] == pytest.approx(r["rms_error"])
    # the row of one setting is what the filter itself gives on the sampled setpoint
    from mcs_replay.io.readers import read_signals
    from mcs_replay.ticks import make_grid, sample_hold

    log = read_signals(JOY, [parse_signal_spec("roll=/joy.axes[0]*0.5"),
                             parse_signal_spec("roll=/attitude.roll")])
    grid = make_grid([log.signals[0]], 50.0, origin_ns=log.start_ns)
    x = sample_hold(log.signals[0], grid.t_ns)
    m0 = sample_hold(log.signals[1], grid.t_ns)[0]
    q0 = m0 if np.isfinite(m0) else x[0]  # the measured state at the first tick, if there is one
    out = cf2(x, grid.h0, wn=20.0, zeta=1.0, q0=q0)
    row = got.loc["cf2[wn=20,zeta=1]"]
    assert row["rms_error"] == pytest.approx(output_stats(x, grid.h0, out)["rms_error"], rel=1e-12)
    assert row["lag_s"] == pytest.approx(best_lag(x, out.q, grid.h0), rel=1e-12)
    best = {b["metric"]: b for b in report.best}
    ranked = [r for r in report.rows if "lag_s" not in json.loads(r["not_meaningful"])]  # not the fd baseline
    assert best["lag_s"]["setting"] == min(ranked, key=lambda r: r["lag_s"])["setting"]


def test_closed_loop_sweep_of_three_logs_and_100_settings_in_two_processes(capsys, tmp_path):
    logs = []
    for i in range(3):
        logs.append(tmp_path / f"heli{i}.csv")
        shutil.copy(HELI, logs[-1])
    args = ["sweep", *map(str, logs), "-s", "setpoint", "-m", "angle", "--plant", "helicopter",
            "-f", "mcs:ratio=0.01:0.5:50,kp=40|45", "--metric", "istae"]
    t0 = time.perf_counter()
    code, out, err = cli(capsys, *args, "--jobs", "2", "--table", str(tmp_path / "two.csv"))
    assert code == 0, err
    assert time.perf_counter() - t0 < 60
    code, _, err = cli(capsys, *args, "--jobs", "1", "--table", str(tmp_path / "one.csv"), "-q")
    assert code == 0, err
    assert (tmp_path / "two.csv").read_bytes() == (tmp_path / "one.csv").read_bytes()
    t = pd.read_csv(tmp_path / "one.csv")
    assert len(t) == 303 and t.groupby("log").size().eq(101).all()  # 100 and the baseline
    assert "the same content as" in err  # the same log three times: warned of
    row = t[t["setting"] == "mcs[ratio=0.01,kp=40]"].iloc[0]
    assert json.loads(row["gains"]) == {"kp": 40.0, "ki": 4.5, "kd": 20.0}  # kp given, the rest the paper's
    assert row["gains_given"] == "kp" and row["kp"] == 40.0 and row["mode"] == "fair"
    # the same log three times: the mean over the logs is each log's value, and the worst too
    assert t.groupby("setting")["istae"].nunique().eq(1).all()
    assert "top 10 of 101 by istae" in out and "kp=45 + paper's" in out


def test_closed_loop_rows_are_what_replay_scores(tmp_path):
    from mcs_replay.jobs.replay import ReplayJob, run_replay_job

    sp, m = [parse_signal_spec("setpoint")], [parse_signal_spec("angle")]
    report = run_sweep_job(SweepJob(logs=[HELI], setpoints=sp, measured=m, plant="helicopter",
                                    grids=["mcs:h=0.05|0.1", "fd:tau=0"], gains="kd=18",
                                    window=Window(end_s=5.0)))
    rep = run_replay_job(ReplayJob(log=HELI, setpoints=sp, measured=m, plant="helicopter",
                                   runs=["mcs:h=0.1,kd=18", "fd:tau=0,kd=18"], window=Window(end_s=5.0)))
    mine = {r["setting"]: r for r in report.rows}
    theirs = {r["run"]: r for r in rep.rows if r["source"] == "simulated"}
    for label, run in (("mcs[h=0.1]", "mcs"), ("fd[tau=0]", "fd")):
        for k in ("istae", "iae", "mse", "overshoot_pct", "effort_rms", "saturation_s"):
            assert mine[label][k] == pytest.approx(theirs[run][k], rel=1e-12, nan_ok=True), k
    assert json.loads(mine["fd[tau=0]"]["gains"]) == {"kp": 28.0, "ki": 2.5, "kd": 18.0}


def test_quadrotor_sweep_defaults_a_bare_filter_to_the_paper_setting():
    report = run_sweep_job(SweepJob(logs=[JOY], setpoints=[parse_signal_spec("roll=/joy.axes[0]*0.5")],
                                    plant="quadrotor", setpoint_mode="attitude",
                                    grids=["mcs", "mcs:ratio=0.2"], window=Window(end_s=6.0)))
    assert [r["setting"] for r in report.rows] == ["mcs", "mcs[ratio=0.2]", "baseline fd"]
    assert report.rows[0]["ratio"] == pytest.approx(0.06) and report.rows[0]["diverged"] == 0.0


def test_aggregates_leave_a_nan_out_and_count_it():
    values = {"a": (1.0, np.nan), "b": (np.nan, np.nan), "c": (3.0, 5.0)}
    rows = [{"setting": s, "axis": "x", "log": str(i), "m": v} for s, vs in values.items()
            for i, v in enumerate(vs)]
    from mcs_replay.metrics import Metric

    agg = {a["setting"]: a for a in aggregate_rows(rows, [Metric("m", "-", "", True)])}
    # one NaN log never makes a mean infinite: it is left out, and counted
    assert (agg["a"]["m_mean"], agg["a"]["m_worst"], agg["a"]["m_n_undefined"]) == (1.0, 1.0, 1)
    assert np.isnan(agg["b"]["m_mean"]) and agg["b"]["m_n_undefined"] == 2
    assert (agg["c"]["m_mean"], agg["c"]["m_median"], agg["c"]["m_worst"]) == (4.0, 4.0, 5.0)
    assert agg["c"]["m_p90"] == pytest.approx(4.8) and agg["c"]["m_n_undefined"] == 0


@pytest.mark.parametrize(("args", "fragments"), [
    (["-f", "mcs:ratio=0.01:0.5"], ["filter 'mcs:ratio=0.01:0.5'", "is not a grid"]),
    (["-f", "mcs:ratio=0.01:0.5:0"], ["is empty"]),
    (["-f", "mcs:tau=1"], ["takes no 'tau'"]),
    (["-f", "mcs:ratio=0.5:1.5:3", "--rate", "200"], ["setting mcs[ratio=1]", "outside (0, 1)"]),
    (["-f", "mcs:ratio=0.5:1.5:3"], ["setting mcs[ratio=1]", "outside (0, 1)"]),  # checked at the log's rate
    (["-f", "mcs", "--metric", "istae"], ["--metric", "unknown metric 'istae'"]),
    (["-f", "mcs", "--gains", "kp=1"], ["--gains needs --plant"]),
    (["-f", "mcs", "--plant", "helicopter", "--gains", "kq=1"], ["'kq' is not a gain"]),
    (["-f", "levant", "--plant", "helicopter"], ["no linear form"]),
    (["-f", "mcs", "--table", "out.xlsx"], ["out.xlsx", ".csv or .parquet"]),
    (["-f", "mcs", "--jobs", "0"], ["--jobs"]),
])
def test_bad_input_is_one_line(capsys, tmp_path, monkeypatch, args, fragments):
    monkeypatch.chdir(tmp_path)
    code, _, err = cli(capsys, "sweep", str(HELI), "-s", "setpoint", "-q", *args)
    assert_one_line_error(code, err, *fragments)


def test_an_error_in_a_worker_process_is_one_line(capsys, tmp_path):
    code, _, err = cli(capsys, "sweep", str(HELI), str(tmp_path / "missing.csv"), "-s", "setpoint",
                       "-f", "mcs", "--jobs", "2", "-q")
    assert_one_line_error(code, err, "missing.csv", "no such file")


def test_a_quadrotor_batch_keeping_a_few_signals_records_them_as_the_full_batch_does():
    from mcs_replay.metrics import scored_signals
    from mcs_replay.sim import Noise, Run
    from mcs_replay.sim.quadrotor_loop import SIGNALS, simulate_quadrotor
    from mcs_replay.sim.registry import get_plant
    from mcs_replay.spec import parse_filter_spec

    n = 400
    sp = {"roll": np.r_[np.zeros(20), np.full(n - 20, 0.3)], "z": np.full(n, 0.5)}
    runs = [Run(f"r{i}", parse_filter_spec(f"mcs:ratio={r}"), {"kp_att": 60.0}) for i, r in
            enumerate((0.02, 0.06, 0.2))] + [Run("wild", parse_filter_spec("fd:tau=0"), {"kp_att": 5000.0})]
    kw = {"setpoint_mode": "attitude", "noise": Noise(0.01, 1.0, 3)}
    full = simulate_quadrotor(sp, 0.01, runs, **kw)
    keep = scored_signals(get_plant("quadrotor"), list(sp))
    assert keep == {"roll", "z", "u1", "u2", "saturated"}
    few = simulate_quadrotor(sp, 0.01, runs, signals=keep, **kw)
    assert set(few.signals) == keep and len(SIGNALS) == 45
    np.testing.assert_array_equal(few.diverged_at, full.diverged_at)
    assert full.diverged_at[-1] > 0  # the tail after a divergence is NaN in both
    for name in keep:
        np.testing.assert_array_equal(few.signals[name], full.signals[name], err_msg=name)
    with pytest.raises(InputError, match="unknown signal 'rol'"):
        simulate_quadrotor(sp, 0.01, runs, signals=["rol"], **kw)


def _direct_best_lag(x, q, h0, max_lag_s):
    """The search best_lag replaced: every lag's error computed directly (O(n × lags))."""
    n = x.size
    lmax = int(min(round(max_lag_s / h0), n // 2))
    if lmax < 1 or np.ptp(x) == 0.0:
        return 0.0
    err = np.array([np.mean((q[lag:] - x[: n - lag]) ** 2) for lag in range(lmax + 1)])
    i = int(np.argmin(err))
    frac = 0.0
    if 0 < i < lmax:
        a, b, c = err[i - 1], err[i], err[i + 1]
        if a - 2.0 * b + c > 0:
            frac = 0.5 * (a - c) / (a - 2.0 * b + c)
    return float((i + frac) * h0)


def test_best_lag_by_fft_is_the_direct_search_to_the_last_bit():
    rng = np.random.default_rng(7)
    h0 = 0.01
    for trial in range(60):
        n = int(rng.integers(100, 3000))
        x = [np.cumsum(rng.standard_normal(n)), np.repeat(rng.standard_normal(n // 25 + 1), 25)[:n],
             np.sin(np.arange(n) * h0 * rng.uniform(0.2, 4.0)), np.arange(n) * 0.5,
             np.round(np.cumsum(rng.standard_normal(n))) * 1e6][trial % 5]
        q = [mcs(x, h0, ratio=float(rng.uniform(0.005, 0.5))).q, x.copy(),
             np.r_[np.full(7, x[0]), x[:-7]]][trial % 3]  # a filter, no delay at all, a pure delay
        for max_lag_s in (0.2, 1.0, 5.0):
            assert best_lag(x, q, h0, max_lag_s) == _direct_best_lag(x, q, h0, max_lag_s), (trial, max_lag_s)
    x = np.cumsum(rng.standard_normal(1000))
    assert best_lag(x, np.r_[np.full(7, x[0]), x[:-7]], h0) == pytest.approx(0.07, abs=1e-4)
