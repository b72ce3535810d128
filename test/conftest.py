"""Shared fixtures.

``ros_env`` gives each test that starts ROS processes a ROS_DOMAIN_ID of its
own, held by a file lock for the test's duration, so that concurrent test
runs on one machine never talk to each other; discovery stays on localhost.
The tests of one run take the domains in turn (each test the next free one
after the previous test's), so that processes a failed test leaves behind
are not on the domain of the tests that follow it.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
_LOCK_DIR = Path(tempfile.gettempdir()) / "sip_control_domains"
#: The domains the tests take: 1..100 but 42 (the project's default, where a user's graph runs; 0 is ROS's).
#: A participant's ports are 7400 + 250 d + 10 + 2 p (+1 for user data) for participant index p, the next
#: index taken when a port is in use. Up to domain 100 they stay below Linux's ephemeral range (32768-60999),
#: where any process's transient sockets take ports, with room for over 120 participants; near the top of the
#: port space there is little (domain 232: 62, then "Calculated port number is too high", a node that exits at
#: its start: seen once in a full run, on an unknown domain of 1..232).
_DOMAINS = [d for d in range(1, 101) if d != 42]


#: Where this process's next search for a free domain starts (an index into _DOMAINS).
_next = [os.getpid() % len(_DOMAINS)]


def _claim_domain():
    _LOCK_DIR.mkdir(exist_ok=True)
    start = _next[0]
    for i in range(len(_DOMAINS)):
        k = (start + i) % len(_DOMAINS)
        fh = open(_LOCK_DIR / f"{_DOMAINS[k]}.lock", "w")
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()
            continue
        _next[0] = (k + 1) % len(_DOMAINS)
        return _DOMAINS[k], fh
    raise RuntimeError("no free ROS_DOMAIN_ID for the test")


def _node_env(dom: int) -> dict[str, str]:
    """The variables a sip node sets for itself (localhost, UDP loopback, the profiles), on domain ``dom``."""
    from msg_adapters.network import apply_env_defaults

    env = {"ROS_DOMAIN_ID": str(dom), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    apply_env_defaults(env)
    return env


@pytest.fixture
def ros_env(monkeypatch):
    """Environment for ROS processes of one test: own domain, localhost only.

    Sets the variables in this process too (for in-process rclpy contexts)
    and returns a copy of ``os.environ`` to pass to subprocesses.
    """
    dom, fh = _claim_domain()
    for k, v in _node_env(dom).items():
        monkeypatch.setenv(k, v)
    monkeypatch.setenv("PYTHONUNBUFFERED", "1")
    try:
        yield dict(os.environ)
    finally:
        fh.close()


@pytest.fixture(scope="module")
def ros_env_module():
    """:func:`ros_env` for a module whose tests share one node graph (the fault groups)."""
    dom, fh = _claim_domain()
    with pytest.MonkeyPatch.context() as mp:
        for k, v in _node_env(dom).items():
            mp.setenv(k, v)
        mp.setenv("PYTHONUNBUFFERED", "1")
        try:
            yield dict(os.environ)
        finally:
            fh.close()


def pytest_collection_modifyitems(items) -> None:
    """A test of the running node graph (``ros``) may run once more, but only for a failure of the middleware.

    The failures that are rerun are the patterns ``only_rerun`` of pyproject.toml (a participant or an rcl
    context that could not be created, a graph that never started); an ``AssertionError`` never is
    (``rerun_except``), so a lost message, a node that does not stop or a late fault fails the run.
    """
    for item in items:
        if item.get_closest_marker("ros") and not item.get_closest_marker("flaky"):
            item.add_marker(pytest.mark.flaky(reruns=1))
