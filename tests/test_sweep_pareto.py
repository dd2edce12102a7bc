"""Sweep rankings only on meaningful metrics, and the lag-vs-roughness Pareto front (issue 13, item 6).

At h0/h = 0.5 MCS's q̈ is zero by construction (the paper's eq. 21: the factor 6 - 12 h0/h
vanishes), so before this change ``ratio=0.5`` won every q̈ metric of every sweep that reached it.
The rule that excludes it (:mod:`mcs_replay.pareto`) is checked on the generators it concerns and
end to end on a real PX4 log (samples/px4_quad_hops.ulg, a quadrotor's rate setpoints, BSD-3, see
samples/README.md) and the ACSL flight excerpt (tests/data/acsl_x8_pid); the front on hand-computed
points, against a brute-force dominance check, and through the table, the recording and the PNG.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import mcs_replay.cli.sweep_cmds  # noqa: F401 - registers the command
from mcs_replay.exceptions import SpecError
from mcs_replay.filters import FILTERS, mcs
from mcs_replay.jobs.sweep import DEFAULT_PARETO, SweepJob, parse_pareto, rms_d2q, run_sweep_job
from mcs_replay.pareto import at_bounds, constant_outputs, not_meaningful, pareto_front
from mcs_replay.signals import parse_signal_spec

from .conftest import SAMPLES
from .conftest import cli_in_process as cli

HOPS = SAMPLES / "px4_quad_hops.ulg"
ACSL = Path(__file__).parent / "data" / "acsl_x8_pid" / "log_20240613_121802_rows1296-1596.csv"
Q2_METRICS = {"rms_qdd", "peak_qdd", "rms_jerk", "noise_gain_qdd"}
H0 = 0.02


def _hops_job(tmp_path: Path | None = None, **kw) -> SweepJob:
    return SweepJob(logs=[HOPS], setpoints=[parse_signal_spec("roll=vehicle_rates_setpoint.roll")],
                    grids=kw.pop("grids", ["mcs:ratio=0.01:0.5:50"]), **kw)


# --------------------------------------------------------------------------------------------------
# The rule: which metric is not meaningful for which setting
# --------------------------------------------------------------------------------------------------

def test_mcs_qdd_is_identically_zero_at_ratio_one_half_and_only_there():
    x = np.random.default_rng(1).normal(size=500).cumsum()
    assert not np.any(mcs(x, H0, ratio=0.5).qdd)                # eq. 21: the factor 6 - 12 h0/h is 0
    assert np.any(mcs(x, H0, ratio=0.49).qdd)
    why = not_meaningful(FILTERS["mcs"], {"ratio": 0.5}, H0)
    assert set(why) == Q2_METRICS and "eq. 21" in why["rms_qdd"]
    assert set(not_meaningful(FILTERS["mcs"], {"h": 2 * H0}, H0)) == Q2_METRICS  # h0/h = 0.5 given as h
    for r in (0.01, 0.06, 0.2113, 5 / 12, 0.49):
        assert not_meaningful(FILTERS["mcs"], {"ratio": r}, H0) == {}, r
    # above 0.5 q̈ is not zero but has the wrong sign: the paper's remark after Lemma 3
    with pytest.warns(Warning):
        assert np.any(mcs(x, H0, ratio=0.6).qdd)
    assert set(not_meaningful(FILTERS["mcs"], {"ratio": 0.6}, H0)) == Q2_METRICS
    assert "wrong sign" in not_meaningful(FILTERS["mcs"], {"ratio": 0.6}, H0)["rms_qdd"]


def test_the_rule_is_the_generators_not_the_signals():
    # sg: a polynomial of order 0 has no q̇ nor q̈, of order 1 no q̈; q is never excluded, nor are the
    # generators whose q is the setpoint itself (fd, bd: they really have no lag)
    def sg(order: int) -> list[str]:
        return constant_outputs(FILTERS["sg"].linear_form(H0, 0.0, {"window": 9, "order": order}), H0)

    assert (sg(0), sg(1), sg(2)) == (["qd", "qdd"], ["qdd"], [])
    for name in ("fd", "bd", "cf2", "levant"):
        assert not_meaningful(FILTERS[name], {}, H0) == {}, name
    # a smooth setpoint makes a q̈ small, never excluded: the rule does not look at the signal
    assert not_meaningful(FILTERS["mcs"], {"ratio": 0.06}, H0) == {}


def test_constant_outputs_reads_every_markov_parameter_of_a_long_delay():
    from mcs_replay.filters import LinearForm

    m = 12  # a delay line: x reaches the last state after 12 ticks
    A = np.eye(m, k=-1)
    B = np.zeros(m)
    B[0] = 1.0
    C = np.zeros((3, m))
    C[0, 0] = 1.0          # q: the first state
    C[1, m - 1] = 1.0      # q̇: the last one only, 11 ticks later
    form = LinearForm(A=A, B=B, C=C, D=np.zeros(3), s0=np.zeros(m))
    assert constant_outputs(form, H0) == ["qdd"]  # q̈ reads no state: constant; q̇ is not, though late


# --------------------------------------------------------------------------------------------------
# The Pareto front
# --------------------------------------------------------------------------------------------------

def test_pareto_front_of_hand_computed_points():
    # lag, roughness of seven settings; by hand: A (0, 9) has the least lag; B (1, 5) and C (2, 2) trade;
    # D (2, 3) is beaten by C; E (3, 2) by C (equal roughness, more lag); F (4, 1) is the smoothest;
    # G (5, 1) is beaten by F; H and I (NaN: undefined) are never on it, and beat nobody though (0, 0)
    x = np.array([0, 1, 2, 2, 3, 4, 5, np.nan, 0.0])
    y = np.array([9, 5, 2, 3, 2, 1, 1, 0.0, np.nan])
    assert pareto_front(x, y).tolist() == [True, True, True, False, False, True, False, False, False]
    # equal points are on it together; an infinite value (a NaN run) never is
    assert pareto_front(np.array([1.0, 1.0, 2.0]), np.array([1.0, 1.0, 0.5])).tolist() == [True, True, True]
    assert pareto_front(np.array([np.inf, 1.0]), np.array([0.0, 1.0])).tolist() == [False, True]
    assert pareto_front(np.array([np.nan]), np.array([np.nan])).tolist() == [False]
    assert pareto_front(np.array([]), np.array([])).tolist() == []


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.sampled_from([0.0, 1.0, 2.0, 3.0, np.nan, np.inf]),
                          st.sampled_from([0.0, 1.0, 2.0, 3.0, np.nan])), max_size=12))
def test_pareto_front_equals_brute_force_dominance(points):
    x = np.array([p[0] for p in points], dtype=float)
    y = np.array([p[1] for p in points], dtype=float)
    ok = np.isfinite(x) & np.isfinite(y)
    want = [bool(ok[i]) and not any(ok[j] and x[j] <= x[i] and y[j] <= y[i] and (x[j] < x[i] or y[j] < y[i])
                                     for j in range(len(x))) for i in range(len(x))]
    assert pareto_front(x, y).tolist() == want


def test_rms_d2q_is_the_second_difference_of_q():
    q = np.array([0.0, 1.0, 4.0, 9.0])  # k²: second difference 2 everywhere
    assert rms_d2q(q, 0.5) == pytest.approx(2.0 / 0.25)
    assert np.isnan(rms_d2q(q[:2], 0.5))


def test_parse_pareto():
    assert parse_pareto(None, False) == DEFAULT_PARETO["open"] == ("lag_s", "rms_d2q")
    assert parse_pareto("rms_error, noise_gain_qd", False) == ("rms_error", "noise_gain_qd")
    assert parse_pareto(None, True) == ("iae", "effort_tv")
    assert parse_pareto("rise_time_s,effort_tv", True) == ("rise_time_s", "effort_tv")
    for bad in ("lag_s", "lag_s,lag_s", "lag_s,istae", "a,b,c"):
        with pytest.raises(SpecError):
            parse_pareto(bad, False)


# --------------------------------------------------------------------------------------------------
# End to end on a real PX4 log
# --------------------------------------------------------------------------------------------------

def test_ratio_one_half_no_longer_wins_the_qdd_metrics_on_a_real_px4_log():
    report = run_sweep_job(_hops_job())
    best = {b["metric"]: b for b in report.best}
    for m in Q2_METRICS:
        assert best[m]["setting"] != "mcs[ratio=0.5]", m  # before: it won all four with 0
        assert best[m]["setting"] is not None and best[m]["mean"] > 0 and best[m]["n_excluded"] == 1
    (ex,) = report.excluded
    assert ex["setting"] == "mcs[ratio=0.5]" and set(ex["metrics"]) == Q2_METRICS and "eq. 21" in ex["reason"]
    # its value is kept (0, as computed), only the ranking leaves it out
    row = next(r for r in report.rows if r["setting"] == "mcs[ratio=0.5]")
    assert row["rms_qdd"] == 0.0 and set(json.loads(row["not_meaningful"])) == Q2_METRICS
    ranked = run_sweep_job(_hops_job(metric="rms_qdd")).ranking
    assert "mcs[ratio=0.5]" not in {r["setting"] for r in ranked} and len(ranked) == 49
    # lag and roughness of q itself are meaningful for it: ratio 0.5 lags least of the MCS settings
    assert best["lag_s"]["setting"] == "mcs[ratio=0.5]"


def test_a_front_on_an_excluded_metric_leaves_the_setting_out(tmp_path):
    # without the rule, ratio=0.5 (least lag AND rms_qdd = 0) would be the whole front, dominating the rest
    report = run_sweep_job(_hops_job(pareto=("lag_s", "rms_qdd"), table=tmp_path / "t.csv"))
    front = [f["setting"] for f in report.pareto]
    assert "mcs[ratio=0.5]" not in front and len(front) > 1
    (note,) = report.pareto_notes
    assert note["left_out"] == 1 and "rms_qdd not meaningful" in note["why"]
    t = pd.read_csv(tmp_path / "t.csv").set_index("setting")
    assert not t.loc["mcs[ratio=0.5]", "pareto"]


def test_front_in_the_table_summary_and_terminal_on_a_real_px4_log(capsys, tmp_path):
    table, summary = tmp_path / "t.csv", tmp_path / "s.csv"
    code, out, err = cli(capsys, "sweep", str(HOPS), "-s", "roll=vehicle_rates_setpoint.roll",
                         "-f", "mcs:ratio=0.01:0.5:50", "-f", "fd", "-f", "cf2:wn=5|50,zeta=0.2",
                         "--table", str(table), "--summary", str(summary), "--jobs", "1")
    assert code == 0, err
    t = pd.read_csv(table)
    assert t["pareto"].dtype == bool and "not_meaningful" in t.columns
    # the column is the front of (lag_s, rms_d2q): exactly the rows no other row beats in both
    x, y = t["lag_s"].to_numpy(), t["rms_d2q"].to_numpy()
    dominated = [bool(np.any((x <= x[i]) & (y <= y[i]) & ((x < x[i]) | (y < y[i])))) for i in range(len(t))]
    assert t["pareto"].tolist() == [not d for d in dominated]
    s = pd.read_csv(summary)
    assert s["pareto"].tolist() == t["pareto"].tolist()  # one log: the means' front is the log's
    front = t[t["pareto"]].sort_values("lag_s")
    assert front.iloc[0]["setting"] == "fd"                        # q = x: no lag, the roughest
    assert front.iloc[-1]["setting"] == "mcs[ratio=0.01]"          # the smoothest, the most lag
    assert "cf2[wn=5,zeta=0.2]" not in set(front["setting"])       # underdamped: lags and rings
    # the terminal lists the front sorted by lag, says the smooth end is at the grid's edge, and why
    # ratio=0.5 is not ranked by the q̈ metrics
    assert "Pareto front — roll: lag_s against rms_d2q" in out
    listed = out[out.index("Pareto front — roll"):]
    assert listed.index("│ fd ") < listed.index("mcs[ratio=0.48]") < listed.index("mcs[ratio=0.01]")
    assert "mcs[ratio=0.01] is at the grid's edge (ratio=0.01 is the lowest value swept)" in out
    assert "not ranked by rms_qdd, peak_qdd, rms_jerk, noise_gain_qdd (roll): mcs[ratio=0.5]" in out
    assert "on front" in out


def test_the_acsl_flight_through_sweep_prints_its_front(capsys):
    code, out, err = cli(capsys, "sweep", str(ACSL), "--time-column", "Current time [s]",
                         "-s", "roll=Roll reference [rad]",
                         "-f", "mcs:ratio=0.02:0.5:10", "-f", "cf2:wn=10|40", "--jobs", "1")
    assert code == 0, err
    assert "Pareto front — roll: lag_s against rms_d2q" in out
    assert "not ranked by rms_qdd, peak_qdd, rms_jerk, noise_gain_qdd (roll): mcs[ratio=0.5]" in out


def test_an_undefined_metric_keeps_a_setting_off_the_front(tmp_path):
    # levant has no closed-form noise gain (NaN): it is never on a front of noise_gain_qd, and the
    # notes say why; on the default front (defined for it) it may be
    job = _hops_job(grids=["mcs:ratio=0.02:0.4:6", "levant"], pareto=("lag_s", "noise_gain_qd"))
    report = run_sweep_job(job)
    assert "levant" not in {f["setting"] for f in report.pareto}
    (note,) = report.pareto_notes
    assert note["left_out"] == 1 and "noise_gain_qd undefined" in note["why"]
    agg = {a["setting"]: a for a in report.aggregates}
    assert agg["levant"]["pareto"] is False and np.isnan(agg["levant"]["noise_gain_qd_mean"])


def test_plot_and_recording_of_the_front(tmp_path):
    png, rrd = tmp_path / "front.png", tmp_path / "sweep.rrd"
    report = run_sweep_job(_hops_job(grids=["mcs:ratio=0.02:0.5:12", "fd", "cf2:wn=5,zeta=0.2"], plot=png,
                                     rrd=rrd, overlays=1, overlay_logs=1))
    assert not next(a for a in report.aggregates if a["filter"] == "cf2")["pareto"]  # a dominated point
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    assert png in report.written and rrd in report.written
    rerun = str(Path(sys.executable).with_name("rerun"))
    verify = subprocess.run([rerun, "rrd", "verify", str(rrd)], capture_output=True, text=True)
    assert verify.returncode == 0, verify.stderr
    printed = subprocess.run([rerun, "rrd", "print", str(rrd)], capture_output=True, text=True).stdout
    for entity in ("/pareto/roll/front ", "/pareto/roll/dominated ", "/pareto/roll/front_line ",
                   "/pareto_notes "):
        assert entity in printed, entity


def test_matplotlib_is_imported_only_for_a_plot():
    code = ("import sys, mcs_replay.cli.app, mcs_replay.jobs.sweep, mcs_replay.io.pareto_plot; "
            "assert 'matplotlib' not in sys.modules, 'imported at start'")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


def test_plot_must_be_a_picture(capsys, tmp_path):
    code, _, err = cli(capsys, "sweep", str(HOPS), "-s", "roll=vehicle_rates_setpoint.roll", "-f", "mcs",
                       "--plot", str(tmp_path / "front.jpg"))
    assert code == 2 and "must end in .png or .svg or .html" in err


# --------------------------------------------------------------------------------------------------
# tune: a best value at its bound is said so
# --------------------------------------------------------------------------------------------------

def test_at_bounds_and_tune_notes():
    from mcs_replay.cli.tune_cmds import _tune_notes

    bounds = {"kp": (1.0, 100.0), "ratio": (0.005, 0.5), "kd": (0.0, 50.0)}
    assert at_bounds({"kp": 100.0, "ratio": 0.5, "kd": 20.0}, bounds) == {"kp": "upper", "ratio": "upper"}
    assert at_bounds({"kd": 0.01}, bounds) == {"kd": "lower"}
    report = SimpleNamespace(best={"kp": 60.0, "ratio": 0.5}, bounds=bounds, best_spec="mcs:ratio=0.5,kp=60")
    notes = _tune_notes(report)
    assert any("ratio = 0.5 is at its upper bound (0.005:0.5)" in n for n in notes)
    assert any("q̈ is identically zero" in n for n in notes)
    assert _tune_notes(SimpleNamespace(best={"kp": 60.0}, bounds=bounds, best_spec="mcs:kp=60")) == []


def test_the_front_of_several_logs_is_the_front_of_the_means(capsys, tmp_path):
    import shutil

    logs = [tmp_path / "a.ulg", tmp_path / "b.ulg"]
    for p in logs:
        shutil.copy(HOPS, p)
    code, out, err = cli(capsys, "sweep", *map(str, logs), "-s", "roll=vehicle_rates_setpoint.roll",
                         "-f", "mcs:ratio=0.02:0.5:8", "-f", "cf2:wn=5,zeta=0.2", "--jobs", "1",
                         "--table", str(tmp_path / "t.csv"), "--summary", str(tmp_path / "s.csv"))
    assert code == 0, err
    t, s = pd.read_csv(tmp_path / "t.csv"), pd.read_csv(tmp_path / "s.csv")
    assert len(t) == 2 * len(s) and (s["n_logs"] == 2).all()
    # the same flight twice: each log's front is the means' front
    for log in map(str, logs):
        assert t[t["log"] == log]["pareto"].tolist() == s["pareto"].tolist()
    x, y = s["lag_s_mean"].to_numpy(), s["rms_d2q_mean"].to_numpy()
    assert s["pareto"].tolist() == pareto_front(x, y).tolist() and s["pareto"].sum() >= 2
    assert "(mean over the logs, lower is better in both; sorted by lag_s)" in out
