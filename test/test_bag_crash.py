"""A bag whose writer is killed (SIGKILL) is read by the standard readers up to its last flush."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from msg_adapters.bag import BagError, read_run

REPO = Path(__file__).resolve().parent.parent

WRITER = textwrap.dedent("""
    import os, signal, sys
    import numpy as np
    from msg_adapters.bag import BagWriter, joint_state_bytes, float64_bytes
    bag = BagWriter(sys.argv[1], storage=sys.argv[2])
    bag.add_topic("/sip/joint_states", "sensor_msgs/msg/JointState")
    bag.add_topic("/sip/voltage", "std_msgs/msg/Float64")
    t = 0.0
    for batch, flush in ((300, True), (200, True), (150, False)):
        for _ in range(batch):
            t += 0.002
            ns = int(t * 1e9)
            bag.write("/sip/joint_states", ns, joint_state_bytes(t, np.array([0.0, 0.01, 0.0, 0.0])))
            bag.write("/sip/voltage", ns, float64_bytes(1.0))
        if flush:
            bag.flush()
    os.kill(os.getpid(), signal.SIGKILL)
""")


def _killed_bag(tmp_path: Path, storage: str) -> Path:
    bag = tmp_path / "bag"
    r = subprocess.run([sys.executable, "-c", WRITER, str(bag), storage], cwd=REPO, capture_output=True,
                       text=True, timeout=60, env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"})
    assert r.returncode == -9, r.stderr
    return bag


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_rosbags_reads_the_killed_bag_up_to_the_last_flush(tmp_path, storage):
    from rosbags.rosbag2 import Reader

    bag = _killed_bag(tmp_path, storage)
    with Reader(bag) as reader:
        n = sum(1 for c, _, _ in reader.messages() if c.topic == "/sip/joint_states")
    assert n == 500  # the two flushed batches; the unflushed 150 are lost


def test_mcap_ros2_reads_the_killed_bag_up_to_the_last_flush(tmp_path):
    from mcap_ros2.reader import read_ros2_messages

    bag = _killed_bag(tmp_path, "mcap")
    (mcap,) = bag.glob("*.mcap")
    msgs = [m for m in read_ros2_messages(str(mcap)) if m.channel.topic == "/sip/joint_states"]
    assert len(msgs) == 500
    assert abs(msgs[-1].ros_msg.header.stamp.sec + msgs[-1].ros_msg.header.stamp.nanosec * 1e-9 - 1.0) < 1e-6


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_sip_reads_the_killed_bag_up_to_the_last_flush_with_recovery(tmp_path, storage):
    """``sip analyze`` says the bag was not closed, and reads it with ``--recover``."""
    bag = _killed_bag(tmp_path, storage)
    with pytest.raises(BagError, match="not closed"):
        read_run(bag)
    run = read_run(bag, recover=True)
    assert len(run.t) == 500 and run.recovered


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_the_killed_bags_metadata_reads_the_same_in_every_yaml_reader(tmp_path, storage):
    """The provisional ``metadata.yaml`` (JSON, i.e. YAML flow style): PyYAML (YAML 1.1) and ruamel (1.2) agree."""
    import yaml
    from ruamel.yaml import YAML

    text = (_killed_bag(tmp_path, storage) / "metadata.yaml").read_text()
    a, b = yaml.safe_load(text), YAML(typ="safe").load(text)
    assert a == b
    info = a["rosbag2_bagfile_information"]
    assert info["message_count"] == 1000
    assert {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]} == {
        "/sip/joint_states": 500, "/sip/voltage": 500}
