"""Bags laid out as ``ros2 bag record`` writes them on a Jazzy (or Iron) system.

Not written by rosbags' writer where it matters: the MCAP file comes from the
independent ``mcap`` writer with zstd chunks (rosbag2's default), the names
are rosbag2's (``<bag>_0.mcap``, ``<bag>_0.db3``), the metadata.yaml is the
text rosbag2 writes (version 9 with QoS as a list, version 8 with QoS as a
YAML string of numbers), and every JointState carries Fast DDS's 4 bytes of
padding after its empty effort.
"""

from __future__ import annotations

import os
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from msg_adapters import bag
from msg_adapters.bag import BagError, read_run, topic_counts

REPO = Path(__file__).resolve().parent.parent
K = 400
INF = "      sec: 9223372036\n      nsec: 854775807"

QOS_V9 = """
        - history: keep_last
          depth: 10
          reliability: reliable
          durability: {durability}
          deadline:
            sec: 9223372036
            nsec: 854775807
          lifespan:
            sec: 9223372036
            nsec: 854775807
          liveliness: automatic
          liveliness_lease_duration:
            sec: 9223372036
            nsec: 854775807
          avoid_ros_namespace_conventions: false"""

QOS_V8 = (
    '"- history: 3\\n  depth: 0\\n  reliability: 1\\n  durability: {durability}\\n  deadline:\\n'
    "    sec: 9223372036\\n    nsec: 854775807\\n  lifespan:\\n    sec: 9223372036\\n    nsec: 854775807\\n"
    "  liveliness: 1\\n  liveliness_lease_duration:\\n    sec: 9223372036\\n    nsec: 854775807\\n"
    '  avoid_ros_namespace_conventions: false"'
)

TOPICS = [
    ("/sip/joint_states", bag.JOINT_STATE, "volatile", 2),
    ("/sip/applied_voltage", bag.FLOAT64, "volatile", 2),
    ("/sip/mode", bag.STRING, "transient_local", 1),
]


def _metadata(version: int, storage: str, fname: str, counts: dict[str, int], t0: int, dur: int) -> str:
    topics = []
    for name, typ, dur_name, dur_num in TOPICS:
        if version >= 9:
            qos = QOS_V9.format(durability=dur_name)
        else:
            qos = " " + QOS_V8.format(durability=dur_num)
        topics.append(
            f"""    - topic_metadata:
        name: {name}
        type: {typ}
        serialization_format: cdr
        offered_qos_profiles:{qos}
        type_description_hash: RIHS01_{'0' * 64}
      message_count: {counts[name]}"""
        )
    total = sum(counts.values())
    return f"""rosbag2_bagfile_information:
  version: {version}
  storage_identifier: {storage}
  duration:
    nanoseconds: {dur}
  starting_time:
    nanoseconds_since_epoch: {t0}
  message_count: {total}
  topics_with_message_count:
{chr(10).join(topics)}
  compression_format: ""
  compression_mode: ""
  relative_file_paths:
    - {fname}
  files:
    - path: {fname}
      starting_time:
        nanoseconds_since_epoch: {t0}
      duration:
        nanoseconds: {dur}
      message_count: {total}
  custom_data: ~
  ros_distro: {'jazzy' if version >= 9 else 'iron'}
"""


def _messages():
    """Real-time stamps (epoch), padded JointStates, applied voltages, two modes."""
    t0 = 1_765_000_000_000_000_000
    out = []
    X = np.zeros((K, 4))
    X[:, 0] = np.linspace(0, 0.05, K)
    X[:, 1] = 0.01 * np.cos(np.arange(K) / 10)
    for k in range(K):
        ns = t0 + k * 2_000_000
        raw = bag.joint_state_bytes(ns * 1e-9, X[k]) + b"\x11\x22\x33\x44"
        out.append(("/sip/joint_states", ns, raw))
        if k in (0, 100):  # the supervisor's answer to this state
            out.append(("/sip/mode", ns + 500, bag.string_bytes("swing_up" if k == 0 else "balance")))
        out.append(("/sip/applied_voltage", ns + 300_000, bag.float64_bytes(0.1 * k)))
    return out, X, t0


def _counts(msgs) -> dict[str, int]:
    c: dict[str, int] = {}
    for topic, _, _ in msgs:
        c[topic] = c.get(topic, 0) + 1
    return c


def _ros2_mcap(path: Path, version: int = 9, chunk_size: int = 4096) -> tuple[np.ndarray, int]:
    from mcap.writer import CompressionType, Writer

    msgs, X, t0 = _messages()
    path.mkdir()
    fname = f"{path.name}_0.mcap"
    ts = bag.typestore()
    with open(path / fname, "wb") as f:
        w = Writer(f, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        w.start(profile="ros2", library="libmcap 1.4.0")
        chans = {}
        for name, typ, _, _ in TOPICS:
            msgdef, _ = ts.generate_msgdef(typ, ros_version=2)
            sid = w.register_schema(typ, "ros2msg", msgdef.encode())
            chans[name] = w.register_channel(name, "cdr", sid, {"offered_qos_profiles": ""})
        for seq, (topic, ns, raw) in enumerate(msgs):
            w.add_message(chans[topic], log_time=ns, data=raw, publish_time=ns, sequence=seq)
        w.add_metadata("rosbag2", {"serialized_metadata": ""})
        w.finish()
    stamps = [m[1] for m in msgs]
    (path / "metadata.yaml").write_text(
        _metadata(version, "mcap", fname, _counts(msgs), min(stamps), max(stamps) - min(stamps)))
    return X, t0


def _ros2_sqlite(path: Path, version: int = 8) -> tuple[np.ndarray, int]:
    """rosbag2's sqlite3 schema (Jazzy's, with message_definitions) filled by hand."""
    msgs, X, t0 = _messages()
    path.mkdir()
    fname = f"{path.name}_0.db3"
    db = sqlite3.connect(path / fname)
    db.executescript(
        """
        CREATE TABLE schema(schema_version INTEGER PRIMARY KEY, ros_distro TEXT NOT NULL);
        CREATE TABLE metadata(id INTEGER PRIMARY KEY, metadata_version INTEGER NOT NULL, metadata TEXT NOT NULL);
        CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL,
            serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL,
            type_description_hash TEXT NOT NULL);
        CREATE TABLE message_definitions(id INTEGER PRIMARY KEY, topic_type TEXT NOT NULL,
            encoding TEXT NOT NULL, encoded_message_definition TEXT NOT NULL,
            type_description_hash TEXT NOT NULL);
        CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL,
            timestamp INTEGER NOT NULL, data BLOB NOT NULL);
        CREATE INDEX timestamp_idx ON messages (timestamp ASC);
        """
    )
    db.execute("INSERT INTO schema VALUES (4, 'iron')")
    ts = bag.typestore()
    ids = {}
    for i, (name, typ, _, _) in enumerate(TOPICS, start=1):
        ids[name] = i
        db.execute("INSERT INTO topics VALUES (?, ?, ?, 'cdr', '', '')", (i, name, typ))
        msgdef, _ = ts.generate_msgdef(typ, ros_version=2)
        db.execute("INSERT INTO message_definitions VALUES (?, ?, 'ros2msg', ?, '')", (i, typ, msgdef))
    db.executemany(
        "INSERT INTO messages (topic_id, timestamp, data) VALUES (?, ?, ?)",
        [(ids[topic], ns, raw) for topic, ns, raw in msgs],
    )
    db.commit()
    db.close()
    stamps = [m[1] for m in msgs]
    (path / "metadata.yaml").write_text(
        _metadata(version, "sqlite3", fname, _counts(msgs), min(stamps), max(stamps) - min(stamps)))
    return X, t0


MAKERS = {
    "mcap-v9": lambda p: _ros2_mcap(p, 9),
    "mcap-v8": lambda p: _ros2_mcap(p, 8),
    "sqlite3-v8": lambda p: _ros2_sqlite(p, 8),
    "sqlite3-v9": lambda p: _ros2_sqlite(p, 9),
}


@pytest.mark.parametrize("kind", list(MAKERS))
def test_reads_ros2_bag_record_layout(tmp_path, kind):
    p = tmp_path / "rosbag2_2026_12_13-10_00_00"
    X, t0 = MAKERS[kind](p)
    run = read_run(p)
    assert run.storage == kind.split("-")[0]
    assert run.padded == K and run.undecodable == {}
    np.testing.assert_array_equal(run.X, X)
    np.testing.assert_allclose(run.t - run.t[0], 0.002 * np.arange(K), atol=1e-6)  # epoch stamps, float64
    assert run.t[0] == pytest.approx(t0 * 1e-9)
    # the voltage sent after each state is placed at that state
    np.testing.assert_allclose(run.applied.value, 0.1 * np.arange(K))
    np.testing.assert_array_equal(run.applied.t, run.t)
    assert [m for _, m in run.modes] == ["swing_up", "balance"]
    assert topic_counts(p) == {"/sip/joint_states": K, "/sip/applied_voltage": K, "/sip/mode": 2}


def test_analyze_ros2_bag(tmp_path):
    p = tmp_path / "rec"
    _ros2_mcap(p)
    res = subprocess.run(
        [sys.executable, "-m", "sip_control.cli", "analyze", str(p)], cwd=REPO,
        env={**os.environ, "PYTHONPATH": str(REPO)}, capture_output=True, text=True, timeout=120,
    )
    assert res.returncode == 0, res.stderr
    assert "window: balance" in res.stdout
    assert "swing-up: from 0.000 s, caught after 0.200 s" in res.stdout


def test_truncated_zstd_mcap_recovers_whole_chunks(tmp_path):
    p = tmp_path / "rec"
    X, _ = _ros2_mcap(p, chunk_size=4096)
    f = next(p.glob("*.mcap"))
    os.truncate(f, int(f.stat().st_size * 0.6))
    with pytest.raises(BagError, match="recover"):
        read_run(p)
    run = read_run(p, recover=True)
    n = len(run.t)
    assert 0 < n < K
    np.testing.assert_array_equal(run.X, X[:n])


def test_split_mcap_bag_with_own_channel_ids(tmp_path):
    """Two files of one bag (``--max-bag-duration``), each numbering its channels anew."""
    from mcap.writer import CompressionType, Writer

    msgs, X, _ = _messages()
    p = tmp_path / "split"
    p.mkdir()
    ts = bag.typestore()
    halves = [msgs[: len(msgs) // 2], msgs[len(msgs) // 2 :]]
    names = []
    for i, part in enumerate(halves):
        names.append(f"split_{i}.mcap")
        with open(p / names[-1], "wb") as f:
            w = Writer(f, compression=CompressionType.NONE)
            w.start(profile="ros2", library="test")
            chans = {}
            order = TOPICS if i == 0 else TOPICS[::-1]  # so the ids differ between files
            for name, typ, _, _ in order:
                msgdef, _ = ts.generate_msgdef(typ, ros_version=2)
                chans[name] = w.register_channel(name, "cdr", w.register_schema(typ, "ros2msg", msgdef.encode()))
            for topic, ns, raw in part:
                w.add_message(chans[topic], log_time=ns, data=raw, publish_time=ns)
            w.finish()
    meta = _metadata(9, "mcap", names[0], _counts(msgs), 0, 1).replace(
        f"  relative_file_paths:\n    - {names[0]}", f"  relative_file_paths:\n    - {names[0]}\n    - {names[1]}")
    (p / "metadata.yaml").write_text(meta)
    run = read_run(p)
    np.testing.assert_array_equal(run.X, X)
    np.testing.assert_allclose(run.applied.value, 0.1 * np.arange(K))
    assert [m for _, m in run.modes] == ["swing_up", "balance"]
