"""Rankings with no winner by construction, and aggregates that survive real fleets (issue 14).

Before: ``fd`` and ``bd`` pass q = x, so their lag and tracking error were 0 and they won the default
ranking while their q̇ was never scored; ``mcs`` at h0/h = 0.5 has q̈ ≡ 0 and won four q̈ metrics;
one unsettled step made a log's settling time NaN and one NaN log made every fleet mean inf; ISTAE
grows with the log's length, so the longest logs decided; a setpoint constant for the whole flight
was averaged in with every metric 0. The degenerate cases are built here from the real samples
(samples/helicopter_telemetry.csv, the paper's rig; samples/px4_quad_hops.ulg and
samples/px4_manual_flight.ulg, PX4 flights, BSD-3: see samples/README.md): the helicopter log whose
settling time is undefined (a step that does not settle within its hold), its first 3 s (a short
log), the same flight twice in a row (a long log of the same behaviour), the same log with its
setpoint held constant, and one with a settled step.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import mcs_replay.cli.sweep_cmds  # noqa: F401 - registers the command
from mcs_replay.filters import FILTERS, cf2
from mcs_replay.filters.batch import noise_gains
from mcs_replay.jobs.sweep import (
    DEFAULT_METRIC,
    DEFAULT_PARETO,
    OPEN_LOOP_METRICS,
    SweepJob,
    _log_names,
    content_hash,
    run_sweep_job,
)
from mcs_replay.metrics import CHOICES, measured_noise_gains, quiet_setpoint, reference_derivative
from mcs_replay.pareto import passes_setpoint
from mcs_replay.signals import parse_signal_spec

from .conftest import SAMPLES
from .conftest import cli_in_process as cli

HELI = SAMPLES / "helicopter_telemetry.csv"
HOPS = SAMPLES / "px4_quad_hops.ulg"
# every kind of generator, and the degenerate settings: q = x (fd, bd), q̈ ≡ 0 (mcs at 0.5),
# no q̇ / no q̈ (sg of order 0 / 1), no linear form (levant, ruckig)
GRIDS = ["mcs:ratio=0.02:0.5:7", "fd:tau=0.002|0.02", "bd", "cf2:wn=10|40", "sg:window=9,order=0|1|2",
         "levant", "ruckig"]


def _heli_variants(tmp_path: Path) -> dict[str, Path]:
    """The real helicopter log and logs made from it: short, twice as long, constant, a settled step."""
    d = pd.read_csv(HELI)
    h = float(d["t"].iloc[1] - d["t"].iloc[0])
    out = {"full": HELI}
    for name, frame in (
            ("short", d[d["t"] < 3.0]),
            ("twice", pd.concat([d, d.assign(t=d["t"] + d["t"].iloc[-1] + h)], ignore_index=True)),
            ("constant", d.assign(setpoint=0.2)),
            ("settled", d.assign(setpoint=np.where((d["t"] >= 0.5) & (d["t"] < 6.0), 0.4, 0.2)))):
        (tmp_path / name).mkdir()
        path = tmp_path / name / "helicopter.csv"  # one file name in several folders: own entities
        frame.to_csv(path, index=False, float_format="%.10g")
        out[name] = path
    return out


def _best(report, axis: str | None = None) -> dict[str, dict]:
    return {b["metric"]: b for b in report.best if axis is None or b["axis"] == axis}


def _zero_by_construction(report) -> set[tuple[str, str]]:
    """(setting, metric) pairs whose value is 0 on every counted log: the candidates for a 'win by
    construction'."""
    values: dict[tuple[str, str], list[float]] = {}
    for r in report.rows:
        if r.get("quiet"):
            continue
        for m in report.metrics:
            if m.lower_is_better is not None:
                values.setdefault((r["setting"], m.name), []).append(float(r[m.name]))
    return {k for k, v in values.items() if all(x == 0.0 for x in v)}


# --------------------------------------------------------------------------------------------------
# The degenerate cases: no setting wins any ranking metric by construction
# --------------------------------------------------------------------------------------------------

def test_no_setting_wins_an_open_loop_metric_by_construction(tmp_path):
    logs = _heli_variants(tmp_path)
    job = SweepJob(logs=[logs["full"], logs["short"], logs["constant"]],
                   setpoints=[parse_signal_spec("setpoint")],
                   measured=[parse_signal_spec("angle")], grids=GRIDS, summary=tmp_path / "s.csv")
    report = run_sweep_job(job)
    zero = _zero_by_construction(report)
    # the degenerate values are real (kept as computed) ...
    assert {("fd[tau=0.002]", "lag_s"), ("fd[tau=0.002]", "rms_error"), ("bd", "lag_s"),
            ("mcs[ratio=0.5]", "rms_qdd"), ("sg[window=9,order=0]", "rms_qd")} <= zero
    # ... and not one of them wins, nor ranks: every zero is not meaningful for its setting
    for metric, b in _best(report).items():
        assert b["setting"] is not None, metric
        assert (b["setting"], metric) not in zero, (metric, b["setting"])
        assert b["mean"] > 0, metric
    agg = {a["setting"]: a for a in report.aggregates}
    for setting, metric in zero:
        assert metric in json.loads(agg[setting]["not_meaningful"]), (setting, metric)
    # fd's and bd's q̇ is scored like every other generator's, against the reference derivative
    for s in ("fd[tau=0.002]", "fd[tau=0.02]", "bd"):
        assert agg[s]["lag_qd_s_mean"] > 0 and agg[s]["rms_error_qd_mean"] > 0
    # the default ranking ranks every generator that has a q̇: all but sg of order 0
    ranked = {r["setting"] for r in report.ranking}
    assert report.ranked_by == DEFAULT_METRIC["open"] == "rms_error_qd"
    assert ranked == {s.label for s in report.settings} - {"sg[window=9,order=0]"}
    assert all(r["mean"] > 0 for r in report.ranking)
    # the default front is lag of q̇ against its noise gain: a trade-off, with points at both ends
    assert report.pareto_metrics == DEFAULT_PARETO["open"] == ("lag_qd_s", "noise_gain_qd")
    front = report.pareto
    assert len(front) >= 3 and all(f["y"] > 0 for f in front)
    assert front[0]["y"] > front[-1]["y"] and front[0]["x"] < front[-1]["x"]
    # levant and ruckig are on the same footing: their noise gains are measured, not NaN
    for s in ("levant", "ruckig"):
        assert all(math.isfinite(agg[s][f"noise_gain_{o}_mean"]) for o in ("q", "qd", "qdd")), s
    # the constant setpoint is reported and left out; the others count
    assert [q["log"] for q in report.quiet] == [str(logs["constant"])]
    assert all(a["n_logs"] == 2 and a["n_quiet"] == 1 for a in report.aggregates)
    s = pd.read_csv(tmp_path / "s.csv")
    assert (s["n_quiet"] == 1).all() and np.isfinite(s["rms_error_qd_mean"]).all()


def test_no_setting_wins_a_closed_loop_metric_by_construction_and_nan_stays_finite(tmp_path, capsys):
    logs = _heli_variants(tmp_path)
    args = ["sweep", *(str(logs[k]) for k in ("full", "short", "twice", "constant", "settled")),
            "-s", "setpoint", "--plant", "helicopter", "-f", "mcs:h=0.05|0.1|0.2", "-f", "fd:tau=0|0.01",
            "--summary", str(tmp_path / "s.csv"), "--table", str(tmp_path / "t.csv"), "-q"]
    code, out, err = cli(capsys, *args)
    assert code == 0, err
    s = pd.read_csv(tmp_path / "s.csv").set_index("setting")
    t = pd.read_csv(tmp_path / "t.csv")
    # one unsettled step makes the real log's settling time NaN: left out and counted, never inf
    full = t[t["log"] == str(logs["full"])]
    assert full["settling_time_s"].isna().all()
    settled = t[t["log"] == str(logs["settled"])].set_index("setting")["settling_time_s"]
    assert np.isfinite(settled).sum() >= 2
    for label, v in settled[np.isfinite(settled)].items():  # the one log where it settles is its mean
        assert s.loc[label, "settling_time_s_mean"] == pytest.approx(v)
    for c in [c for c in s.columns if c.endswith(("_mean", "_median", "_p90", "_worst"))]:
        assert not np.isinf(s[c]).any(), c
    n_nan = t[t["quiet"].isna()].groupby("setting")["settling_time_s"].apply(lambda v: int(v.isna().sum()))
    assert (s["settling_time_s_n_undefined"] == n_nan.reindex(s.index)).all() and (n_nan >= 1).all()
    # the per-second forms weigh a long and a short log alike: the flight twice in a row doubles iae,
    # not iae_per_s
    twice = t[t["log"] == str(logs["twice"])].set_index("setting")
    once = full.set_index("setting")
    assert np.allclose(twice["iae"] / once["iae"], 2.0, rtol=0.05)
    assert np.allclose(twice["iae_per_s"] / once["iae_per_s"], 1.0, rtol=0.05)
    assert np.allclose(twice["istae_per_s"] / once["istae_per_s"], 1.0, rtol=0.1)
    assert (twice["istae"] / once["istae"] > 2.5).all()  # ISTAE ~ T^1.5: the long log would decide
    # the constant setpoint is left out and said so
    assert (s["n_logs"] == 4).all() and (s["n_quiet"] == 1).all()
    assert f"left out of the aggregates: {logs['constant']} angle: the setpoint is constant (0.2" in out
    # the default ranking is per second; the default front too; no winner with a value 0 by construction
    assert "top 10" not in out  # no --metric: the best table and the front
    assert "Pareto front — angle: iae_per_s against effort_tv_per_s" in out
    report = run_sweep_job(SweepJob(logs=[logs["full"], logs["settled"]],
                                    setpoints=[parse_signal_spec("setpoint")], plant="helicopter",
                                    grids=["mcs:h=0.05|0.1|0.2", "fd:tau=0|0.01"]))
    assert report.ranked_by == "istae_per_s" and all(math.isfinite(r["mean"]) for r in report.ranking)
    zero = _zero_by_construction(report)
    for metric, b in _best(report).items():
        if b["setting"] is not None and metric not in ("diverged", "saturation_s", "saturation_per_s"):
            assert (b["setting"], metric) not in zero, metric


def test_one_nan_log_ranks_a_setting_after_those_defined_everywhere():
    from mcs_replay.jobs.sweep import _rank, aggregate_rows
    from mcs_replay.metrics import Metric

    rows = [{"setting": s, "axis": "x", "log": str(i), "m": v}
            for s, vs in {"a": (1.0, np.nan), "b": (2.0, 3.0)}.items() for i, v in enumerate(vs)]
    agg = aggregate_rows(rows, [Metric("m", "-", "", True)])
    assert [r["setting"] for r in _rank(agg, "m")] == ["b", "a"]  # a's mean 1 is over one log only
    assert [r["n_undefined"] for r in _rank(agg, "m")] == [0, 1]


# --------------------------------------------------------------------------------------------------
# The comparable metrics
# --------------------------------------------------------------------------------------------------

def test_the_reference_derivative_is_zero_phase_and_documented():
    h0 = 0.005
    t = np.arange(4000) * h0
    x = np.sin(2 * np.pi * 0.5 * t)
    d = reference_derivative(x, h0)
    inner = slice(200, -200)
    # zero-phase: the derivative of a slow sine is its cosine, not delayed (Gaussian attenuation only)
    want = 2 * np.pi * 0.5 * np.cos(2 * np.pi * 0.5 * t)
    gain = np.exp(-0.5 * (2 * np.pi * 0.5 * 0.02) ** 2)
    np.testing.assert_allclose(d[inner], gain * want[inner], atol=1e-3)
    # symmetric: a step's derivative is a bump centred on the step (non-causal: it starts before it)
    step = (t >= 10.0).astype(float)
    bump = reference_derivative(step, h0)
    k = int(np.argmax(bump))
    assert abs(t[k] - 10.0) <= h0 and bump[k - 4] > 0 and np.isclose(bump[k - 3], bump[k + 2], rtol=0.3)
    # at least one of the setpoint's own samples wide: a 20 Hz staircase is smoothed over a sample
    assert np.max(reference_derivative(step, h0, 0.05)) < np.max(bump)
    text = " ".join(CHOICES)
    for word in ("zero-phase", "non-causal", "only for scoring", "noise gain", "quiet", "q = x"):
        assert word in text, word


def test_measured_noise_gains_match_the_closed_form_of_a_linear_filter():
    h0 = 0.004
    x = np.sin(np.arange(20000) * h0 * 2.0)
    form = FILTERS["cf2"].linear_form(h0, 0.0, {"wn": 20.0})
    want = noise_gains(form)
    got = measured_noise_gains(lambda v: tuple(cf2(v, h0, wn=20.0, q0=0.0)), x)
    np.testing.assert_allclose(got, want, rtol=0.05)
    assert np.array_equal(got, measured_noise_gains(lambda v: tuple(cf2(v, h0, wn=20.0, q0=0.0)), x))


def test_passthrough_is_the_generators_not_the_signals():
    h0 = 0.004
    for name in ("fd", "bd"):
        assert passes_setpoint(FILTERS[name].linear_form(h0, 0.0, {})), name
    for name, p in (("mcs", {"ratio": 0.5}), ("cf2", {}), ("sg", {"window": 9, "order": 0})):
        assert not passes_setpoint(FILTERS[name].linear_form(h0, 0.0, p)), name


def test_quiet_setpoints():
    assert quiet_setpoint(np.zeros(10)).startswith("constant (0 ")
    assert quiet_setpoint(np.array([0.0, 3e-8, -1e-8])).startswith("quiet (range 4e-08")
    assert quiet_setpoint(np.array([0.0, 0.1])) == ""
    assert quiet_setpoint(np.array([np.nan, np.nan])) == "no finite value"


def test_every_open_loop_metric_is_documented_and_each_generator_gets_each():
    report = run_sweep_job(SweepJob(logs=[HOPS],
                                    setpoints=[parse_signal_spec("roll=vehicle_rates_setpoint.roll")],
                                    grids=["mcs", "fd", "levant", "ruckig"], baseline="none"))
    names = [m.name for m in OPEN_LOOP_METRICS]
    assert {"lag_s", "rms_error", "lag_qd_s", "rms_error_qd", "noise_gain_qd", "noise_gain_qdd"} <= set(names)
    for r in report.rows:
        assert all(math.isfinite(r[n]) for n in names), r["setting"]


# --------------------------------------------------------------------------------------------------
# Baseline, duplicates, recordings
# --------------------------------------------------------------------------------------------------

def test_baseline_ratios_default_and_given(tmp_path, capsys):
    logs = _heli_variants(tmp_path)
    common = ["sweep", str(logs["full"]), str(logs["short"]), "-s", "setpoint", "-m", "angle",
              "-f", "mcs:ratio=0.05|0.2", "--summary", str(tmp_path / "s.csv"),
              "--table", str(tmp_path / "t.csv")]
    code, out, err = cli(capsys, *common, "-q")
    assert code == 0, err
    s = pd.read_csv(tmp_path / "s.csv").set_index("setting")
    t = pd.read_csv(tmp_path / "t.csv")
    assert "baseline fd" in s.index  # the paper's conventional filter
    assert "divided by baseline fd's on that log" in out
    assert (s.loc["baseline fd", "rms_error_qd_vs_baseline"]) == 1.0
    # the ratio is the median over the logs of each log's value over the baseline's on that log
    for label in ("mcs[ratio=0.05]", "mcs[ratio=0.2]"):
        mine = t[t["setting"] == label].set_index("log")["noise_gain_qd"]
        base = t[t["setting"] == "baseline fd"].set_index("log")["noise_gain_qd"]
        assert s.loc[label, "noise_gain_qd_vs_baseline"] == pytest.approx(float(np.median(mine / base)))
    # a baseline that is one of the grid's settings is that setting; 'none' is none
    code, out, err = cli(capsys, *common, "--baseline", "mcs:ratio=0.2", "-q")
    assert code == 0, err
    s = pd.read_csv(tmp_path / "s.csv").set_index("setting")
    assert list(s.index) == ["mcs[ratio=0.05]", "mcs[ratio=0.2]"]
    ratios = s.loc["mcs[ratio=0.2]", [c for c in s.columns if c.endswith("_vs_baseline")]]
    assert (ratios.dropna() == 1.0).all()
    code, out, err = cli(capsys, *common, "--baseline", "none", "-q")
    assert code == 0 and not any(c.endswith("_vs_baseline") for c in pd.read_csv(tmp_path / "s.csv").columns)
    code, _, err = cli(capsys, *common, "--baseline", "mcs:ratio=0.1|0.2")
    assert code == 2 and "--baseline" in err and "one setting" in err and len(err.strip().splitlines()) == 1


def test_a_log_given_twice_is_warned_of(tmp_path, capsys):
    import shutil

    copy = tmp_path / "copy.csv"
    shutil.copy(HELI, copy)
    code, out, err = cli(capsys, "sweep", str(HELI), str(copy), "-s", "setpoint", "-f", "mcs", "-q")
    assert code == 0, err
    assert f"{copy}: the same content as {HELI} (a log given twice)" in err
    assert f"given twice: {copy} has the same content as {HELI}" in out
    assert content_hash(copy) == content_hash(HELI) != content_hash(SAMPLES / "joystick_session.mcap")
    assert content_hash(tmp_path / "missing.csv") is None


def test_log_names_are_unique_per_path():
    names = _log_names([Path("a/flight.ulg"), Path("b/flight.ulg"), Path("c/other.ulg"),
                        Path("a/flight.ulg")])
    assert names == ["a/flight.ulg", "b/flight.ulg", "other.ulg", "a/flight.ulg#2"]


def test_recording_shows_each_log_and_the_spread(tmp_path):
    logs = _heli_variants(tmp_path)
    rrd = tmp_path / "s.rrd"
    report = run_sweep_job(SweepJob(logs=[logs["short"], logs["settled"], logs["constant"]],
                                    setpoints=[parse_signal_spec("setpoint")], grids=["mcs:ratio=0.05:0.3:3"],
                                    rrd=rrd, overlays=1, overlay_logs=2))
    assert rrd in report.written
    rerun = str(Path(sys.executable).with_name("rerun"))
    printed = subprocess.run([rerun, "rrd", "print", str(rrd)], capture_output=True, text=True).stdout
    # two logs named helicopter.csv in two folders: two entities, not one; the third is not shown
    assert "/responses/short\\/helicopter.csv/" in printed
    assert "/responses/settled\\/helicopter.csv/" in printed
    assert "constant\\/helicopter.csv" not in printed
    # the spread over the logs beside the mean, against the swept parameter
    for stat in ("median", "p90", "worst"):
        assert f"/lag_qd_s/all/setpoint/{stat}" in printed, stat
    assert "/pareto/setpoint/front " in printed


def test_show_logs_and_show_settings_reach_the_job(tmp_path, capsys, monkeypatch):
    import mcs_replay.jobs.sweep as sweep_mod

    seen = {}
    real = sweep_mod.run_sweep_job

    def spy(job, progress=None):
        seen["job"] = job
        return real(job, progress)

    monkeypatch.setattr(sweep_mod, "run_sweep_job", spy)
    code, _, err = cli(capsys, "sweep", str(HELI), "-s", "setpoint", "-f", "mcs", "--show-logs", "7",
                       "--show-settings", "5", "--baseline", "none", "-q")
    assert code == 0, err
    assert (seen["job"].overlay_logs, seen["job"].overlays, seen["job"].baseline) == (7, 5, "none")
