"""An independent reader agrees: the TypeScript reference implementation reads what we write.

``tests/ts/read_mcap.js`` reads each file with ``@mcap/core`` (``McapStreamReader`` in file order and
``McapIndexedReader`` through the summary, CRCs checked, zstd/lz4 by ``@mcap/support``) and prints
per-message digests; they must equal mcap's Python ``StreamReader`` on the same bytes, for every message,
the new channels included, and the statistics must match what is in the file.

Needs Node.js and ``npm ci --prefix tests/ts``; skipped without them, except under ``MCS_REPLAY_CI=1``
(``.ci/run``), where their absence is a failure.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import pytest
from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema, Statistics
from mcap.writer import CompressionType, IndexType

from mcs_replay.io.mcap_writer import write_augmented_mcap
from mcs_replay.pipeline import run_pipeline
from mcs_replay.signals import Signal, SignalPair
from mcs_replay.spec import parse_filter_specs

from .conftest import CONFORMANCE, SAMPLES, run_cli
from .logs import mcap_records, mcap_writer

TS = Path(__file__).resolve().parent / "ts"
NODE = shutil.which("node")
HAVE_TS = NODE is not None and (TS / "node_modules" / "@mcap" / "core").is_dir()
IN_CI = os.environ.get("MCS_REPLAY_CI") == "1"


def require_ts_reader() -> None:
    """Skip the calling test without the TypeScript reader; under MCS_REPLAY_CI=1 fail instead."""
    if HAVE_TS:
        return
    why = "Node.js not found" if NODE is None else "tests/ts/node_modules missing (npm ci --prefix tests/ts)"
    if IN_CI:
        pytest.fail(f"MCS_REPLAY_CI=1 but {why}: the independent-reader comparison cannot run")
    pytest.skip(why)


@pytest.fixture(scope="module", autouse=True)
def _node_reader() -> None:
    require_ts_reader()


# ---------------------------------------------------------------------------------------------
# the two sides


def ts_read(paths: Iterable[Path]) -> dict[str, dict]:
    """What ``@mcap/core`` finds in each file, by path."""
    paths = [str(p) for p in paths]
    proc = subprocess.run([NODE, str(TS / "read_mcap.js"), *paths], capture_output=True, text=True,
                          timeout=600, cwd=TS)
    assert proc.returncode == 0, proc.stderr
    got = [json.loads(line) for line in proc.stdout.splitlines()]
    assert [g["file"] for g in got] == paths
    return {g["file"]: g for g in got}


def _sha(b: bytes) -> str:
    return hashlib.sha256(b).hexdigest()


def _stats(s: Statistics | None) -> dict | None:
    if s is None:
        return None
    return {"message_count": str(s.message_count), "schema_count": s.schema_count,
            "channel_count": s.channel_count, "attachment_count": s.attachment_count,
            "metadata_count": s.metadata_count, "chunk_count": s.chunk_count,
            "message_start_time": str(s.message_start_time), "message_end_time": str(s.message_end_time),
            "channel_message_counts": {str(k): str(v) for k, v in s.channel_message_counts.items()}}


def py_read(path: Path) -> dict:
    """The same view as read_mcap.js's streaming one, by mcap's Python StreamReader (CRCs checked)."""
    out: dict = {"header": None, "channels": {}, "schemas": {}, "messages": [], "attachments": [],
                 "metadata": [], "statistics": None}
    for in_summary, r in mcap_records(path):
        if isinstance(r, Header):
            out["header"] = {"profile": r.profile, "library": r.library}
        elif isinstance(r, Schema) and not in_summary:
            out["schemas"].setdefault(str(r.id), {"name": r.name, "encoding": r.encoding,
                                                  "data_sha256": _sha(r.data)})
        elif isinstance(r, Channel) and not in_summary:
            out["channels"].setdefault(str(r.id), {
                "topic": r.topic, "message_encoding": r.message_encoding, "schema_id": r.schema_id,
                "metadata": dict(sorted(r.metadata.items()))})
        elif isinstance(r, Message):
            topic = out["channels"][str(r.channel_id)]["topic"]
            out["messages"].append([topic, str(r.log_time), str(r.publish_time), r.sequence, _sha(r.data)])
        elif isinstance(r, Attachment):
            out["attachments"].append([r.name, r.media_type, str(r.log_time), _sha(r.data)])
        elif isinstance(r, Metadata) and not in_summary:
            out["metadata"].append([r.name, dict(sorted(r.metadata.items()))])
        elif isinstance(r, Statistics):
            out["statistics"] = _stats(r)
    return out


def assert_agree(path: Path, ts: dict, *, indexed: bool = True) -> dict:
    """Both TypeScript readers agree with the Python one on every message, channel, schema and count."""
    py = py_read(path)
    stream = ts["stream"]
    assert "error" not in stream, (path, stream)
    for key in ("header", "channels", "schemas", "messages", "attachments", "metadata", "statistics"):
        assert stream[key] == py[key], (path, key)
    if not indexed:
        return py
    idx = ts["indexed"]
    assert "error" not in idx, (path, idx)
    # the indexed reader yields in log-time order: the same multiset, sorted by time
    assert sorted(map(tuple, idx["messages"])) == sorted(map(tuple, py["messages"])), path
    times = [int(m[1]) for m in idx["messages"]]
    assert times == sorted(times), path
    for key in ("header", "schemas", "attachments", "metadata", "statistics"):
        assert idx[key] == py[key], (path, key)
    assert {k: v for k, v in idx["channels"].items()} == py["channels"], path
    # the statistics count what is there
    stats = py["statistics"]
    assert stats is not None and int(stats["message_count"]) == len(py["messages"]), path
    by_topic: dict[str, int] = {}
    for m in py["messages"]:
        by_topic[m[0]] = by_topic.get(m[0], 0) + 1
    counted = {py["channels"][k]["topic"]: int(v) for k, v in stats["channel_message_counts"].items()}
    assert counted == by_topic, path
    assert stats["chunk_count"] == idx["chunk_count"]
    return py


# ---------------------------------------------------------------------------------------------
# the samples, through the CLI


def test_samples_through_the_cli(tmp_path: Path) -> None:
    shutil.copytree(SAMPLES, tmp_path / "samples")
    runs = {
        "joy.mcap": ["samples/joystick_session.mcap", "-s", "roll=/joy.axes[0]*0.5", "-m",
                     "roll=/attitude.roll", "-f", "mcs:ratio=0.06", "-f", "fd:tau=0.02", "-f", "bd"],
        "window.mcap": ["samples/joystick_session.mcap", "-s", "roll=/joy.axes[0]*0.5", "-s",
                        "pitch=/joy.axes[1]*0.5", "-f", "mcs:ratio=d1", "--rate", "100", "--start", "10",
                        "--end", "40"],
        "heli.mcap": ["samples/helicopter_telemetry.csv", "-s", "setpoint", "-m", "angle", "-f", "mcs:h=0.05",
                      "-f", "fd"],
        "ros2.mcap": ["samples/joystick_session_ros2.mcap", "-s", "roll=/joy.axes[0]*0.5", "-m",
                      "roll=roll(/pose.pose.orientation)", "-f", "mcs:ratio=0.06"],
        "protobuf.mcap": ["samples/attitude_session_protobuf.mcap", "-s",
                          "yaw=yaw(/attitude_setpoint.pose.orientation)", "-f", "mcs:ratio=0.06"],
        "ulog.mcap": ["samples/px4_manual_flight.ulg", "-s", "vehicle_rates_setpoint.roll", "-m",
                      "vehicle_angular_velocity.xyz[0]", "-f", "mcs:ratio=0.06"],
    }
    sources = {"joy.mcap": "joystick_session.mcap", "window.mcap": "joystick_session.mcap",
               "ros2.mcap": "joystick_session_ros2.mcap", "protobuf.mcap": "attitude_session_protobuf.mcap"}
    for out, args in runs.items():
        run_cli("filter", *args, "-o", out, cwd=tmp_path, check=True)
    inputs = sorted({tmp_path / "samples" / n for n in sources.values()})
    paths = [tmp_path / o for o in runs]
    ts = ts_read(paths + inputs)
    inp = {p.name: assert_agree(p, ts[str(p)]) for p in inputs}
    for p in paths:
        got = assert_agree(p, ts[str(p)])
        new = [m for m in got["messages"] if m[0].startswith("/mcs_replay/")]
        assert new, p
        if p.name in sources:  # the input's messages are all there, in the same order, unchanged
            assert [m for m in got["messages"] if not m[0].startswith("/mcs_replay/")] == \
                inp[sources[p.name]]["messages"]
        elif p.name == "ulog.mcap":  # the flight's topics as JSON channels beside ours
            assert any(m[0] == "vehicle_rates_setpoint" for m in got["messages"])
    # the new channels: one per run, each with one message per tick
    joy = py_read(tmp_path / "joy.mcap")
    counts: dict[str, int] = {}
    for m in joy["messages"]:
        counts[m[0]] = counts.get(m[0], 0) + 1
    assert {t for t in counts if t.startswith("/mcs_replay/")} == \
        {"/mcs_replay/roll/mcs", "/mcs_replay/roll/fd", "/mcs_replay/roll/bd"}
    assert len({counts[t] for t in counts if t.startswith("/mcs_replay/")}) == 1


# ---------------------------------------------------------------------------------------------
# every conformance layout, carrying a JSON channel with numbers, through the CLI


def layout_features() -> list[frozenset[str]]:
    """The distinct layouts of the conformance suite's TenMessages files (padding aside)."""
    names = sorted(p.stem for p in (CONFORMANCE / "TenMessages").glob("*.mcap"))
    toks = [n.removeprefix("TenMessages").replace("sum-offsets", "sumoffsets").split("-")[1:] for n in names]
    feats = {frozenset(t) - {"pad"} for t in toks}
    return sorted(feats, key=sorted)


ORDER = [0, 2, 1, 3, 3, 5, 4, 7, 8, 9]  # the conformance suite's out-of-order log times


def json_variant(path: Path, feats: frozenset[str], compression: CompressionType) -> Path:
    """A log laid out like a conformance file, with a JSON channel of numbers, out-of-order times,
    a schemaless channel, an attachment and metadata."""
    index = IndexType.NONE
    for tok, bit in (("chx", IndexType.CHUNK), ("mx", IndexType.MESSAGE), ("ax", IndexType.ATTACHMENT),
                     ("mdx", IndexType.METADATA)):
        if tok in feats:
            index |= bit
    with mcap_writer(path, library="layout-variant", compression=compression, use_chunking="ch" in feats,
                     index_types=index, repeat_channels="rch" in feats, repeat_schemas="rsh" in feats,
                     use_statistics="st" in feats, use_summary_offsets="sumoffsets" in feats,
                     chunk_size=1024) as w:
        sid = w.register_schema("Example", "jsonschema", b'{"type": "object"}')
        c = w.register_channel("example", "json", sid, {"foo": "bar"})
        c2 = w.register_channel("/schemaless", "json", 0)
        w.add_attachment(create_time=1, log_time=5, name="a.bin", media_type="application/octet-stream",
                         data=b"\x01\x02")
        w.add_metadata("m", {"k": "v"})
        for rep in range(8):
            for seq, k in enumerate(ORDER):
                t = (rep * 10 + k) * 10_000_000
                w.add_message(c, t, json.dumps({"v": float(np.sin(0.1 * t / 1e7)), "n": k}).encode(), t,
                              rep * 10 + seq)
                if k % 3 == 0:
                    w.add_message(c2, t + 1, b'{"x": %d}' % k, t + 1, seq)
    return path


def test_every_conformance_layout_with_a_json_channel(tmp_path: Path) -> None:
    from mcs_replay.cli.app import main

    comps = [CompressionType.NONE, CompressionType.ZSTD, CompressionType.LZ4]
    feats = layout_features()
    assert len(feats) > 20
    pairs = []
    for i, fs in enumerate(feats):
        inp = json_variant(tmp_path / f"in{i}.mcap", fs, comps[i % 3])
        out = tmp_path / f"out{i}.mcap"
        with pytest.raises(SystemExit) as e:  # the CLI's own entry point, in this process (fast)
            main(["filter", str(inp), "-s", "v=example.v", "-m", "v=/schemaless.x", "-f", "mcs", "-f", "bd",
                  "--rate", "100", "-o", str(out)])
        assert e.value.code in (0, None), (fs, e.value.code)
        pairs.append((inp, out, fs))
    ts = ts_read([p for inp, out, _ in pairs for p in (inp, out)])
    for inp, out, fs in pairs:
        # the input, as the TypeScript reader sees it (indexed only where the layout has a summary to seek by)
        want = assert_agree(inp, ts[str(inp)], indexed=False)
        got = assert_agree(out, ts[str(out)])
        assert [m for m in got["messages"] if not m[0].startswith("/mcs_replay/")] == want["messages"], fs
        assert sum(m[0].startswith("/mcs_replay/v/") for m in got["messages"]) > 0, fs
        assert got["attachments"] == want["attachments"] and got["metadata"][1:] == want["metadata"], fs


def test_augmented_copy_of_every_conformance_file(tmp_path: Path) -> None:
    """The 416 files themselves (opaque payloads, every layout), augmented with a filter result."""
    t = np.arange(0, 13, dtype=np.int64)
    sig = Signal("roll", t, np.linspace(0.0, 1.0, 13), "x:/example.v")
    result = run_pipeline([SignalPair(sig)], parse_filter_specs(["bd"]), rate_hz=5e8, origin_ns=0)
    files = sorted(CONFORMANCE.rglob("*.mcap"))
    assert len(files) == 416
    outs = []
    for i, inp in enumerate(files):
        out = tmp_path / f"{i:03d}.mcap"
        write_augmented_mcap(out, result, input_path=inp, command_line=["mcs-replay", "filter"], version="0")
        outs.append(out)
    ts = ts_read(outs + files)
    for inp, out in zip(files, outs, strict=True):
        want = py_read(inp)
        assert ts[str(inp)]["stream"]["messages"] == want["messages"], inp
        got = assert_agree(out, ts[str(out)])
        assert [m for m in got["messages"] if m[0] == "example"] == want["messages"], inp
        assert sum(m[0] == "/mcs_replay/roll/bd" for m in got["messages"]) == len(result.grid), inp
