"""The ``main()`` of every node: init, spin, clean exit on Ctrl-C or shutdown."""

from __future__ import annotations

import sys
from collections.abc import Callable

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.node import Node

RCLError = rclpy_implementation.RCLError

__all__ = ["spin_node"]


def spin_node(factory: Callable[[], Node], args: list[str] | None = None) -> int:
    """Build a node and spin it until Ctrl-C, SIGTERM or an external shutdown.

    A configuration error while building the node (a ``ValueError`` such as
    :class:`sip_plant.params.ParameterError`) is reported in one line on
    stderr, not as a traceback.

    Parameters
    ----------
    factory : callable
        Builds the node (after ``rclpy.init``).
    args : list of str, optional
        Command line (``--ros-args ...``); default ``sys.argv``.

    Returns
    -------
    int
        Exit status: 0 after a clean shutdown, 2 for a configuration error.
    """
    try:
        rclpy.init(args=args)
    except RCLError as e:  # e.g. a params file rcl cannot parse
        print(f"error: {e}", file=sys.stderr)
        return 2
    node = None
    status = 0
    try:
        node = factory()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:
        if rclpy.ok():
            raise
        # SIGINT shut the context down while a message was being taken: a clean stop all the same
    except (ValueError, ParameterException) as e:  # e.g. a value of the wrong type in the params file
        print(f"error: {e}", file=sys.stderr)
        status = 2
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if close is not None:
                close()
            node.destroy_node()
        rclpy.try_shutdown()
    return status
