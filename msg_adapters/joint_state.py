"""``sensor_msgs/JointState`` <-> the state vector ``X = [x, alpha, xdot, alphadot]``.

The layout (DESIGN.md, topic ``/sip/joint_states``):

==========  ====================  ===============================
field       index 0 (``cart``)    index 1 (``pendulum``)
==========  ====================  ===============================
name        ``"cart"``            ``"pendulum"``
position    ``x`` (m)             ``alpha`` (rad, 0 upright, wrapped to (-pi, pi])
velocity    ``xdot`` (m/s)        ``alphadot`` (rad/s)
effort      ``Fc`` (N), (2.32)    ``0`` (the pendulum is not driven)
==========  ====================  ===============================

``header.stamp`` is the plant's time of the sample. The decoder accepts the
joints in either order (it finds them by name) and tolerates an empty
``effort`` (as a real driver may send), but rejects anything that does not
give four finite numbers.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from sensor_msgs.msg import JointState

from sip_plant.model import wrap_angle

__all__ = ["JOINT_NAMES", "MessageError", "state_to_msg", "msg_to_state", "try_msg_to_state", "stamp_to_sec",
           "sec_to_stamp"]

JOINT_NAMES = ("cart", "pendulum")


class MessageError(ValueError):
    """A message does not have the layout or values the project expects."""


def sec_to_stamp(t: float) -> Time:
    """A ``builtin_interfaces/Time`` for ``t`` seconds (t >= 0), rounded to the nanosecond."""
    ns = int(round(t * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def stamp_to_sec(stamp: Any) -> float:
    """Seconds of a ``builtin_interfaces/Time``."""
    return stamp.sec + stamp.nanosec * 1e-9


def state_to_msg(X: np.ndarray, t: float, Fc: float = 0.0) -> JointState:
    """Encode a state as a JointState.

    Parameters
    ----------
    X : array_like, shape (4,)
        ``[x, alpha, xdot, alphadot]`` (m, rad, m/s, rad/s); alpha is
        wrapped to (-pi, pi] here.
    t : float
        Time of the sample (s), written to ``header.stamp``.
    Fc : float
        Motor force on the cart, (2.32) (N).

    Returns
    -------
    sensor_msgs.msg.JointState
    """
    x, a, xd, ad = (float(v) for v in X)
    msg = JointState()
    msg.header.stamp = sec_to_stamp(t)
    msg.name = list(JOINT_NAMES)
    if not -math.pi < a <= math.pi:  # leave angles in range untouched: the round trip is exact
        a = float(wrap_angle(a))
    msg.position = [x, a]
    msg.velocity = [xd, ad]
    msg.effort = [float(Fc), 0.0]
    return msg


def msg_to_state(msg: Any, allow_nonfinite: bool = False) -> tuple[float, np.ndarray]:
    """Decode and validate a JointState.

    Parameters
    ----------
    msg : sensor_msgs.msg.JointState
    allow_nonfinite : bool
        Return NaN or infinite values instead of rejecting them (for the
        supervisor, which treats them as a fault rather than a broken message).

    Returns
    -------
    t : float
        ``header.stamp`` (s).
    X : ndarray, shape (4,)
        ``[x, alpha, xdot, alphadot]``.

    Raises
    ------
    MessageError
        Wrong or missing joint names, arrays of the wrong length, or
        non-finite values; the message says which.
    """
    names = list(msg.name)
    idx = []
    for joint in JOINT_NAMES:
        if names.count(joint) != 1:
            raise MessageError(f"JointState: expected joint names {list(JOINT_NAMES)}, got {names}")
        idx.append(names.index(joint))
    n = len(names)
    for field in ("position", "velocity"):
        if len(getattr(msg, field)) != n:
            raise MessageError(f"JointState: {field} has {len(getattr(msg, field))} values for {n} names")
    if len(msg.effort) not in (0, n):
        raise MessageError(f"JointState: effort has {len(msg.effort)} values for {n} names")
    i, j = idx
    vals = (msg.position[i], msg.position[j], msg.velocity[i], msg.velocity[j])
    if not allow_nonfinite and not all(math.isfinite(v) for v in vals):
        raise MessageError(f"JointState: non-finite value in {vals}")
    return stamp_to_sec(msg.header.stamp), np.array(vals, dtype=float)


def try_msg_to_state(msg: Any, allow_nonfinite: bool = False) -> tuple[float, np.ndarray] | None:
    """:func:`msg_to_state`, returning None for a broken message (for counting drops)."""
    try:
        return msg_to_state(msg, allow_nonfinite)
    except (MessageError, TypeError, AttributeError):
        return None
