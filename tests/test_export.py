"""``export``: the generator as firmware code computes what the Python kernel computed, on the sample logs.

- C: the header written by ``mcs-replay export`` compiled with ``gcc -std=c99 -Wall -Wextra -Werror -O2``
  and driven by the vectors of every sample log (:data:`SAMPLE_SETPOINTS`: the helicopter setpoint, the
  roll-rate setpoints of two real PX4 flights, a joystick axis): ``double`` equal to the kernel to 1e-12
  of each output's peak; ``--float single`` within the bound its header states, and bit for bit what
  :func:`~mcs_replay.export.programs.evaluate` computes in single precision (so the bound is honest).
- MicroPython: the module equal to the kernel under CPython and in real MicroPython (Node.js with
  ``@micropython/micropython-webassembly-pyscript``), and compiled by ``mpy-cross`` (plain, and the
  ``--native`` variant for a Cortex-M4F).
- ``--from`` a sweep table, a tune result and a session; refusals one line, exit 2.

Needs gcc, mpy-cross (``pip install 'mcs-replay[test]'``), Node.js and ``npm ci --prefix tests/ts``; each
missing one skips its tests, except under ``MCS_REPLAY_CI=1``, where it is a failure.
"""

from __future__ import annotations

import csv
import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mcs_replay.export import class_name, export_code, op_counts, program_for
from mcs_replay.export.programs import evaluate, kernel_output
from mcs_replay.export.vectors import (
    SAMPLE_SETPOINTS,
    log_vectors,
    peak_relative_error,
    read_vectors,
    write_vectors,
)
from mcs_replay.filters import mcs_reference
from mcs_replay.signals import parse_signal_spec
from mcs_replay.spec import parse_filter_spec

from .conftest import SAMPLES, assert_one_line_error, run_cli

IN_CI = os.environ.get("MCS_REPLAY_CI") == "1"
GCC = shutil.which("gcc")
NODE = shutil.which("node")
TS = Path(__file__).resolve().parent / "ts"
HAVE_MP_WASM = (
    NODE is not None and (TS / "node_modules" / "@micropython" / "micropython-webassembly-pyscript").is_dir()
)
HAVE_MPY_CROSS = importlib.util.find_spec("mpy_cross") is not None

RATE = 250.0
SPECS = ["mcs:ratio=0.06", "mcs", "fd", "fd:tau=0.005,tau2=0.05", "cf2", "cf2:wn=15,zeta=0.7,hold=1", "bd",
         "sg", "sg:window=7,order=1"]
TOL = 1e-12
C_SPECS = ("mcs:ratio=0.06", "fd", "cf2", "bd", "sg")


def need(ok: bool, what: str) -> None:
    if ok:
        return
    if IN_CI:
        pytest.fail(f"MCS_REPLAY_CI=1 but {what}")
    pytest.skip(what)


@pytest.fixture(scope="module")
def sample_x() -> dict[str, np.ndarray]:
    """Each sample log's setpoint on the grid at RATE (the same for every spec)."""
    prog = program_for(parse_filter_spec("bd"), RATE)
    return {
        f"{f} {s}": log_vectors(prog, {}, SAMPLES / f, parse_signal_spec(s)).x for f, s in SAMPLE_SETPOINTS
    }


# ------------------------------------------------------------------------------------------------
# the program itself (no compiler): known answers


def test_the_mcs_program_is_algorithm_1():
    x = np.concatenate([np.zeros(5), np.ones(200), 0.3 * np.ones(50)])
    prog = program_for(parse_filter_spec("mcs:ratio=0.2"), 100.0)
    got = evaluate(prog, x)
    want = mcs_reference(x, 0.01, ratio=0.2)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_allclose(g, w, rtol=0, atol=1e-12 * np.max(np.abs(w)))
    assert got.q[0] == 0.0 and got.qd[0] == 0.0 and got.qdd[0] == 0.0


def test_operation_counts():
    counts = {
        s: op_counts(program_for(parse_filter_spec(s), RATE))
        for s in ("mcs", "bd", "fd", "cf2", "cf2:hold=1")
    }
    assert counts["mcs"] == {"mul": 6, "add": 5, "div": 0}
    assert counts["bd"] == {"mul": 3, "add": 3, "div": 0}
    assert counts["fd"] == {"mul": 6, "add": 5, "div": 0}
    assert counts["cf2"] == {"mul": 6, "add": 6, "div": 0}
    assert counts["cf2:hold=1"] == {"mul": 9, "add": 11, "div": 0}
    assert op_counts(program_for(parse_filter_spec("sg"), RATE)) == {"mul": 75, "add": 72, "div": 0}
    sg5 = program_for(parse_filter_spec("sg:window=5,order=1"), RATE)
    assert op_counts(sg5) == {"mul": 10, "add": 8, "div": 0}


def test_the_sg_program_is_exact_on_a_parabola():
    h0 = 0.01
    t = np.arange(300) * h0
    x = 0.5 - 2.0 * t + 3.0 * t**2
    got = evaluate(program_for(parse_filter_spec("sg:window=25,order=2"), 1.0 / h0), x)
    full = slice(24, None)  # the window holds real samples only
    np.testing.assert_allclose(got.q[full], x[full], atol=1e-9)
    np.testing.assert_allclose(got.qd[full], -2.0 + 6.0 * t[full], atol=1e-7)
    np.testing.assert_allclose(got.qdd[full], 6.0, atol=1e-5)


@pytest.mark.parametrize("spec", SPECS)
def test_program_equals_the_kernel_on_the_samples(spec, sample_x):
    fs = parse_filter_spec(spec)
    prog = program_for(fs, RATE)
    for name, x in sample_x.items():
        err = peak_relative_error(evaluate(prog, x), kernel_output(prog, fs.params, x))
        assert max(err.values()) <= TOL, (name, err)


def test_class_names():
    assert class_name("mcs") == "Mcs"
    assert class_name("roll_ref") == "RollRef"


def test_the_header_names_the_setting_and_the_equations():
    text = export_code(parse_filter_spec("mcs:ratio=0.06"), RATE, "c", bench=False).text
    for line in (
        "Rate: 250.0 Hz, h0 = 0.004 s",
        "ratio = 0.06",
        "h = 0.06666666666666667",
        "eqs. (10)-(13)",
        "eq. (15)/(16)",
        "eq. (17)/(18)",
        "eq. (20)/(21)",
        "6 multiplies, 5 adds, 0 divisions",
        "typedef struct {",
        "} mcs_state;",
        "static inline void mcs_init(mcs_state *s, double q0)",
        "static inline void mcs_step(mcs_state *s, double x, double *q, double *qd, double *qdd)",
    ):
        assert line in text, line
    assert "malloc" not in text and "#include" not in text


# ------------------------------------------------------------------------------------------------
# C, compiled

DRIVER = r"""
#include <stdio.h>
#include "gen.h"
int main(int argc, char **argv)
{
    FILE *f = fopen(argv[1], "r");
    char line[512];
    long k;
    double t, x, a, b, c;
    REAL q, qd, qdd;
    PREFIX_state s;
    if (argc != 2 || f == NULL || !fgets(line, sizeof line, f)) return 1;
    /* tick 0: init with the first setpoint (q = q0, q' = q'' = 0) */
    if (!fgets(line, sizeof line, f) || sscanf(line, "%ld,%lf,%lf,%lf,%lf,%lf", &k, &t, &x, &a, &b, &c) != 6)
        return 2;
    PREFIX_init(&s, (REAL)x);
    printf("%.17g %.17g %.17g\n", (double)(REAL)x, 0.0, 0.0);
    while (fgets(line, sizeof line, f)) {
        if (sscanf(line, "%ld,%lf,%lf,%lf,%lf,%lf", &k, &t, &x, &a, &b, &c) != 6) return 2;
        PREFIX_step(&s, (REAL)x, &q, &qd, &qdd);
        printf("%.17g %.17g %.17g\n", (double)q, (double)qd, (double)qdd);
    }
    fclose(f);
    return 0;
}
"""


def compile_header(tmp: Path, header: Path, prefix: str, single: bool) -> Path:
    (tmp / "gen.h").write_text(header.read_text())
    real = "float" if single else "double"
    (tmp / "driver.c").write_text(DRIVER.replace("PREFIX", prefix).replace("REAL", real))
    exe = tmp / "driver"
    proc = subprocess.run(
        [GCC, "-std=c99", "-Wall", "-Wextra", "-Werror", "-O2", "-o", str(exe), str(tmp / "driver.c")],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    return exe


def run_driver(exe: Path, vectors: Path) -> np.ndarray:
    out = subprocess.run([str(exe), str(vectors)], capture_output=True, text=True, check=True).stdout
    return np.loadtxt(out.splitlines(), ndmin=2).T


def write_sample_vectors(tmp: Path, spec: str) -> list[Path]:
    """Every sample log's vectors: the PX4 hops' written by the CLI (``export --vectors``), the others by
    the same functions called here (the CLI's path is the one under test; reading is not)."""
    fs = parse_filter_spec(spec)
    prog = program_for(fs, RATE)
    paths = []
    for i, (f, sel) in enumerate(SAMPLE_SETPOINTS):
        p = tmp / f"v{i}.csv"
        if f == "px4_quad_hops.ulg":
            run_cli("export", spec, "--rate", f"{RATE:g}", "--no-bench", "-o", str(tmp / f"junk{i}.h"),
                    "--vectors", str(p), "--log", str(SAMPLES / f), "-s", sel, check=True)
        else:
            write_vectors(p, log_vectors(prog, fs.params, SAMPLES / f, parse_signal_spec(sel)))
        paths.append(p)
    return paths


@pytest.fixture(scope="module")
def vectors_by_spec(tmp_path_factory) -> dict[str, list[Path]]:
    return {spec: write_sample_vectors(tmp_path_factory.mktemp("vec"), spec)
            for spec in C_SPECS}


def test_vectors_are_the_kernel(vectors_by_spec, sample_x):
    fs = parse_filter_spec("mcs:ratio=0.06")
    prog = program_for(fs, RATE)
    paths = vectors_by_spec["mcs:ratio=0.06"]
    for p, x in zip(paths, sample_x.values(), strict=True):
        v = read_vectors(p)
        np.testing.assert_array_equal(v.x, x)
        want = kernel_output(prog, fs.params, x)
        for g, w in zip(v.out, want, strict=True):
            np.testing.assert_array_equal(g, w)  # written with 17 digits: read back exactly
    with open(paths[1], newline="") as f:
        assert next(csv.reader(f)) == ["tick", "t_s", "x", "q", "qd", "qdd"]


@pytest.mark.parametrize("spec", C_SPECS)
def test_c_double_equals_the_kernel_on_every_sample_log(spec, vectors_by_spec, tmp_path):
    need(GCC is not None, "gcc not found: the exported C cannot be compiled")
    header = tmp_path / "gen_out.h"
    run_cli("export", spec, "--rate", f"{RATE:g}", "--lang", "c", "-o", str(header), check=True)
    assert re.search(r"Measured: [0-9.e+-]+ ns per step \(\S+ -std=c99 -O2", header.read_text())
    name = parse_filter_spec(spec).name
    exe = compile_header(tmp_path, header, name, single=False)
    for vec in vectors_by_spec[spec]:
        v = read_vectors(vec)
        got = run_driver(exe, vec)
        err = peak_relative_error(got, v.out)
        assert max(err.values()) <= TOL, (vec.name, err)
        if spec in ("mcs:ratio=0.06", "cf2"):  # the kernel's own operations: the same bits
            for g, w in zip(got, v.out, strict=True):
                np.testing.assert_array_equal(g, w)


def stated_bound(text: str) -> dict[str, float]:
    m = re.search(r"q ([0-9.e+-]+), q' ([0-9.e+-]+), q'' ([0-9.e+-]+)", text)
    assert m, "the header states no bound"
    return {"q": float(m.group(1)), "qd": float(m.group(2)), "qdd": float(m.group(3))}


@pytest.mark.parametrize("spec", C_SPECS)
def test_c_single_within_its_stated_bound(spec, vectors_by_spec, tmp_path):
    need(GCC is not None, "gcc not found: the exported C cannot be compiled")
    header = tmp_path / "gen_single.h"
    run_cli("export", spec, "--rate", f"{RATE:g}", "--float", "single", "--no-bench", "-o", str(header),
            check=True)
    text = header.read_text()
    assert "double" not in text.split("#ifndef")[1], "--float single: float throughout"
    bound = stated_bound(text)
    assert all(0 < b < 1e-4 for b in bound.values()), bound
    fs = parse_filter_spec(spec)
    prog = program_for(fs, RATE)
    exe = compile_header(tmp_path, header, fs.name, single=True)
    for vec in vectors_by_spec[spec]:
        v = read_vectors(vec)
        got = run_driver(exe, vec)
        err = peak_relative_error(got, v.out)
        assert all(err[k] <= bound[k] for k in bound), (vec.name, err, bound)
        emulated = evaluate(prog, v.x, single=True)
        for g, e in zip(got, emulated, strict=True):
            np.testing.assert_array_equal(g, e)  # the bound was measured on exactly this arithmetic


def test_c_prefix_and_two_headers_in_one_unit(tmp_path):
    need(GCC is not None, "gcc not found: the exported C cannot be compiled")
    for spec, prefix, name in (("mcs", "roll_ref", "a.h"), ("cf2", "pitch_ref", "b.h")):
        run_cli("export", "--no-bench", spec, "--rate", "100", "--prefix", prefix, "-o", str(tmp_path / name),
                check=True)
    (tmp_path / "m.c").write_text(
        '#include "a.h"\n#include "b.h"\n#include "a.h"\nint main(void){roll_ref_state a;'
        "pitch_ref_state b; double q, qd, qdd; roll_ref_init(&a, 0.0); pitch_ref_init(&b, 0.0);"
        "roll_ref_step(&a, 1.0, &q, &qd, &qdd); pitch_ref_step(&b, q, &q, &qd, &qdd);"
        "return q > 0.0 ? 0 : 1;}\n"
    )
    proc = subprocess.run(
        [
            GCC,
            "-std=c99",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-pedantic",
            "-O2",
            "-o",
            str(tmp_path / "m"),
            str(tmp_path / "m.c"),
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    assert subprocess.run([str(tmp_path / "m")]).returncode == 0


# ------------------------------------------------------------------------------------------------
# MicroPython


def load_module(path: Path):
    spec = importlib.util.spec_from_file_location(path.stem, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def run_class(cls, x: np.ndarray) -> np.ndarray:
    g = cls(float(x[0]))
    y = np.zeros((3, x.shape[0]))
    y[0, 0] = x[0]
    for k in range(1, x.shape[0]):
        y[:, k] = g.step(float(x[k]))
    return y


@pytest.mark.parametrize("spec, native", [(s, False) for s in SPECS] + [("mcs:ratio=0.06", True)])
def test_micropython_module_under_cpython(spec, native, sample_x, tmp_path):
    fs = parse_filter_spec(spec)
    path = tmp_path / f"{fs.name}_gen.py"
    run_cli("export", spec, "--rate", f"{RATE:g}", "--lang", "micropython", "-o", str(path),
            *(["--native"] if native else []), check=True)
    assert ("@micropython.native" in path.read_text()) == native
    cls = getattr(load_module(path), class_name(fs.name))
    prog = program_for(fs, RATE)
    for name, x in sample_x.items():
        err = peak_relative_error(run_class(cls, x), kernel_output(prog, fs.params, x))
        assert max(err.values()) <= TOL, (name, err)


MP_DRIVER = '''
import sys
assert sys.implementation.name == "micropython"
DATA = """{data}"""
for block in DATA.split("#"):
    xs = [float(v) for v in block.split()]
    if not xs:
        continue
    g = {cls}(xs[0])
    print("%.17g %.17g %.17g" % (xs[0], 0.0, 0.0))
    for x in xs[1:]:
        q, qd, qdd = g.step(x)
        print("%.17g %.17g %.17g" % (q, qd, qdd))
    print("#")
'''


@pytest.mark.parametrize("spec", ["mcs:ratio=0.06", "fd", "cf2", "cf2:wn=15,zeta=0.7,hold=1", "bd", "sg"])
def test_micropython_module_in_real_micropython(spec, sample_x, tmp_path):
    need(HAVE_MP_WASM, "Node.js or tests/ts/node_modules/@micropython missing (npm ci --prefix tests/ts)")
    fs = parse_filter_spec(spec)
    path = tmp_path / "gen.py"
    run_cli("export", spec, "--rate", f"{RATE:g}", "--lang", "micropython", "-o", str(path), check=True)
    data = "#".join(" ".join(repr(float(v)) for v in x) for x in sample_x.values())
    program = path.read_text() + MP_DRIVER.format(data=data, cls=class_name(fs.name))
    (tmp_path / "prog.py").write_text(program)
    proc = subprocess.run(
        [NODE, str(TS / "run_micropython.mjs"), str(tmp_path / "prog.py")],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=TS,
    )
    assert proc.returncode == 0, proc.stderr
    blocks = [b for b in proc.stdout.split("#") if b.strip()]
    assert len(blocks) == len(sample_x)
    prog = program_for(fs, RATE)
    for block, (name, x) in zip(blocks, sample_x.items(), strict=True):
        got = np.loadtxt(block.strip().splitlines(), ndmin=2).T
        err = peak_relative_error(got, kernel_output(prog, fs.params, x))
        assert max(err.values()) <= TOL, (name, err)


@pytest.mark.parametrize("native", [False, True])
def test_mpy_cross_compiles_the_module(native, tmp_path):
    need(HAVE_MPY_CROSS, "mpy-cross not installed (pip install 'mcs-replay[test]')")
    import mpy_cross

    for spec in ("mcs:ratio=0.06", "fd", "cf2:hold=1", "bd", "sg"):
        path = tmp_path / "gen.py"
        run_cli(
            "export",
            spec,
            "--rate",
            "250",
            "--lang",
            "micropython",
            "-o",
            str(path),
            *(["--native"] if native else []),
            check=True,
        )
        args = (["-march=armv7emsp"] if native else []) + ["-o", str(tmp_path / "gen.mpy"), str(path)]
        proc = mpy_cross.run(*args, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        _, errs = proc.communicate(timeout=120)
        assert proc.returncode == 0, errs.decode()
        assert (tmp_path / "gen.mpy").stat().st_size > 0
        (tmp_path / "gen.mpy").unlink()


# ------------------------------------------------------------------------------------------------
# --from, refusals


def test_from_a_real_sweep_table(tmp_path):
    table = tmp_path / "sweep.csv"
    run_cli(
        "sweep",
        str(SAMPLES / "helicopter_telemetry.csv"),
        "-s",
        "setpoint",
        "-m",
        "angle",
        "-f",
        "mcs:ratio=0.05|0.2|0.4",
        "-f",
        "fd:tau=0.002|0.01",
        "--metric",
        "rms_qd",
        "--table",
        str(table),
        check=True,
    )
    out = run_cli("export", "--no-bench", "--from", str(table), "--metric", "rms_qd", check=True).stdout
    # the sweep's own ranking: rms_qd falls with the ratio; the sample's rate is its 200 Hz
    assert "Generator: mcs:ratio=0.05 " in out and "Rate: 200.0 Hz" in out
    assert "setting mcs[ratio=0.05], best mean rms_qd" in out
    direct = run_cli("export", "--no-bench", "mcs:ratio=0.05", "--rate", "200", check=True).stdout
    body = lambda t: t.split("#ifndef")[1]  # noqa: E731
    assert body(out) == body(direct)


def test_from_a_table_known_answer(tmp_path):
    table = tmp_path / "t.csv"
    table.write_text(
        "log,setting,filter,axis,ratio,wn,zeta,hold,rate_hz,istae,gains\n"
        "a.csv,mcs[ratio=0.1],mcs,angle,0.1,,,,100.0,2.0,{}\n"
        "b.csv,mcs[ratio=0.1],mcs,angle,0.1,,,,100.0,4.0,{}\n"
        'a.csv,cf2[wn=12],cf2,angle,,12.0,0.9,1.0,100.0,2.5,"{""kp"": 40}"\n'
        'b.csv,cf2[wn=12],cf2,angle,,12.0,0.9,1.0,100.0,2.9,"{""kp"": 40}"\n'
        "a.csv,bd,bd,angle,,,,,100.0,nan,{}\n"
    )
    out = run_cli("export", "--from", str(table), "--lang", "micropython", check=True).stdout
    assert "Generator: cf2:wn=12,zeta=0.9,hold=1 " in out and "Rate: 100.0 Hz" in out
    assert "best mean istae = 2.7 over 2 row(s)" in out and '{"kp": 40}' in out
    out = run_cli("export", "--no-bench", "--from", str(table), "--rate", "250", check=True).stdout
    assert "Rate: 250.0 Hz" in out and "measured at 100 Hz" in out


def test_from_a_table_leaves_out_what_sweep_leaves_out(tmp_path):
    table = tmp_path / "t.csv"
    header = "log,setting,filter,axis,ratio,rate_hz,istae,not_applicable\n"
    table.write_text(header + "a.csv,mcs[ratio=0.1],mcs,angle,0.1,100.0,2.0,\n"
                     "b.csv,mcs[ratio=0.1],mcs,angle,0.1,100.0,nan,istae\n"  # not the setting's NaN
                     "a.csv,mcs[ratio=0.3],mcs,angle,0.3,100.0,2.1,\n"
                     "b.csv,mcs[ratio=0.3],mcs,angle,0.3,100.0,nan,\n")  # the setting's NaN: +inf
    out = run_cli("export", "--no-bench", "--from", str(table), check=True).stdout
    assert "Generator: mcs:ratio=0.1 " in out and "best mean istae = 2 over 1 row(s)" in out
    table.write_text("log,setting,filter,axis,ratio,rate_hz,rms_qdd,not_meaningful\n"
                     'a.csv,mcs[ratio=0.6],mcs,x,0.6,100.0,0.5,"{""rms_qdd"": ""ratio > 0.5""}"\n'
                     "a.csv,mcs[ratio=0.2],mcs,x,0.2,100.0,0.9,{}\n")
    out = run_cli("export", "--no-bench", "--from", str(table), "--metric", "rms_qdd", check=True).stdout
    assert "Generator: mcs:ratio=0.2 " in out and "(1 setting(s) rms_qdd does not rank left out" in out
    proc = run_cli("export", "--from", str(table), "--metric", "nosuch")
    assert_one_line_error(proc.returncode, proc.stderr, "no column 'nosuch'", "t.csv")


def test_from_a_tune_result_and_a_session(tmp_path):
    tune = tmp_path / "tune.json"
    tune.write_text(
        json.dumps(
            {"metric": "istae", "best": {"spec": "mcs:ratio=0.284576,kp=98.3699,kd=16.5293", "value": 0.24}}
        )
    )
    out = run_cli("export", "--no-bench", "--from", str(tune), "--rate", "200", check=True).stdout
    assert "Generator: mcs:ratio=0.284576 " in out and "kp=98.3699, kd=16.5293 (the controller's" in out
    proc = run_cli("export", "--from", str(tune))
    assert_one_line_error(proc.returncode, proc.stderr, "--rate", "tune.json")
    session = tmp_path / "s.toml"
    session.write_text('rate = 400\nfilter = ["cf2:wn=15"]\n')
    out = run_cli("export", "--no-bench", "--from", str(session), check=True).stdout
    assert "Generator: cf2:wn=15 " in out and "Rate: 400.0 Hz" in out
    session.write_text('filter = ["cf2:wn=15", "mcs"]\n')
    proc = run_cli("export", "--from", str(session), "--rate", "100")
    assert_one_line_error(proc.returncode, proc.stderr, "2 generators", "s.toml")


@pytest.mark.parametrize(
    "spec, words",
    [
        ("levant", "sliding-mode"),
        ("ruckig", "Ruckig"),
        ("sg:window=1,order=0", "setpoint itself"),
        ("mcs:ratio=1.5", "outside (0, 1)"),
        ("nope", "unknown filter"),
    ],
)
def test_refusals_are_one_line(spec, words):
    proc = run_cli("export", spec, "--rate", "250")
    assert_one_line_error(proc.returncode, proc.stderr, words)


@pytest.mark.parametrize(
    "args, words",
    [
        (["mcs"], "--rate"),
        (["mcs", "--rate", "250", "--float", "single", "--lang", "micropython"], "--float single is for C"),
        (["mcs", "--rate", "250", "--prefix", "9x"], "not a C identifier"),
        (["mcs", "--rate", "250", "-o", "x.py"], "ends in .h"),
        (["mcs", "--rate", "250", "--vectors", "v.csv"], "--log"),
        (["--rate", "250"], "SPEC or --from"),
    ],
)
def test_bad_options_are_one_line(args, words, tmp_path):
    proc = run_cli("export", *args, cwd=tmp_path)
    assert_one_line_error(proc.returncode, proc.stderr, words)


def test_bad_vectors_log_names_the_file(tmp_path):
    proc = run_cli(
        "export",
        "mcs",
        "--rate",
        "250",
        "-o",
        str(tmp_path / "m.h"),
        "--vectors",
        str(tmp_path / "v.csv"),
        "--log",
        str(SAMPLES / "helicopter_telemetry.csv"),
        "-s",
        "nosuch",
    )
    assert_one_line_error(proc.returncode, proc.stderr, "helicopter_telemetry.csv", "nosuch")


def test_the_samples_listed_exist():
    for f, _ in SAMPLE_SETPOINTS:
        assert (SAMPLES / f).exists(), f
    assert sys.version_info >= (3, 10)
