"""CSV in and out: columns, time units, every bad input named by file and row."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from mcs_replay.exceptions import InputError, SelectorError
from mcs_replay.io import ReadOptions, TimeUnit
from mcs_replay.io.csv_reader import csv_info, read_csv_signals
from mcs_replay.io.csv_writer import csv_columns, ns_to_seconds_text, write_csv
from mcs_replay.pipeline import run_pipeline
from mcs_replay.signals import SignalPair, parse_signal_spec
from mcs_replay.spec import parse_filter_specs

from .logs import write_text as write


def specs(*texts):
    return [parse_signal_spec(t) for t in texts]


def test_reads_columns_with_scale_and_odd_names(tmp_path):
    p = write(tmp_path / "a.csv", "time,Position x [m],b\n0,1,2\n0.01,3,4\n0.02,5,6\n")
    log = read_csv_signals(p, specs("x=Position x [m]*2", "b"))
    x, b = log.signals
    np.testing.assert_array_equal(x.t_ns, [0, 10_000_000, 20_000_000])
    np.testing.assert_array_equal(x.values, [2, 6, 10])
    assert b.name == "b" and b.values.tolist() == [2, 4, 6]
    assert (log.start_ns, log.end_ns) == (0, 20_000_000)


@pytest.mark.parametrize(("unit", "stamps", "expect"), [
    (TimeUnit.S, "0.5\n0.505", [500_000_000, 505_000_000]),
    (TimeUnit.MS, "1700000000123\n1700000000128", [1700000000123_000_000, 1700000000128_000_000]),
    (TimeUnit.US, "1700000000123456\n1700000000128456", [1700000000123456_000, 1700000000128456_000]),
    (TimeUnit.NS, "1700000000123456789\n1700000000123456790", [1700000000123456789, 1700000000123456790]),
])
def test_time_units_and_integer_times_exact(tmp_path, unit, stamps, expect):
    rows = [f"{s},{i}" for i, s in enumerate(stamps.split("\n"))]
    p = write(tmp_path / "a.csv", "stamp,v\n" + "\n".join(rows) + "\n")
    log = read_csv_signals(p, specs("v"), ReadOptions(time_column="stamp", time_unit=unit))
    assert log.signals[0].t_ns.tolist() == expect


@pytest.mark.parametrize(("text", "selector", "exc", "match"), [
    ("t,a\n0,1\n0.1,x\n", "a", InputError, r"row 3: column 'a' is not a finite number: 'x'"),
    ("t,a\n0,1\n0.1,\n", "a", InputError, r"row 3: column 'a' is empty"),
    ("t,a\n0,1\n0.1,nan\n", "a", InputError, r"row 3: column 'a' is empty|row 3: .*not a finite"),
    ("t,a\n0,1\n0.1,inf\n", "a", InputError, r"row 3: column 'a' is not a finite number"),
    ("t,a\n0,1\n0.2,2\n0.1,3\n", "a", InputError, r"row 4: timestamps go backwards"),
    ("t,a\n", "a", InputError, "no rows"),
    ("", "a", InputError, "empty"),
    ("t,a\n0,1\n", "b", SelectorError, r"no column 'b' \(columns: t, a\)"),
    ("x,a\n0,1\n", "a", InputError, "no time column"),
])
def test_bad_csv_named_by_file_and_row(tmp_path, text, selector, exc, match):
    p = write(tmp_path / "bad.csv", text)
    with pytest.raises(exc, match=match) as e:
        read_csv_signals(p, specs(selector))
    assert str(e.value).startswith(str(p))


def test_info_lists_numeric_columns(tmp_path):
    p = write(tmp_path / "a.csv", "t,a,name\n0,1,x\n0.01,2,y\n0.02,3,z\n")
    info = csv_info(p)
    assert info["rows"] == 3 and info["rate_hz"] == pytest.approx(100.0)
    assert [(c["name"], c["numeric"]) for c in info["columns"]] == [("a", True), ("name", False)]


def test_exact_seconds_text():
    assert ns_to_seconds_text(np.array([0, 5_000_000, 1_700_000_000_000_000_001], dtype=np.int64)) == [
        "0", "0.005", "1700000000.000000001"]


def test_csv_output_round_trips(tmp_path):
    p = write(tmp_path / "in.csv", "t,sp,y\n" + "".join(
        f"{k * 0.005:.3f},{0.2 if k < 100 else 0.6},{0.001 * k}\n" for k in range(400)))
    log = read_csv_signals(p, specs("sp", "y"))
    result = run_pipeline([SignalPair(*log.signals)], parse_filter_specs(["mcs:h=0.05", "fd", "bd"]),
                          origin_ns=log.start_ns)
    out = tmp_path / "out.csv"
    write_csv(out, result)
    frame = pd.read_csv(out)
    assert list(frame.columns) == csv_columns(result)
    assert list(frame.columns)[:3] == ["t", "sp", "sp/measured"]
    np.testing.assert_array_equal(np.round(frame["t"].to_numpy() * 1e9).astype(np.int64), result.grid.t_ns)
    run = result.signals[0].runs[0]
    for key, arr in zip(("q", "qd", "qdd"), run.output, strict=True):
        np.testing.assert_array_equal(frame[f"sp/mcs/{key}"].to_numpy(), arr)  # shortest repr round-trips


# The reader's two paths: pandas' (every CSV, every error) and the plain one (the common CSV, no pandas).

def _same_log(a, b) -> None:
    assert (a.start_ns, a.end_ns, a.notes, a.format) == (b.start_ns, b.end_ns, b.notes, b.format)
    assert len(a.signals) == len(b.signals)
    for x, y in zip(a.signals, b.signals, strict=True):
        assert (x.name, x.source) == (y.name, y.source)
        assert x.t_ns.dtype == y.t_ns.dtype == np.int64 and np.array_equal(x.t_ns, y.t_ns)
        assert x.values.dtype == y.values.dtype
        assert np.array_equal(x.values.view(np.int64), y.values.view(np.int64))


def _both_paths(path, spec_texts, options):
    from mcs_replay.io import csv_reader

    s = specs(*spec_texts)
    return csv_reader._read_plain(path, s, options), csv_reader._read_general(path, s, options)


PLAIN_CASES = [  # (file text, selectors, options): every one read by the plain path
    ("t,a,b\n0,1,2\n0.01,3,4\n0.02,5,6\n", ["a", "x=b*2"], ReadOptions()),
    ("t;a\n0;1.5\n0.01;-2.25e-3\n", ["a"], ReadOptions()),
    ("t\ta\r\n0\t1\r\n0.01\t2\r\n", ["a"], ReadOptions()),
    ("stamp,v\n1700000000123456789,1\n1700000000123456790,2\n", ["v"],
     ReadOptions(time_column="stamp", time_unit=TimeUnit.NS)),
    ("t,v,mode\n+5,007,MANUAL\n6,-0,x y\n7,.5,\n", ["v"], ReadOptions()),
    ("t,v\n0,1.\n1,+.5e-3\n2,1E+3\n3,-0.0\n4,123456789012345678901234567890\n", ["v"], ReadOptions()),
    ("# mcs_replay.recovery note=x\nt,v\n0,1\n1,2", ["v"], ReadOptions(recover=True)),
    ("t,qw,qx,qy,qz\n0,1,0,0,0\n0.1,0,0,0,0\n0.2,0.7071067811865476,0.7071067811865476,0,0\n",
     ["roll(qw,qx,qy,qz)"], ReadOptions(skip_bad=True)),
]


@pytest.mark.parametrize(("text", "sels", "options"), PLAIN_CASES)
def test_plain_path_reads_what_pandas_reads_to_the_bit(tmp_path, text, sels, options):
    p = write(tmp_path / "a.csv", text)
    plain, general = _both_paths(p, sels, options)
    assert plain is not None
    _same_log(plain, general)


@pytest.mark.parametrize("text", [
    't,"a"\n0,1\n1,2\n', "t,a\n0,1\n\n1,2\n", "t,a\n0, 1\n1,2\n", "t,a\n0,1\n1,nan\n", "t,a\n0,1\n1,\n",
    "t,a\n0,1\n1,2,3\n", "t,a\n0,1\n1\n", "t;a\n0;1,5\n1;2,5\n", "t,a\n0,1_0\n1,2\n", "t,a\n0,1e999\n1,2\n",
    "t,a\n0,1\n1,x\n", "t,a,a\n0,1,2\n", "\ufefft,a\n0,1\n1,2\n", "t,a\n1,1\n0,2\n",
    "t,a\n0,1\n1,2\n\n", "t,a\n0,1\r1,2\n", "t,a\n9223372036854775808,1\n9223372036854775809,2\n",
])
def test_plain_path_leaves_the_rest_to_pandas(tmp_path, text):
    # quoting, blank lines, spaces, NaN, empty cells, ragged rows, decimal commas, odd numbers, errors
    from mcs_replay.io.csv_reader import _read_plain

    p = write(tmp_path / "a.csv", text)
    assert _read_plain(p, specs("a"), ReadOptions()) is None


def test_plain_path_on_every_sample_and_real_csv(tmp_path):
    from .conftest import ACSL_CSV, SAMPLES

    cases = [(SAMPLES / "helicopter_telemetry.csv", ["setpoint", "angle", "u"], ReadOptions()),
             (ACSL_CSV, ["User-defined position x [m]", "yaw=User-defined yaw [rad]"],
              ReadOptions(time_column="Current time [s]")),
             (ACSL_CSV, ["User-defined position z [m]"], ReadOptions(time_column="Initial timestamp",
                                                                   time_unit=TimeUnit.US))]
    for path in sorted((SAMPLES.parent / "tests" / "data" / "px4_ulog2csv").glob("*.csv")):
        cases.append((path, ["roll_body", "roll(q_d[0],q_d[1],q_d[2],q_d[3])"],
                      ReadOptions(time_column="timestamp", time_unit=TimeUnit.US)))
    for path, sels, options in cases:
        plain, general = _both_paths(path, sels, options)
        assert plain is not None, path
        _same_log(plain, general)


def test_bad_rows_read_by_the_public_reader_name_the_row_as_before(tmp_path):
    # the plain path hands a bad file to pandas' path, which names the place as it always did
    p = write(tmp_path / "bad.csv", "t,a\n0,1\n0.1,x\n")
    with pytest.raises(InputError, match="row 3"):
        read_csv_signals(p, specs("a"))


def test_csv_writer_bytes_equal_pandas_to_csv(tmp_path):
    from mcs_replay.io.csv_writer import _write_frame, _write_table

    rng = np.random.default_rng(0)
    v = np.concatenate([rng.normal(size=3000) * 10.0 ** rng.integers(-30, 30, size=3000),
                        [1e16, 1e15, 1e-5, 1e-4, 5e-324, 1.7976931348623157e308, -0.0, np.nan, np.inf,
                         -np.inf]])
    data = {"t": [str(i) for i in range(v.size)], "a,b": v, 'c"d': rng.integers(-9, 9, size=v.size),
            "Roll [rad]/mcs/q": v[::-1].copy()}
    for comments in ([], ["# mcs_replay.recovery a=1"]):
        _write_table(tmp_path / "ours.csv", data, comments)
        _write_frame(tmp_path / "pandas.csv", pd.DataFrame(data), comments)
        assert (tmp_path / "ours.csv").read_bytes() == (tmp_path / "pandas.csv").read_bytes()
