"""The umbrella command ``sip``: one subcommand per module of :mod:`sip_control.commands`.

Each command module defines ``HELP`` (one line), ``add_arguments(parser)``
and ``run(args) -> int``; heavy imports happen inside ``run`` so that
``sip --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from typing import NoReturn

from sip_control.commands._units import accept_negative_quantities

# name -> module; listed in the order a newcomer meets them.
COMMANDS = {
    "linearize": "sip_control.commands.linearize",
    "simulate": "sip_control.commands.simulate",
    "bench": "sip_control.commands.bench",
    "region": "sip_control.commands.region",
    "calibrate": "sip_control.commands.calibrate",
    "report": "sip_control.commands.report",
    "emulate": "sip_control.commands.emulate",
    "analyze": "sip_control.commands.analyze",
    "launch": "sip_control.commands.launch",
    "demo": "sip_control.commands.demo",
    "bench-loop": "sip_control.commands.bench_loop",
    "faults": "sip_control.commands.faults",
    "soak": "sip_control.commands.soak",
    "bench-bridge": "sip_control.commands.bench_bridge",
    "swingup-robustness": "sip_control.commands.robustness",
    "catch-region": "sip_control.commands.catch_region",
    # ros2-style: the same words as the ros2 CLI (`ros2 param set ...` is `sip param set ...`)
    "param": "sip_control.commands.param",
    "service": "sip_control.commands.service",
    "topic": "sip_control.commands.topic",
    "node": "sip_control.commands.node",
    "watch": "sip_control.commands.watch",
}


def _version() -> str:
    """The installed package's version (package.xml and setup.py give the same)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("sip_control")
    except PackageNotFoundError:
        return "(not installed)"


class Parser(argparse.ArgumentParser):
    """An argparse parser whose usage errors are one line, ``sip <cmd>: error: ...``, exit status 2.

    The subcommands' parsers are of this class too (argparse makes them of the parent's), so every
    option that argparse refuses (an unknown choice, a bad quantity, a missing value) reads the same
    as the errors the commands report themselves; ``sip <cmd> --help`` gives the usage.
    """

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)
        accept_negative_quantities(self)  # --initial-state 0 -5deg 0 0

    def error(self, message: str) -> NoReturn:
        """Print ``<prog>: error: <message>`` on one line to stderr and exit with status 2."""
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())}\n")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The ``sip`` parser; with ``only``, just that subcommand's module is imported."""
    parser = Parser(prog="sip", description="Swing up and balance a pendulum on a cart.")
    parser.add_argument("--version", action="version", version=f"sip {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module_name in COMMANDS.items():
        if only is not None and name != only:
            continue
        module = importlib.import_module(module_name)
        p = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(_run=module.run, _parser=p)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(only=argv[0] if argv and argv[0] in COMMANDS else None)
    args, extra = parser.parse_known_args(argv)
    if extra:  # reported by the subcommand's parser: "sip <cmd>: error: unrecognized arguments: ..."
        getattr(args, "_parser", parser).error(f"unrecognized arguments: {' '.join(extra)}")
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    from msg_adapters.network import apply_env_defaults

    apply_env_defaults(os.environ)  # this process's own ROS contexts (probes) join the nodes' graph
    try:
        code = int(args._run(args) or 0)
        sys.stdout.flush()  # here, so that a closed pipe is caught below and not at exit
        return code
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        if not stdout_gone():
            raise  # another pipe: an error of the command
        # the reader of stdout went away (`sip soak | head`): no traceback; the rest goes nowhere
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141  # as a shell reports a process ended by SIGPIPE


def stdout_gone() -> bool:
    """Whether this process's stdout is a pipe whose reader has gone (the write end polls as an error)."""
    import select

    try:
        poll = select.poll()
        poll.register(sys.stdout.fileno(), select.POLLOUT)
        return any(ev & (select.POLLERR | select.POLLHUP) for _, ev in poll.poll(0))
    except (OSError, ValueError, AttributeError):  # not a file (captured, replaced): not a closed pipe
        return False


if __name__ == "__main__":
    sys.exit(main())
