"""``sip bench-bridge``: the latency plant_bridge adds, over a pseudo-terminal.

The emulator runs in this process with its test pattern (the cart encoder
reads the number of the STATE frame that carries it), ``plant_bridge`` in
its own process on the emulator's pty, and a responder node in this process
answers every JointState at once with a voltage that names the state
(``(n mod 1000) / 100`` V, tagged as an answer to that state, as the plant
requires). All instants are ``time.monotonic`` (one clock
for the machine), so three figures are measured per sample:

- state path: STATE frame written to the pty -> JointState in the responder
  (pty, decoding and conversion in the bridge, one DDS hop);
- command path: the responder publishes /sip/voltage -> COMMAND decoded by
  the emulator (one DDS hop, encoding in the bridge, pty);
- loop: the sum as the device sees it, from its STATE to the COMMAND that
  answers it; the bridge's added latency is this minus the controller's
  own time (zero here).

The emulator and the responder share one Python process (and its GIL), and
the machine's other load shows in the tail; run it on a quiet machine.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

from sip_control.commands._progress import Progress, add_quiet
from sip_control.commands._units import quantity

HELP = "measure plant_bridge's added latency at 500 Hz over a pseudo-terminal (median, p99)"

REPO = Path(__file__).resolve().parents[2]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--duration", type=quantity("time", gt=0), default=10.0,
                        help="seconds of measurement (default 10)")
    parser.add_argument("--rate", type=quantity("frequency", ge=16, le=1000), default=500.0,
                        help="state rate, Hz, within 16..1000 (default 500)")
    parser.add_argument("--warmup", type=quantity("time", ge=0), default=2.0,
                        help="seconds discarded at the start (default 2)")
    add_quiet(parser)


def _summary(name: str, values: list[float]) -> str:
    import numpy as np

    if not values:
        return f"{name:13s} no samples"
    v = np.asarray(values) * 1e3
    return (f"{name:13s} n={v.size:6d}  median {np.median(v):7.3f} ms  p99 {np.quantile(v, 0.99):7.3f} ms  "
            f"max {v.max():7.3f} ms")


def run(args: argparse.Namespace) -> int:
    """``sip bench-bridge``."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    from msg_adapters import topics as T
    from msg_adapters.answer import state_tag, tag_answer
    from msg_adapters.joint_state import try_msg_to_state
    from msg_adapters.ros.qos import CONTROL_QOS
    from sip_plant.hardware.emulator import make_emulator
    from sip_plant.hardware.link import CART_RESOLUTION

    emu = make_emulator(test_pattern=True)
    lock = threading.Lock()
    t_tx: dict[int, float] = {}      # state number -> written to the pty
    t_pub: dict[int, tuple[int, float]] = {}  # n mod 1000 -> (n, answer published)
    state_path: list[float] = []
    command_path: list[float] = []
    loop: list[float] = []
    measuring = threading.Event()
    sent = [0]

    def on_frame(kind: str, msg: object, t: float) -> None:
        if kind == "tx":
            if measuring.is_set():
                sent[0] += 1
            with lock:
                t_tx[msg.seq] = t
                t_tx.pop((msg.seq - 2000) & 0xFFFF, None)
        elif kind == "rx" and measuring.is_set():
            k = int(round(msg.voltage * 100)) % 1000
            with lock:
                n, tp = t_pub.get(k, (None, None))
                ts = t_tx.get(n) if n is not None else None
            if tp is not None:
                command_path.append(t - tp)
            if ts is not None:
                loop.append(t - ts)

    emu.on_frame = on_frame
    emu.start()
    bridge = subprocess.Popen(
        [sys.executable, "-m", "sip_plant.nodes.plant_bridge", "--ros-args", "-p", f"port:={emu.port}",
         "-p", f"rate:={float(args.rate)}", "-p", "start_subscribers:=1"],
        cwd=REPO, env={**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])},
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("bench_bridge", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    pub = node.create_publisher(Float64, T.VOLTAGE, CONTROL_QOS)
    received = [0]

    def on_state(msg: JointState) -> None:
        t = time.monotonic()
        got = try_msg_to_state(msg)
        if got is None:
            return
        n = int(round(got[1][0] / CART_RESOLUTION)) & 0xFFFF
        received[0] += 1
        with lock:
            ts = t_tx.get(n)
            t_pub[n % 1000] = (n, time.monotonic())
        pub.publish(Float64(data=tag_answer((n % 1000) / 100.0, state_tag(msg))))  # an answer: tagged
        if ts is not None and measuring.is_set():
            state_path.append(t - ts)

    node.create_subscription(JointState, T.STATE, on_state, CONTROL_QOS)
    status = 0
    try:
        t0 = time.monotonic()
        while received[0] == 0 and time.monotonic() - t0 < 30:
            ex.spin_once(timeout_sec=0.01)
            if bridge.poll() is not None:
                break
        if received[0] == 0:
            print("sip bench-bridge: error: no state from plant_bridge", file=sys.stderr)
            return 1
        t_bar = time.monotonic()
        with Progress(args.warmup + args.duration, "bench-bridge", unit="s", quiet=args.quiet) as bar:
            end_warm = time.monotonic() + args.warmup
            while time.monotonic() < end_warm:
                ex.spin_once(timeout_sec=0.01)
                bar.at(time.monotonic() - t_bar)
            measuring.set()
            end = time.monotonic() + args.duration
            while time.monotonic() < end:
                ex.spin_once(timeout_sec=0.01)
                bar.at(time.monotonic() - t_bar)
            measuring.clear()
        print(f"plant_bridge over a pty at {args.rate:g} Hz requested, {args.duration:g} s: the device sent "
              f"{sent[0]} states ({sent[0] / args.duration:.0f} Hz), {len(loop)} answers reached it "
              f"({len(loop) / max(sent[0], 1):.1%})")
        print(_summary("state path", state_path))
        print(_summary("command path", command_path))
        print(_summary("loop", loop))
    except KeyboardInterrupt:
        status = 130
    finally:
        ex.shutdown()
        node.destroy_node()
        ctx.try_shutdown()
        bridge.send_signal(2)
        try:
            bridge.wait(timeout=10)
        except subprocess.TimeoutExpired:
            bridge.kill()
        emu.stop()
    return status
