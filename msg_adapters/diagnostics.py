"""``diagnostic_msgs/DiagnosticArray`` for ``/diagnostics``."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from .joint_state import sec_to_stamp

__all__ = ["OK", "WARN", "ERROR", "STALE", "diagnostic_array", "status_values"]

OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR
STALE = DiagnosticStatus.STALE


def diagnostic_array(
    t: float, name: str, level: bytes | int, message: str, values: Mapping[str, Any], hardware_id: str = "sip"
) -> DiagnosticArray:
    """One status in a DiagnosticArray.

    Parameters
    ----------
    t : float
        Stamp (s).
    name : str
        Name of the reporting component, e.g. ``"sip/plant_sim"``.
    level : bytes or int
        ``OK``, ``WARN``, ``ERROR`` or ``STALE``.
    message : str
        Human-readable summary.
    values : mapping
        Key/value pairs; values are written with ``str``.
    """
    status = DiagnosticStatus(
        level=level if isinstance(level, bytes) else bytes([level]),
        name=name, message=message, hardware_id=hardware_id,
        values=[KeyValue(key=str(k), value=str(v)) for k, v in values.items()],
    )
    arr = DiagnosticArray(status=[status])
    arr.header.stamp = sec_to_stamp(t)
    return arr


def status_values(arr: Any, name: str) -> dict[str, str] | None:
    """The key/values of the status called ``name`` in a DiagnosticArray, or None."""
    for s in arr.status:
        if s.name == name:
            return {kv.key: kv.value for kv in s.values}
    return None
