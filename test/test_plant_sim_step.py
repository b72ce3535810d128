"""plant_sim's late tick: every period it integrates has its applied voltage on /sip/applied_voltage.

With the amplifier's delay of the shipped config (one sample), the voltage applied in a period is the
command of the period before. A tick that integrates several periods (it came late) applies a different
voltage in its first period than in the others; the record of the motor must say so, one sample per period.
"""

from __future__ import annotations

import pytest

rclpy = pytest.importorskip("rclpy")


class _Recorded:
    """Stands in for a publisher: keeps the data of what is published."""

    def __init__(self) -> None:
        self.data: list[float] = []

    def publish(self, msg) -> None:
        self.data.append(msg.data)


@pytest.fixture
def plant(ros_env):
    from sip_plant.nodes.plant_sim import PlantSimNode

    rclpy.init(args=[])
    node = PlantSimNode()
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.shutdown()


def test_a_late_tick_publishes_one_applied_voltage_per_period(plant):
    assert plant.plant.delay_samples == 1  # the shipped amplifier
    plant.pub_applied = _Recorded()
    plant.u = 2.0
    plant.step(1)          # applies the 0 V queued before any command
    plant.u = 3.0
    plant.step(3)          # late: three periods; 2 V (the delayed command), then 3 V twice
    plant.u = 100.0
    plant.step(1)          # 3 V; the 100 V command is saturated and queued
    assert plant.pub_applied.data == [0.0, 2.0, 3.0, 3.0, 3.0]
    assert plant.k == 5
    assert plant.plant.next_applied(0.0) == plant.limits.voltage


class _Kept:
    """Stands in for a publisher: keeps the messages."""

    def __init__(self) -> None:
        self.msgs: list = []

    def publish(self, msg) -> None:
        self.msgs.append(msg)


def test_a_new_writers_first_command_is_refused_while_the_writer_count_still_says_one(plant):
    """The race a count of writers cannot close (docs/safety.md): the reader still counts one writer, the
    commander, when another process's first command arrives. The command carries no state's answer tag:
    refused, 0 V held; the commander's next answer, tagged with the newest state, is taken."""
    from std_msgs.msg import Float64

    from msg_adapters.answer import state_tag, tag_answer
    from sip_plant.startgate import Endpoint

    plant.pub_applied, plant.pub_state.pub = _Recorded(), _Kept()
    plant.sub_voltage = type("Sub", (), {"get_publisher_count": lambda self: 1})()
    plant.cmd_check.set_commander("supervisor")
    plant.cmd_check.on_matched(1)
    assert plant.cmd_check.on_graph([Endpoint("supervisor", "/", (1,))]).ok
    def tick() -> None:   # the real-time tick's two calls, without its wall clock
        plant.u = plant.envelope_output(None)
        plant.step(1)

    plant.publish_state()
    plant.on_voltage(Float64(data=tag_answer(2.0, state_tag(plant.pub_state.pub.msgs[-1]))))
    assert plant.env.u == pytest.approx(2.0)
    tick()
    plant.on_voltage(Float64(data=7.77))   # the rogue's, its writer not counted yet
    assert plant.env.u == 0.0 and plant.answers.refused == 1 and plant.env.counts.refused == 1
    tick()
    plant.on_voltage(Float64(data=tag_answer(-1.5, state_tag(plant.pub_state.pub.msgs[-1]))))
    tick()
    tick()
    # one sample of delay: 0 V queued before, 2 V, the refused command's 0 V, then -1.5 V
    assert plant.pub_applied.data == pytest.approx([0.0, 2.0, 0.0, -1.5], abs=1e-9)
    assert plant.summary()["untagged"] == 1
