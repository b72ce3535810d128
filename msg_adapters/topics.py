"""The topic contract of the node graph: every topic's name, type, QoS and publisher.

Pure data (no rclpy): the nodes, the recorder, the bag reader and the fault
suite take the names from here, so that a topic is named in one place.

QoS kinds (profiles in :mod:`msg_adapters.ros.qos`): ``control`` (reliable,
volatile, 200 deep), ``latched`` (reliable, transient local, depth 1),
``diagnostics`` (reliable, volatile, 10 deep).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "Topic", "TOPICS", "JOINT_STATE", "FLOAT64", "STRING", "DIAGNOSTIC_ARRAY",
    "STATE", "SWINGUP_VOLTAGE", "STABILIZER_VOLTAGE", "VOLTAGE", "APPLIED_VOLTAGE", "MODE", "DISTURBANCE",
    "DIAGNOSTICS", "CLOCK", "COMMAND_TOPICS", "PARAMETER_EVENTS", "ROSOUT", "PARAMETER_EVENT", "LOG",
    "RECORDED_ROS_TOPICS", "RECORDED",
]

JOINT_STATE = "sensor_msgs/msg/JointState"
FLOAT64 = "std_msgs/msg/Float64"
STRING = "std_msgs/msg/String"
DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"
CLOCK_TYPE = "rosgraph_msgs/msg/Clock"
PARAMETER_EVENT = "rcl_interfaces/msg/ParameterEvent"
LOG = "rcl_interfaces/msg/Log"

STATE = "/sip/joint_states"
SWINGUP_VOLTAGE = "/sip/swingup/voltage"
STABILIZER_VOLTAGE = "/sip/stabilizer/voltage"
VOLTAGE = "/sip/voltage"
APPLIED_VOLTAGE = "/sip/applied_voltage"
MODE = "/sip/mode"
DISTURBANCE = "/sip/disturbance"
DIAGNOSTICS = "/diagnostics"
CLOCK = "/clock"
PARAMETER_EVENTS = "/parameter_events"
ROSOUT = "/rosout"


@dataclass(frozen=True)
class Topic:
    """One topic of the graph.

    Attributes
    ----------
    name : str
    type : str
        ROS 2 type name (``pkg/msg/Type``).
    qos : str
        ``control``, ``latched`` or ``diagnostics``.
    publishers : tuple of str
        The nodes that publish it.
    what : str
        What it carries, in SI units.
    """

    name: str
    type: str
    qos: str
    publishers: tuple[str, ...]
    what: str


#: Every topic of the graph, in the order data flows (``/clock`` only in lockstep, not recorded).
TOPICS: dict[str, Topic] = {t.name: t for t in (
    Topic(STATE, JOINT_STATE, "control", ("plant_sim", "plant_bridge"),
          "the state [x (m), alpha (rad)], velocities, effort = motor force (N)"),
    Topic(SWINGUP_VOLTAGE, FLOAT64, "control", ("swingup",),
          "the swing-up law's voltage (V), tagged with its state (answer.py)"),
    Topic(STABILIZER_VOLTAGE, FLOAT64, "control", ("stabilizer",),
          "the stabilizer's voltage (V), tagged with its state (answer.py)"),
    Topic(VOLTAGE, FLOAT64, "control", ("supervisor",), "the motor command chosen by the supervisor (V)"),
    Topic(APPLIED_VOLTAGE, FLOAT64, "control", ("plant_sim", "plant_bridge"),
          "the voltage applied to the motor after the plant's limits (V)"),
    Topic(MODE, STRING, "latched", ("supervisor",), "the supervisor's mode"),
    Topic(DISTURBANCE, FLOAT64, "control", (), "a disturbance pulse for the plant (experiments)"),
    Topic(DIAGNOSTICS, DIAGNOSTIC_ARRAY, "diagnostics", ("plant_sim", "plant_bridge", "supervisor"),
          "faults, loop figures, the end of a run"),
    Topic(CLOCK, CLOCK_TYPE, "control", ("plant_sim",), "simulated time, lockstep only"),
)}

#: ROS 2's own topics that every run records too: the parameter changes (live tuning) and the nodes' logs.
RECORDED_ROS_TOPICS: dict[str, Topic] = {t.name: t for t in (
    Topic(PARAMETER_EVENTS, PARAMETER_EVENT, "parameter_events", ("every node",), "parameter declarations and changes"),
    Topic(ROSOUT, LOG, "rosout", ("every node",), "the nodes' log messages"),
)}

#: Every topic a run's bag holds, with its type (``/clock`` is not recorded).
RECORDED: dict[str, str] = {
    **{n: t.type for n, t in TOPICS.items() if n != CLOCK},
    **{n: t.type for n, t in RECORDED_ROS_TOPICS.items()},
}

#: The topics whose messages drive the motor: one publisher each, by design.
COMMAND_TOPICS = (VOLTAGE, STABILIZER_VOLTAGE, SWINGUP_VOLTAGE)
