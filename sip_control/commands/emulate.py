"""``sip emulate``: the cart's controller board, emulated behind a pseudo-terminal."""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import threading
import time
from pathlib import Path

from sip_control.commands._stabilizer_args import add_params_argument
from sip_control.commands._units import quantity, rt_priority_type
from sip_control.defaults import INITIAL_STATE_BOUNDS, RT_PRIORITY

HELP = "emulate the cart's controller board on a pseudo-terminal (for plant_bridge without hardware)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    bx, ba = INITIAL_STATE_BOUNDS[:2]
    p.add_argument("--port-link", metavar="PATH",
                   help="also make a symbolic link to the pty at PATH (an old link there is replaced)")
    p.add_argument("--alpha0", type=quantity("angle", ge=-ba, le=ba), default=math.pi, metavar="ALPHA",
                   help="initial pendulum angle, rad (SI; or suffixed: 180deg), 0 upright, within 2 pi "
                        "(default pi = 180deg, hanging)")
    p.add_argument("--x0", type=quantity("length", ge=-bx, le=bx), default=0.0, metavar="X",
                   help=f"initial cart position, m (or suffixed: 20mm), within the track +-{bx:g} m (default 0)")
    p.add_argument("--hold", type=quantity("time", ge=0), default=0.0, metavar="S",
                   help="hold cart and pendulum still for S seconds after the first HELLO, then let go "
                        "(SIGUSR2 lets go at once; default 0: no hold)")
    p.add_argument("--record", metavar="FILE.npz",
                   help="at exit, write the last 100 s of samples: t, voltage, status, x, alpha, t_command")
    add_params_argument(p)
    p.add_argument("--duration", type=quantity("time", ge=0), default=0.0,
                   help="stop after this many seconds (default 0: run until Ctrl-C)")
    p.add_argument("--log-period", type=quantity("time", ge=0), default=1.0,
                   help="seconds between log lines (0: none; default 1)")
    p.add_argument("--seed", type=int, default=0, help="seed of the fault injection (default 0)")
    p.add_argument("--nice", type=int, default=0, metavar="N",
                   help="change the process priority by N (negative: ahead of the host's processes, as a "
                        "real board is; needs the privilege; default 0)")
    p.add_argument("--rt-priority", type=rt_priority_type, default=0, metavar="N",
                   help="run the board under SCHED_FIFO at priority N (1-99), above the loop's nodes "
                        f"(sip launch runs them at {RT_PRIORITY}), as a real board does not share the host's "
                        "processors; needs the privilege; 0 = normal scheduling (default)")
    f = p.add_argument_group("fault injection")
    f.add_argument("--drop", type=probability, default=0.0, metavar="P",
                   help="drop each state frame with probability P (default 0)")
    f.add_argument("--corrupt", type=probability, default=0.0, metavar="P",
                   help="corrupt one byte of a frame with probability P (default 0)")
    f.add_argument("--delay", type=quantity("time", ge=0), default=0.0, metavar="S",
                   help="delay every state frame by S seconds (SI; or suffixed: 2ms; default 0)")
    f.add_argument("--stuck", choices=("cart", "pendulum"), help="freeze that encoder (default none)")
    f.add_argument("--silent-after", type=quantity("time", ge=0), default=0.0, metavar="S",
                   help="stop sending anything after S seconds (0: never, the default); SIGUSR1 toggles it too")
    f.add_argument("--amp-fault-after", type=quantity("time", ge=0), default=0.0, metavar="S",
                   help="report an amplifier fault after S seconds (0: never, the default)")


def probability(text: str) -> float:
    """An argparse ``type=`` for a probability: a number in [0, 1]."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not 0.0 <= v <= 1.0:
        raise argparse.ArgumentTypeError(f"must be a probability in [0, 1], got {text}")
    return v


def check(args: argparse.Namespace) -> str | None:
    """What is wrong with the paths of the options (before the pty is made), or None."""
    if args.port_link:
        link = Path(args.port_link)
        if link.exists() and not link.is_symlink():
            return f"--port-link: {link} exists and is not a link; give a new path"
        if not link.absolute().parent.is_dir():
            return f"--port-link: no directory for {link}"
    if args.record and not Path(args.record).absolute().parent.is_dir():
        return f"--record: no directory for {args.record}"
    if args.config and not Path(args.config).is_file():
        return f"--params: {args.config} not found"
    return None


def _line(t: float, snap: dict) -> str:
    from sip_plant.hardware.protocol import Status

    x, a, _, _ = snap["X"]
    a = (a + math.pi) % (2 * math.pi) - math.pi
    st = snap["stats"]
    return (
        f"t={t:7.2f}s x={x:+.4f}m alpha={math.degrees(a):+7.2f}deg V={snap['voltage']:+6.2f}V "
        f"status=[{Status.describe(snap['status'])}] commands={st['commands']} states={st['states']} "
        f"bad_rx={snap['bad_frames']} overflow={snap['tx_overflow']}"
    )


def run(args: argparse.Namespace) -> int:
    from sip_plant.hardware.emulator import Faults, make_emulator
    from sip_plant.params import ParameterError

    problem = check(args)
    if problem:
        print(f"sip emulate: error: {problem}", file=sys.stderr)
        return 2
    try:
        faults = Faults(drop=args.drop, corrupt=args.corrupt, delay=args.delay, stuck=args.stuck)
        emu = make_emulator(
            X0=[args.x0, args.alpha0, 0.0, 0.0], faults=faults, link=args.port_link,
            config=args.config, seed=args.seed,
        )
    except (ValueError, ParameterError, OSError) as e:
        print(f"sip emulate: error: {e}", file=sys.stderr)
        return 2
    if args.nice:
        try:
            os.nice(args.nice)
        except OSError as e:
            print(f"sip emulate: warning: cannot change the priority by {args.nice}: {e}; running at normal priority",
                  file=sys.stderr)
    if args.rt_priority:
        try:  # before the device's thread starts: it inherits the policy
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.rt_priority))
        except OSError as e:
            print(f"sip emulate: warning: SCHED_FIFO {args.rt_priority} not permitted ({e}); running at normal "
                  "scheduling", file=sys.stderr)
    stop = threading.Event()

    def toggle_silent(*_: object) -> None:
        faults.silent = not faults.silent
        print(f"emulator: silent={faults.silent}", flush=True)

    def let_go(*_: object) -> None:
        emu.device.hold = False
        print("emulator: let go", flush=True)

    signal.signal(signal.SIGUSR1, toggle_silent)
    signal.signal(signal.SIGUSR2, let_go)
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())  # also when started in the background
    emu.device.hold = args.hold > 0
    t_hello = None
    emu.start()
    print(f"emulator: port {emu.port}" + (f" (link {args.port_link})" if args.port_link else ""), flush=True)
    t0 = time.monotonic()
    next_log = t0 + args.log_period if args.log_period > 0 else math.inf
    try:
        while not stop.is_set():
            t = time.monotonic() - t0
            if args.duration and t >= args.duration:
                break
            if emu.device.hold:
                if t_hello is None and emu.device.connected:
                    t_hello = t
                if t_hello is not None and t - t_hello >= args.hold:
                    emu.device.hold = False
                    print("emulator: let go", flush=True)
            if args.silent_after and t >= args.silent_after and not faults.silent:
                faults.silent = True
                print("emulator: silent", flush=True)
            if args.amp_fault_after and t >= args.amp_fault_after and not faults.amp_fault:
                faults.amp_fault = True
                print("emulator: amplifier fault", flush=True)
            if time.monotonic() >= next_log:
                print("emulator: " + _line(t, emu.snapshot()), flush=True)
                next_log += args.log_period
            stop.wait(0.02)
    except KeyboardInterrupt:
        pass
    finally:
        emu.stop()
    print("emulator: " + _line(time.monotonic() - t0, emu.snapshot()), flush=True)
    if args.record:
        import numpy as np

        h = np.array(list(emu.device.history), dtype=float).reshape(-1, 6)
        try:
            np.savez(args.record, t=h[:, 0], voltage=h[:, 1], status=h[:, 2].astype(int), x=h[:, 3],
                     alpha=h[:, 4], t_command=h[:, 5])
        except OSError as e:
            print(f"sip emulate: error: cannot write {args.record}: {e}", file=sys.stderr)
            return 1
        print(f"emulator: wrote {len(h)} samples to {args.record}", flush=True)
    return 0
