"""``tune``: progress reports the iteration just finished; ``--restarts K`` checks convergence over seeds
(issue 14), on the helicopter sample (samples/helicopter_telemetry.csv, the paper's rig)."""

from __future__ import annotations

import json
import re

import pytest

import mcs_replay.cli.tune_cmds  # noqa: F401 - registers tune
from mcs_replay.jobs.tune import TuneJob, _convergence, run_tune_job
from mcs_replay.signals import parse_signal_spec
from mcs_replay.ticks import Window

from .conftest import SAMPLES
from .conftest import cli_in_process as cli

HELI = SAMPLES / "helicopter_telemetry.csv"


class _Record:
    def __init__(self) -> None:
        self.lines: list[str] = []

    def stage(self, msg: str) -> None:
        self.lines.append(msg)

    def info(self, msg: str) -> None:
        self.lines.append(msg)


def _job(**kw) -> TuneJob:
    return TuneJob(logs=[HELI], setpoints=[parse_signal_spec("setpoint")], plant="helicopter", run="mcs",
                   params=["kp", "kd"], budget=12, particles=6, window=Window(end_s=3.0), **kw)


def test_progress_reports_the_iteration_it_has_just_finished():
    rec = _Record()
    report = run_tune_job(_job(), progress=rec)
    done = [ln for ln in rec.lines if " done: " in ln]
    assert len(done) == report.iterations == 2
    for line, h in zip(done, report.history, strict=True):
        m = re.fullmatch(r"iteration (\d+)/2 done: best (\S+) \(this iteration (\S+)\)", line)
        assert m, line
        # the numbers are those of the iteration named, after it ran (before: the best before it ran)
        assert int(m.group(1)) == h["iteration"]
        assert float(m.group(2)) == pytest.approx(h["best"], rel=1e-5)
        assert float(m.group(3)) == pytest.approx(h["iteration_best"], rel=1e-5)
    assert float(done[-1].split("best ")[1].split()[0]) == pytest.approx(report.best_value, rel=1e-5)


def test_restarts_run_each_seed_keep_the_best_and_say_whether_they_agree(tmp_path, capsys):
    one = [run_tune_job(_job(seed=s)) for s in (5, 6)]
    both = run_tune_job(_job(seed=5, restarts=2))
    assert [r["seed"] for r in both.restarts] == [5, 6]
    # each restart is the search of its own seed, as a run of one seed would find it
    for r, alone in zip(both.restarts, one, strict=True):
        assert r["best_value"] == alone.best_value and r["spec"] == alone.best_spec
    assert both.best_value == min(a.best_value for a in one)
    assert both.evaluations == 1 + 2 * 12
    assert both.convergence.startswith(("converged: 2 restarts (seeds 5..6)", "not converged: 2 restarts"))
    assert run_tune_job(_job()).convergence == "" and run_tune_job(_job()).restarts[0]["seed"] == 0
    js = tmp_path / "t.json"
    code, out, err = cli(capsys, "tune", str(HELI), "-s", "setpoint", "--plant", "helicopter", "--run", "mcs",
                         "--params", "kp,kd", "--budget", "12", "--particles", "6", "--end", "3",
                         "--seed", "5", "--restarts", "2", "--json", str(js))
    assert code == 0, err
    assert "seed 5: iteration 2/2 done" in err and "seed 6: iteration 1/2 done" in err
    assert both.convergence in out and "  seed 6: istae " in out
    data = json.loads(js.read_text())
    assert [r["seed"] for r in data["restarts"]] == [5, 6] and data["convergence"] == both.convergence


def test_convergence_rule():
    bounds = {"kp": (0.0, 100.0)}
    agree = [{"seed": 0, "best_value": 1.0, "best": {"kp": 50.0}}, {"seed": 1, "best_value": 1.005,
                                                                    "best": {"kp": 52.0}}]
    assert _convergence(agree, bounds).startswith("converged: 2 restarts (seeds 0..1) agree")
    far = [agree[0], {"seed": 1, "best_value": 1.001, "best": {"kp": 80.0}}]
    text = _convergence(far, bounds)
    assert text.startswith("not converged") and "kp 50..80 (30% of its span)" in text
    worse = [agree[0], {"seed": 1, "best_value": 1.2, "best": {"kp": 50.0}}]
    assert "best values 1..1.2 (20.0% apart)" in _convergence(worse, bounds)
