"""Session files (--config SESSION.toml) and `mcs-replay init`."""

from __future__ import annotations

import csv
import json
import re
import shutil
import tomllib
from pathlib import Path

import pytest

from mcs_replay.cli.session import load_session, spec_with_gains
from mcs_replay.exceptions import InputError, SpecError

from .conftest import SAMPLES, run_cli
from .logs import write_text as _write

JOY = SAMPLES / "joystick_session.mcap"
HELI = SAMPLES / "helicopter_telemetry.csv"


def _csv_header(path: Path) -> list[str]:
    with path.open() as f:
        return next(csv.reader(f))


# --- the loader ------------------------------------------------------------------------------------------


def test_tables_become_the_flags_specs(tmp_path):
    s = load_session(_write(tmp_path / "s.toml", """
setpoint = [{name = "roll", selector = "/joy.axes[0]", scale = 0.5}, "pitch=/joy.axes[1]*0.5"]
measured = "roll=/attitude.roll"
filter = ["mcs:ratio=0.06", {name = "fd", tau = 0.02, tau2 = 0.99, label = "conventional"}]
time_column = "t"
rate = 100
noise = {sensor = 0.001}
bounds = {kp = [1, 100], kd = "0:50"}
params = ["kp", "kd"]
out = "out/joy.mcap"
plant-params = "/abs/heli.toml"
[gains]
kp = 45
[gains.mcs]
kd = 20.5
"""))
    assert s.setpoint == ("roll=/joy.axes[0]*0.5", "pitch=/joy.axes[1]*0.5")
    assert s.measured == ("roll=/attitude.roll",)
    assert s.filter == ("mcs:ratio=0.06", "fd:tau=0.02,tau2=0.99,label=conventional")
    assert s.time_column == "t" and s.rate == 100.0 and isinstance(s.rate, float)
    assert s.noise == "sensor=0.001" and s.bounds == "kp=1:100,kd=0:50" and s.params == "kp,kd"
    assert s.out == tmp_path / "out" / "joy.mcap"  # relative to the file's folder
    assert s.plant_params == Path("/abs/heli.toml")
    assert s.gains == {"kp": 45.0} and s.filter_gains == {"mcs": {"kd": 20.5}}
    assert s.gains_for("mcs") == {"kp": 45.0, "kd": 20.5} and s.gains_for("fd") == {"kp": 45.0}
    opts = s.options()
    assert opts["setpoint"] == list(s.setpoint) and opts["gains"] == "kp=45" and "filter_gains" not in opts


def test_spec_with_gains_fills_in_only_what_the_spec_lacks():
    assert spec_with_gains("mcs", {"kp": 45.0}) == "mcs:kp=45"
    assert spec_with_gains("mcs:ratio=0.1,kp=40", {"kp": 45.0, "kd": 2.5}) == "mcs:ratio=0.1,kp=40,kd=2.5"
    assert spec_with_gains("mcs:ratio=0.01:0.5:5,kp=40|45", {"kp": 1.0}) == "mcs:ratio=0.01:0.5:5,kp=40|45"
    assert spec_with_gains("fd:", {}) == "fd:"


@pytest.mark.parametrize(("text", "where", "what"), [
    ('rate = "fast"', "key 'rate'", "expected a number"),
    ("rates = 5", "key 'rates'", "did you mean 'rate'"),
    ('log = "x.mcap"', "key 'log'", "command line"),
    ('setpoint = [{selector = "a", scal = 2}]', "key 'setpoint[0].scal'", "unknown key"),
    ('setpoint = [{name = "a b", selector = "a"}]', "key 'setpoint[0].name'", "not a name"),
    ("setpoint = [1]", "key 'setpoint[0]'", "a table"),
    ("seed = 1.5", "key 'seed'", "expected an integer"),
    ("quiet = 1", "key 'quiet'", "true or false"),
    ('time-unit = "min"', "key 'time-unit'", "unknown unit"),
    ('[gains.mcs]\nkp = "a"', "key 'gains.mcs.kp'", "expected a number"),
    ('filter = [{name = "mcs", ratio = "0.1,kp=4"}]', "key 'filter[0].ratio'", "','"),
    ("filter = []", "key 'filter'", "at least one"),
    ("rate = nan", "key 'rate'", "finite"),
    ("rate = 5\ntime_column = 't'\ntime-column = 't'", "key 'time-column'", "twice"),
])
def test_bad_keys_and_values(tmp_path, text, where, what):
    path = _write(tmp_path / "bad.toml", text + "\n")
    with pytest.raises(SpecError) as e:
        load_session(path)
    assert e.value.source == str(path) and e.value.where == where and what in e.value.message


def test_bad_files(tmp_path):
    with pytest.raises(InputError, match="no such session file"):
        load_session(tmp_path / "none.toml")
    with pytest.raises(InputError) as e:
        load_session(_write(tmp_path / "bad.toml", 'rate = 5\nplant = "heli\n'))
    assert e.value.where == "line 2" and "not TOML" in e.value.message
    with pytest.raises(InputError) as e:
        load_session(_write(tmp_path / "open.toml", "rate = 5\nfilter = [\n"))
    assert e.value.where == "line 2"
    (tmp_path / "latin.toml").write_bytes(b'plant = "h\xe9li"\n')
    with pytest.raises(InputError, match="UTF-8"):
        load_session(tmp_path / "latin.toml")


def test_nothing_is_evaluated(tmp_path):
    s = load_session(_write(tmp_path / "s.toml", 'setpoint = ["__import__(\'os\').system(\'false\')"]\n'))
    assert s.setpoint == ("__import__('os').system('false')",)  # a string, left to the selector parser


# --- the CLI ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("text", "expect"), [
    ("rate = 'x'\n", "s.toml: key 'rate': expected a number"),
    ("rate = \n", "s.toml: line 1: not TOML"),
    ("sepoint = ['a']\n", "s.toml: key 'sepoint': unknown key (did you mean 'setpoint'?)"),
])
def test_cli_errors_are_one_line_exit_2(tmp_path, text, expect):
    _write(tmp_path / "s.toml", text)
    proc = run_cli("filter", str(JOY), "--config", "s.toml", "-o", "x.csv", cwd=tmp_path)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("mcs-replay: error: ") and expect in lines[0]
    assert not (tmp_path / "x.csv").exists()


def test_cli_missing_session_file(tmp_path):
    proc = run_cli("replay", str(HELI), "--config", "nope.toml", cwd=tmp_path)
    assert proc.returncode == 2
    assert proc.stderr.strip() == "mcs-replay: error: nope.toml: no such session file"


def test_flags_override_the_file_and_lists_are_replaced_whole(tmp_path):
    sub = tmp_path / "sessions"
    sub.mkdir()
    _write(sub / "s.toml", """
setpoint = [{name = "roll", selector = "/joy.axes[0]", scale = 0.5},
            {name = "pitch", selector = "/joy.axes[1]"}]
measured = ["roll=/attitude.roll"]
filter = ["mcs:ratio=0.06", "fd:label=conventional"]
rate = 50
end = 10.0
out = "joy.csv"
quiet = true
""")
    proc = run_cli("filter", str(JOY), "--config", "sessions/s.toml", cwd=tmp_path, check=True)
    assert proc.stderr == ""  # quiet = true
    out = sub / "joy.csv"  # relative to the session file's folder
    header = _csv_header(out)
    assert any(c.startswith("roll") for c in header) and any(c.startswith("pitch") for c in header)
    assert "conventional" in proc.stdout
    ticks_50 = int(re.search(r"(\d+) ticks at 50 Hz", proc.stdout).group(1))
    assert 499 <= ticks_50 <= 501  # end = 10 s
    # -s and -f on the command line replace the file's lists; --rate and -o override; the rest stays
    # (the file's measured roll=... names no setpoint of the new -s: an error since issue 13, so -m too)
    proc = run_cli("filter", str(JOY), "--config", "sessions/s.toml", "-s", "yaw=/joy.axes[2]", "-f", "bd",
                   "--rate", "25", "-o", "mine.csv", cwd=tmp_path)
    assert proc.returncode == 2 and "'roll' matches no setpoint" in proc.stderr
    proc = run_cli("filter", str(JOY), "--config", "sessions/s.toml", "-s", "yaw=/joy.axes[2]", "-f", "bd",
                   "-m", "yaw=/attitude.yaw",
                   "--rate", "25", "-o", "mine.csv", cwd=tmp_path, check=True)
    header = _csv_header(tmp_path / "mine.csv")
    assert any(c.startswith("yaw") for c in header)
    assert not any(c.startswith(("roll", "pitch")) for c in header)
    assert "conventional" not in proc.stdout and "mcs" not in proc.stdout
    ticks_25 = int(re.search(r"(\d+) ticks at 25 Hz", proc.stdout).group(1))
    assert abs(2 * ticks_25 - ticks_50) <= 2  # end = 10 s from the file still holds


def test_single_valued_option_refuses_a_list(tmp_path):
    # (fit's -m takes one per axis since the rate twin; replay's --plant is one)
    _write(tmp_path / "s.toml", "setpoint = ['setpoint']\nplant = ['helicopter', 'quadrotor']\n")
    proc = run_cli("replay", str(HELI), "--config", "s.toml", cwd=tmp_path)
    assert proc.returncode == 2 and "key 'plant'" in proc.stderr, proc.stderr


def test_session_with_plant_and_runs_drives_replay(tmp_path):
    _write(tmp_path / "heli.toml", """
setpoint = ["setpoint"]
measured = ["angle"]
plant = "helicopter"
run = ["mcs:ratio=0.1", {name = "fd", label = "conv", kp = 30}]
end = 3.0
table = "metrics.csv"
quiet = true
[gains]
kp = 40
[gains.mcs]
kd = 18
""")
    proc = run_cli("replay", str(HELI), "--config", "heli.toml", cwd=tmp_path, check=True)
    assert "conv" in proc.stdout
    with (tmp_path / "metrics.csv").open() as f:
        rows = {r["run"]: r for r in csv.DictReader(f)}
    assert set(rows) >= {"mcs", "conv"}
    assert json.loads(rows["mcs"]["gains"])["kp"] == 40.0 and json.loads(rows["mcs"]["gains"])["kd"] == 18.0
    assert json.loads(rows["conv"]["gains"])["kp"] == 30.0  # the run's own gain wins over [gains]
    assert json.loads(rows["conv"]["gains"])["kd"] != 18.0  # [gains.mcs] is for mcs runs only


def test_session_gains_in_sweep_plant_show_in_the_table(tmp_path):
    _write(tmp_path / "sw.toml", """
setpoint = ["setpoint"]
measured = ["angle"]
plant = "helicopter"
filter = ["mcs:ratio=0.05|0.1", "fd"]
end = 2.0
quiet = true
[gains]
kp = 40
[gains.mcs]
kd = 18
""")
    proc = run_cli("sweep", str(HELI), "--config", "sw.toml", "--metric", "istae", "--table", "rows.csv",
                   cwd=tmp_path, check=True)
    assert "kp=40, kd=18 + paper's" in proc.stdout and "kp=40 + paper's" in proc.stdout
    with (tmp_path / "rows.csv").open() as f:
        rows = list(csv.DictReader(f))
    by_filter = {r["filter"]: json.loads(r["gains"]) for r in rows}
    assert by_filter["mcs"]["kp"] == 40.0 and by_filter["mcs"]["kd"] == 18.0
    assert by_filter["fd"]["kp"] == 40.0 and by_filter["fd"]["kd"] != 18.0
    # --gains on the command line replaces [gains] as a whole
    # (the first 2 s of this log hold the setpoint constant: left out of the aggregates, so the gains show
    # in the ranking, not in a best pick)
    proc = run_cli("sweep", str(HELI), "--config", "sw.toml", "--gains", "kp=42", "--metric", "istae",
                   cwd=tmp_path, check=True)
    assert "kp=42 + paper's" in proc.stdout and "kd=18" not in proc.stdout


def test_session_gains_left_out_of_open_loop_sweep(tmp_path):
    _write(tmp_path / "s.toml", "setpoint = ['setpoint']\nfilter = ['mcs:ratio=0.05|0.1']\nquiet = true\n"
                                "[gains]\nkp = 40\n")
    proc = run_cli("sweep", str(HELI), "--config", "s.toml", cwd=tmp_path, check=True)
    assert "open loop" in proc.stdout


# --- init ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("log", "out"), [(JOY, "joy-out.mcap"), (HELI, "heli-out.csv")])
def test_init_round_trip(tmp_path, log, out):
    shutil.copy(log, tmp_path / log.name)
    run_cli("init", log.name, "-o", "session.toml", cwd=tmp_path, check=True)
    text = (tmp_path / "session.toml").read_text()
    assert text.startswith("# mcs-replay session file") and "# plant = " in text
    data = tomllib.loads(text)
    info = json.loads(run_cli("info", log.name, "--json", cwd=tmp_path, check=True).stdout)
    assert [s["selector"] for s in data["setpoint"]] == [p["setpoint"] for p in info["pairs"]]
    assert data["filter"] == ["mcs", "fd:tau=0.02,tau2=0.99,label=conventional"]
    assert data["rate"] > 0
    proc = run_cli("filter", log.name, "--config", "session.toml", "-o", out, cwd=tmp_path, check=True)
    header = ",".join(_csv_header(tmp_path / out)) if out.endswith(".csv") else ""
    for p in info["pairs"]:
        assert p["name"] in proc.stdout
        if header:
            assert p["name"] in header
    assert "conventional" in proc.stdout and (tmp_path / out).stat().st_size > 0


def test_init_refuses_to_overwrite_unless_forced(tmp_path):
    _write(tmp_path / "session.toml", "# mine\n")
    proc = run_cli("init", str(HELI), "-o", "session.toml", cwd=tmp_path)
    assert proc.returncode == 2 and "exists (give --force" in proc.stderr
    assert (tmp_path / "session.toml").read_text() == "# mine\n"
    run_cli("init", str(HELI), "-o", "session.toml", "--force", cwd=tmp_path, check=True)
    assert tomllib.loads((tmp_path / "session.toml").read_text())["measured"] == [
        {"name": "angle", "selector": "angle"}]
    assert [p.name for p in tmp_path.iterdir()] == ["session.toml"]  # no temporary file left


def test_init_refuses_a_non_toml_name(tmp_path):
    proc = run_cli("init", str(HELI), "-o", "session.txt", cwd=tmp_path)
    assert proc.returncode == 2 and ".toml" in proc.stderr


def test_readme_session_example_loads_and_runs(tmp_path):
    from .conftest import REPO

    blocks = re.findall(r"```toml\n(.*?)```", (REPO / "README.md").read_text(), flags=re.S)
    assert blocks, "the README shows a session file"
    path = _write(tmp_path / "readme.toml", blocks[0])
    s = load_session(path)
    assert s.setpoint and s.filter and s.out == tmp_path / "joy.mcap"
    run_cli("filter", str(JOY), "--config", "readme.toml", "--end", "5", "-q", cwd=tmp_path, check=True)
    assert (tmp_path / "joy.mcap").stat().st_size > 0


def test_every_option_of_a_session_command_is_a_key():
    """A new option of filter/replay/sweep/tune/fit needs a line in mcs_replay.cli.session.KEYS."""
    import typer.main

    from mcs_replay.cli import app
    from mcs_replay.cli.session import KEYS

    group = typer.main.get_command(app)
    for name in ("filter", "replay", "sweep", "tune", "fit"):
        command = group.commands[name]
        longs = {o[2:] for p in command.params for o in p.opts if o.startswith("--")}
        assert "config" in longs, name
        missing = longs - set(KEYS) - {"config", "help"}
        assert not missing, f"{name}: options with no session key: {sorted(missing)}"


def test_init_without_pairs_writes_a_file_to_fill_in(tmp_path):
    _write(tmp_path / "plain.csv", "t,a,b\n0,1,2\n0.01,1,2\n0.02,1,3\n")
    proc = run_cli("init", "plain.csv", "-o", "s.toml", cwd=tmp_path, check=True)
    assert "none found" in proc.stderr
    s = load_session(tmp_path / "s.toml")
    assert s.setpoint is None and s.time_column == "t" and s.rate == 100.0
    assert "# setpoint = " in (tmp_path / "s.toml").read_text()


def test_outputs_record_the_equivalent_command_line(tmp_path):
    from mcap.reader import make_reader

    _write(tmp_path / "s.toml", "setpoint = [{name = 'roll', selector = '/joy.axes[0]', scale = 0.5}]\n"
                                "filter = ['mcs:ratio=0.06']\nend = 5.0\nquiet = true\n")
    first = run_cli("filter", str(JOY), "--config", "s.toml", "-o", "a.mcap", cwd=tmp_path, check=True)
    with (tmp_path / "a.mcap").open("rb") as f:
        meta = [m.metadata for m in make_reader(f).iter_metadata() if "command_line" in m.metadata]
    argv = json.loads(meta[0]["command_line"])
    assert "--config" not in argv and "roll=/joy.axes[0]*0.5" in argv and "--end" in argv
    argv[argv.index("--out") + 1] = "b.mcap"
    again = run_cli(*argv[1:], cwd=tmp_path, check=True)
    assert again.stdout == first.stdout


def test_session_gains_set_tunes_start(tmp_path):
    _write(tmp_path / "t.toml", "setpoint = ['setpoint']\nplant = 'helicopter'\nparams = ['kp']\nend = 2.0\n"
                                "budget = 4\nparticles = 2\nquiet = true\n[gains.mcs]\nkd = 18\n")
    proc = run_cli("tune", str(HELI), "--config", "t.toml", cwd=tmp_path, check=True)
    assert "(the start, mcs:kd=18)" in proc.stdout
    proc = run_cli("tune", str(HELI), "--config", "t.toml", "--run", "fd", cwd=tmp_path, check=True)
    assert "(the start, fd)" in proc.stdout  # [gains.mcs] is not for fd
