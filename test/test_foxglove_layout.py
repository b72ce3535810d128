"""config/foxglove_layout.json refers only to what the graph serves: panels, channels, fields, services.

The layout is not opened in the Foxglove app here (no display); these checks hold it against the bridge's
channels and JSON schemas (live) and the ROS message definitions (a bag opened in Foxglove).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from msg_adapters import foxglove_json as FJ
from msg_adapters import topics as T
from msg_adapters.ros.watch import SUPERVISOR_SERVICE

LAYOUT = Path(__file__).resolve().parent.parent / "config" / "foxglove_layout.json"
#: A message path as Foxglove's panels write it: topic, then a field, optionally one array index.
PATH = re.compile(r"^(?P<topic>/[\w/]+)\.(?P<field>\w+)(\[(?P<index>\d+)\])?$")


def _layout() -> dict:
    return json.loads(LAYOUT.read_text())


def _tree_ids(node) -> list[str]:
    if isinstance(node, str):
        return [node]
    assert set(node) >= {"first", "second"}, node
    return _tree_ids(node["first"]) + _tree_ids(node["second"])


def _paths(layout: dict) -> list[str]:
    return [p["value"] for panel in layout["configById"].values() for p in panel.get("paths", [])]


def test_every_panel_of_the_layout_is_configured_and_shown():
    d = _layout()
    shown = _tree_ids(d["layout"])
    assert len(shown) == len(set(shown))
    assert set(shown) == set(d["configById"])


def test_every_plotted_path_is_a_field_of_a_relayed_channel_or_of_the_recorded_message():
    from sip_control.nodes.foxglove_bridge import RELAYED
    from sip_control.nodes.recorder import message_class

    paths = _paths(_layout())
    assert paths
    for path in paths:
        m = PATH.match(path)
        assert m, f"{path}: not a topic.field path"
        topic, field, index = m["topic"], m["field"], m["index"]
        assert topic in RELAYED, f"{path}: {topic} is not relayed"
        kind = T.TOPICS[topic].type
        live = FJ.SCHEMAS[kind]["properties"]
        ros = message_class(kind).get_fields_and_field_types()
        if index is None:
            assert field in live or field in ros, f"{path}: no field {field} in {kind}"
        else:
            assert field in ros and ros[field].startswith("sequence<"), f"{path}: {field} of {kind} is no array"


def test_the_plots_show_x_alpha_and_the_voltages_live_and_from_a_bag():
    paths = set(_paths(_layout()))
    assert {"/sip/joint_states.x", "/sip/joint_states.alpha", "/sip/voltage.data", "/sip/mode.data"} <= paths
    assert {"/sip/joint_states.position[0]", "/sip/joint_states.position[1]"} <= paths


@pytest.mark.parametrize("op", ["start", "stop", "reset", "home"])
def test_the_service_buttons_call_the_supervisors_trigger_services(op):
    from sip_control.nodes.foxglove_bridge import TRIGGERS

    assert op in TRIGGERS
    (panel,) = [p for p in _layout()["configById"].values() if p.get("serviceName") == SUPERVISOR_SERVICE.format(op)]
    assert json.loads(panel["requestPayload"]) == {}  # std_srvs/srv/Trigger: an empty request
