"""The sip_control node graph on a ROS 2 install: ``ros2 launch sip_control sip.launch.py``.

The same graph as ``sip launch``: plant_sim, stabilizer, supervisor, and the
recorder (``record:=true``), all with the package's ``config/sip.yaml``.
The launch ends when the plant finishes its ``duration``.

Arguments: ``params_file``, ``clock`` (realtime | lockstep), ``rate`` (Hz),
``duration`` (s, 0 = until Ctrl-C), ``initial_state`` ("[x, alpha, xdot,
alphadot]"), ``method``, ``record`` (true | false), ``bag``, ``storage``,
``swingup`` (true when the swing-up node is installed and wanted).
"""

from __future__ import annotations

import os

import yaml
from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription

PACKAGE = "sip_control"


def _nodes(context):
    def arg(name: str) -> str:
        return LaunchConfiguration(name).perform(context)

    params = arg("params_file")
    lockstep = arg("clock") == "lockstep"
    record = arg("record").lower() == "true"
    swingup = arg("swingup").lower() == "true"
    sim_time = {"use_sim_time": lockstep}
    rec = 1 if record else 0
    listeners = 2 + rec + (1 if swingup else 0)
    wait = {"/sip/voltage": 1 + rec, "/sip/stabilizer/voltage": 1 + rec}
    if swingup:
        wait["/sip/swingup/voltage"] = 1 + rec
    if record:
        wait.update({"/sip/applied_voltage": 1, "/sip/mode": 1})

    plant = Node(
        package=PACKAGE, executable="plant_sim", name="plant_sim", output="screen",
        parameters=[params, {
            "clock": arg("clock"),
            "rate": float(arg("rate")),
            "duration": float(arg("duration")),
            "initial_state": [float(v) for v in yaml.safe_load(arg("initial_state"))],
            "start_subscribers": listeners,
            "start_topics": [f"{t}={n}" for t, n in wait.items()],
            "start_settle": 1.0 if lockstep else 0.5,
            "lockstep_timeout": 30.0,
        }],
    )
    stab = {"method": arg("method")} if arg("method") else {}
    actions = [
        plant,
        Node(package=PACKAGE, executable="stabilizer", name="stabilizer", output="screen",
             parameters=[params, sim_time, stab]),
        Node(package=PACKAGE, executable="supervisor", name="supervisor", output="screen",
             parameters=[params, sim_time, {"autostart": True, "swing_up": swingup,
                                            "controller_timeout": 10.0 if lockstep else 0.5}]),
        RegisterEventHandler(OnProcessExit(target_action=plant, on_exit=[EmitEvent(event=Shutdown())])),
    ]
    if swingup:
        actions.append(Node(package=PACKAGE, executable="swingup", name="swingup", output="screen",
                            parameters=[params, sim_time]))
    if record:
        rp = {"storage": arg("storage")}
        if arg("bag"):
            rp["output"] = arg("bag")
        actions.append(Node(package=PACKAGE, executable="recorder", name="recorder", output="screen",
                            parameters=[params, rp]))
    return actions


def generate_launch_description() -> LaunchDescription:
    """The launch arguments and the nodes."""
    share = get_package_share_directory(PACKAGE)
    return LaunchDescription([
        DeclareLaunchArgument("params_file", default_value=os.path.join(share, "config", "sip.yaml")),
        DeclareLaunchArgument("clock", default_value="realtime", choices=["realtime", "lockstep"]),
        DeclareLaunchArgument("rate", default_value="500.0"),
        DeclareLaunchArgument("duration", default_value="0.0"),
        DeclareLaunchArgument("initial_state", default_value="[0.0, 0.17453292519943295, 0.0, 0.0]"),
        DeclareLaunchArgument("method", default_value=""),
        DeclareLaunchArgument("record", default_value="true", choices=["true", "false"]),
        DeclareLaunchArgument("bag", default_value=""),
        DeclareLaunchArgument("storage", default_value="mcap", choices=["mcap", "sqlite3"]),
        DeclareLaunchArgument("swingup", default_value="false", choices=["true", "false"]),
        OpaqueFunction(function=_nodes),
    ])
