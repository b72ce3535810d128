"""Bag writing and reading: round trips, Fast DDS padding, damaged bags."""

from __future__ import annotations

import os
import shutil

import numpy as np
import pytest

from msg_adapters import bag
from msg_adapters.bag import BagError, BagWriter, read_run, topic_counts, write_run_bag

STORAGES = ["mcap", "sqlite3"]


def _run_arrays(K: int = 1500, dt: float = 0.002, seed: int = 1):
    rng = np.random.default_rng(seed)
    t = 3.0 + dt * np.arange(K)
    X = rng.normal(size=(K, 4)) * [0.1, 0.2, 0.5, 2.0]
    Vm = rng.normal(size=K) * 3
    return t, X, Vm


@pytest.mark.parametrize("storage", STORAGES)
def test_round_trip_is_exact(tmp_path, storage):
    t, X, Vm = _run_arrays()
    applied = np.clip(Vm, -2, 2)
    Fc = 0.5 * Vm
    stab = Vm + 0.25
    modes = [(t[0], "idle"), (t[100], "balance"), (t[-1] + 1.0, "fault")]
    write_run_bag(
        tmp_path / "b", t, X, Vm, applied=applied, effort=Fc, stabilizer=stab, modes=modes, storage=storage
    )
    run = read_run(tmp_path / "b")
    assert run.storage == storage
    assert not run.recovered and run.warnings == []
    np.testing.assert_array_equal(run.X, X)
    np.testing.assert_allclose(run.t, t, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(run.effort, Fc)
    np.testing.assert_array_equal(run.command.value, Vm)
    np.testing.assert_array_equal(run.applied.value, applied)
    np.testing.assert_array_equal(run.stabilizer.value, stab)
    # unstamped commands are placed at the state they answer
    np.testing.assert_allclose(run.command.t, t, atol=1e-9)
    np.testing.assert_array_equal(run.Vm(), applied)
    assert [m for _, m in run.modes] == ["idle", "balance", "fault"]
    assert abs(run.modes[1][0] - t[100]) < 1e-9
    assert len(run.swingup) == 0
    assert run.counts == {
        "/sip/joint_states": len(t),
        "/sip/stabilizer/voltage": len(t),
        "/sip/voltage": len(t),
        "/sip/applied_voltage": len(t),
        "/sip/mode": 3,
    }
    assert topic_counts(tmp_path / "b") == run.counts


@pytest.mark.parametrize("storage", STORAGES)
def test_metadata_has_types_and_qos(tmp_path, storage):
    from rosbags.interfaces import QosDurability
    from rosbags.rosbag2 import Reader

    t, X, Vm = _run_arrays(50)
    write_run_bag(tmp_path / "b", t, X, Vm, modes=[(t[0], "idle")], storage=storage)
    with Reader(tmp_path / "b") as r:
        conns = {c.topic: c for c in r.connections}
    assert conns["/sip/joint_states"].msgtype == "sensor_msgs/msg/JointState"
    assert conns["/sip/mode"].msgtype == "std_msgs/msg/String"
    (q,) = conns["/sip/mode"].ext.offered_qos_profiles
    assert q.durability == QosDurability.TRANSIENT_LOCAL
    (q,) = conns["/sip/joint_states"].ext.offered_qos_profiles
    assert q.durability == QosDurability.VOLATILE


def _padded_joint_state(t: float, X, pad: bytes = b"\x60\x06\x0a\x52") -> bytes:
    """A JointState with empty effort as Fast DDS writes it: 4 pad bytes after it."""
    return bag.joint_state_bytes(t, X, effort=None) + pad


def test_strict_deserializer_rejects_padding():
    from rosbags.serde import SerdeError

    raw = _padded_joint_state(1.0, [0.1, 0.2, 0.3, 0.4])
    with pytest.raises(SerdeError, match="size mismatch"):
        bag.typestore().deserialize_cdr(raw, bag.JOINT_STATE)
    msg, padded = bag.decode(raw, bag.JOINT_STATE)
    assert padded
    assert list(msg.position) == [0.1, 0.2] and list(msg.velocity) == [0.3, 0.4]
    assert len(msg.effort) == 0


def test_padded_layout_matches_fast_dds():
    """The empty effort ends on a 4-byte length; the padding aligns to 8."""
    raw = bag.joint_state_bytes(0.0, [0, 0, 0, 0], effort=None)
    assert raw[-4:] == b"\x00\x00\x00\x00"  # effort length 0
    assert (len(raw) - 4) % 8 == 4  # CDR body (after the 4-byte header) is 4 short of alignment


@pytest.mark.parametrize("storage", STORAGES)
def test_padded_joint_states_are_read(tmp_path, storage):
    t, X, _ = _run_arrays(200)
    with BagWriter(tmp_path / "b", storage=storage) as w:
        w.add_topic("/sip/joint_states", bag.JOINT_STATE, [bag.default_qos("/sip/joint_states")])
        w.add_topic("/sip/voltage", bag.FLOAT64)
        for k in range(len(t)):
            ns = int(round(t[k] * 1e9))
            w.write("/sip/joint_states", ns, _padded_joint_state(t[k], X[k]))
            w.write("/sip/voltage", ns + 10, bag.float64_bytes(k))
        # one broken message: dropped and counted, not fatal
        w.write("/sip/joint_states", ns + 20, b"\x00\x01\x00\x00garbage")
    run = read_run(tmp_path / "b")
    np.testing.assert_array_equal(run.X, X)
    assert run.padded == len(t)
    assert np.all(np.isnan(run.effort))
    assert run.undecodable == {"/sip/joint_states": 1}
    assert run.counts["/sip/joint_states"] == len(t) + 1
    assert any("padding" in w for w in run.warnings)
    np.testing.assert_array_equal(run.command.value, np.arange(len(t)))


@pytest.mark.parametrize("storage", STORAGES)
def test_fast_dds_serialized_joint_states_are_read(tmp_path, storage):
    """Bytes from Fast DDS's own serializer (rmw_serialize), padding and all."""
    serialization = pytest.importorskip("rclpy.serialization")
    from sensor_msgs.msg import JointState

    raws = []
    for k in range(20):
        m = JointState(name=["cart", "pendulum"], position=[0.01 * k, -0.2], velocity=[0.5, float(k)])
        m.header.stamp.sec, m.header.stamp.nanosec = 7, 1000 * k
        raws.append(serialization.serialize_message(m))
    assert len(raws[0]) == len(bag.joint_state_bytes(0.0, [0, 0, 0, 0])) + 4
    with BagWriter(tmp_path / "b", storage=storage) as w:
        w.add_topic("/sip/joint_states", bag.JOINT_STATE)
        for k, raw in enumerate(raws):
            w.write("/sip/joint_states", k, raw)
    run = read_run(tmp_path / "b")
    assert run.padded == 20
    np.testing.assert_array_equal(run.X[:, 3], np.arange(20.0))
    np.testing.assert_allclose(run.t, 7 + 1e-6 * np.arange(20), atol=1e-12)


def _unclosed_copy(tmp_path, storage: str, flushed: int, pending: int):
    """A bag whose writer flushed after `flushed` states and then died."""
    src = tmp_path / "live"
    w = BagWriter(src, storage=storage)
    w.add_topic("/sip/joint_states", bag.JOINT_STATE)
    for k in range(flushed + pending):
        if k == flushed:
            w.flush()
        w.write("/sip/joint_states", k * 1000, bag.joint_state_bytes(k * 1e-3, [k, 0, 0, 0]))
    dead = tmp_path / "dead"
    shutil.copytree(src, dead)  # what a SIGKILL leaves on disk
    w.close()
    return dead


@pytest.mark.parametrize("storage", STORAGES)
def test_unclosed_bag_needs_recover_and_keeps_flushed(tmp_path, storage):
    dead = _unclosed_copy(tmp_path, storage, flushed=700, pending=300)
    with pytest.raises(BagError, match="not closed"):
        read_run(dead)
    run = read_run(dead, recover=True)
    assert run.recovered
    # everything flushed survives, in order; at most the unflushed tail is lost
    assert 700 <= len(run.t) <= 1000
    np.testing.assert_array_equal(run.X[:, 0], np.arange(len(run.t)))


def test_truncated_mcap_recovers_complete_records(tmp_path):
    t, X, Vm = _run_arrays(6000)
    write_run_bag(tmp_path / "b", t, X, Vm, storage="mcap")
    f = tmp_path / "b" / "b.mcap"
    os.truncate(f, f.stat().st_size * 2 // 3)
    with pytest.raises(BagError, match="truncated"):
        read_run(tmp_path / "b")
    run = read_run(tmp_path / "b", recover=True)
    assert 0 < len(run.t) < len(t)
    np.testing.assert_array_equal(run.X, X[: len(run.t)])
    assert any("incomplete record" in w for w in run.warnings)


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda p: None, "no such file"),
        (lambda p: p.mkdir(), "empty directory"),
        (lambda p: (p.mkdir(), (p / "notes.txt").write_text("hello")), "not a bag"),
        (lambda p: p.write_text("x"), "not a bag"),
        (lambda p: (p.mkdir(), (p / "metadata.yaml").write_text("a: [")), "metadata"),
    ],
)
def test_clear_errors(tmp_path, make, match):
    p = tmp_path / "x"
    make(p)
    with pytest.raises(BagError, match=match):
        read_run(p)


@pytest.mark.parametrize("storage", STORAGES)
def test_foreign_bag(tmp_path, storage):
    with BagWriter(tmp_path / "b", storage=storage) as w:
        w.add_topic("/chatter", bag.STRING)
        w.write("/chatter", 1, bag.string_bytes("hello"))
    with pytest.raises(BagError, match="no sensor_msgs/msg/JointState topic"):
        read_run(tmp_path / "b")
    assert topic_counts(tmp_path / "b") == {"/chatter": 1}
