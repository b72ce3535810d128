"""``std_msgs/Float64`` and ``std_msgs/String`` <-> Python values.

Voltages (``/sip/*/voltage``, V), the disturbance (``/sip/disturbance``) and
the supervisor's mode (``/sip/mode``) travel in these.
"""

from __future__ import annotations

import math
from typing import Any

from std_msgs.msg import Float64, String

from .joint_state import MessageError

__all__ = ["float_to_msg", "msg_to_float", "try_msg_to_float", "mode_to_msg", "msg_to_mode"]


def float_to_msg(value: float) -> Float64:
    """A Float64 carrying ``value``."""
    return Float64(data=float(value))


def msg_to_float(msg: Any) -> float:
    """The finite value of a Float64.

    Raises
    ------
    MessageError
        If the value is NaN or infinite.
    """
    v = float(msg.data)
    if not math.isfinite(v):
        raise MessageError(f"Float64: non-finite value {v!r}")
    return v


def try_msg_to_float(msg: Any) -> float | None:
    """:func:`msg_to_float`, returning None for a broken message."""
    try:
        return msg_to_float(msg)
    except (MessageError, TypeError, ValueError, AttributeError):
        return None


def mode_to_msg(mode: str) -> String:
    """A String carrying the supervisor's mode."""
    return String(data=str(mode))


def msg_to_mode(msg: Any) -> str:
    """The mode in a String."""
    return str(msg.data)
