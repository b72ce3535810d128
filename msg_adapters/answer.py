"""A controller's answer carries which state it answers: a tag in the lowest bits of the voltage.

The controllers answer every state with one ``std_msgs/Float64`` (V), a
message with no stamp and no sender. The supervisor pairs answers with
states by their place in each controller's stream
(:mod:`sip_control.state_gate`), and the DDS layer here cannot tell it who
sent a message (no publisher GID in rclpy's message info). So the answer
itself says which state it answers: the lowest :data:`TAG_BITS` bits of its
IEEE-754 significand are replaced by a tag of the answered state's stamp
(:func:`state_tag`). The supervisor forwards a controller's answer to
state k only if it carries state k's tag (:func:`carries`); an answer from
any other process (which knows nothing of the tag), or one paired with the
wrong state, fails the check with probability ``1 - 2**-TAG_BITS`` and is
never applied.

The cost: a tagged voltage differs from the law's by at most
``2**-(52 - TAG_BITS)`` of its magnitude (1.5e-11 relative, 1.5e-10 V at
10 V), far below the amplifier's resolution. An exact 0 V becomes a
subnormal number (below 1e-319 V). NaN and inf are left as they are: the
supervisor faults on a non-finite answer whatever state it answers.

Pure Python: no ROS import; :func:`state_tag` reads ``msg.header.stamp``
of any JointState-like object (:func:`msg_adapters.joint_state.stamp_to_ns`).
"""

from __future__ import annotations

import math
import struct
from typing import Any

import numpy as np

from .joint_state import stamp_to_ns

__all__ = ["TAG_BITS", "carries", "stamp_tag", "stamp_tags", "state_tag", "tag_answer", "value_tag", "value_tags"]

#: Bits of the significand that carry the tag.
TAG_BITS = 16
_MASK = (1 << TAG_BITS) - 1
_U64 = 0xFFFF_FFFF_FFFF_FFFF


def stamp_tag(stamp_ns: int) -> int:
    """The tag of a state stamped ``stamp_ns`` (integer nanoseconds): ``TAG_BITS`` bits.

    The top bits of the SplitMix64 finalizer of the stamp: neighbouring stamps get unrelated tags.
    """
    z = (int(stamp_ns) + 0x9E3779B97F4A7C15) & _U64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _U64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _U64
    return (z ^ (z >> 31)) >> (64 - TAG_BITS)


def stamp_tags(stamp_ns: np.ndarray) -> np.ndarray:
    """:func:`stamp_tag` of every stamp of an array (int64 ns), vectorized (uint64 wraps as the ``& _U64`` does)."""
    z = np.asarray(stamp_ns, dtype=np.int64).astype(np.uint64) + np.uint64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return (z ^ (z >> np.uint64(31))) >> np.uint64(64 - TAG_BITS)


def value_tags(values: np.ndarray) -> np.ndarray:
    """The lowest ``TAG_BITS`` significand bits of every float64 of an array (uint64): what :func:`carries` reads."""
    return np.ascontiguousarray(values, dtype=np.float64).view(np.uint64) & np.uint64(_MASK)


def state_tag(msg: Any) -> int:
    """The tag of a JointState's ``header.stamp``."""
    return stamp_tag(stamp_to_ns(msg.header.stamp))


def _bits(u: float) -> int:
    return struct.unpack("<Q", struct.pack("<d", u))[0]


def tag_answer(u: float, tag: int, limit: float | None = None) -> float:
    """``u`` (V) with ``tag`` in its lowest ``TAG_BITS`` significand bits; NaN and inf unchanged.

    With ``limit`` (V) and ``|u| <= limit``, the tagged value stays within it too: a value at the limit
    (a clamped one) is tagged below it rather than above, so that a plant clipping at the same limit does
    not count it as clipped.
    """
    u = float(u)
    if not math.isfinite(u):
        return u
    bits = (_bits(u) & ~_MASK) | (tag & _MASK)
    v = struct.unpack("<d", struct.pack("<Q", bits))[0]
    if limit is not None and abs(v) > limit >= abs(u) and bits & 0x7FF0_0000_0000_0000:
        v = struct.unpack("<d", struct.pack("<Q", bits - (1 << TAG_BITS)))[0]  # same tag, one step nearer 0
    return v


def value_tag(value: float) -> int:
    """The tag a finite ``value`` carries: its lowest ``TAG_BITS`` significand bits (:func:`value_tags` of one)."""
    return _bits(float(value)) & _MASK


def carries(value: float, tag: int) -> bool:
    """Whether ``value`` carries ``tag``; a non-finite value carries every tag (see the module docstring)."""
    value = float(value)
    return not math.isfinite(value) or value_tag(value) == (tag & _MASK)
