"""The ``plant_bridge`` node: the real cart, through its board on a serial port.

The same topics as ``plant_sim``, so that the controllers cannot tell which
plant runs: publishes ``/sip/joint_states`` (one per STATE frame from the
device, stamped with the node's clock at reception; effort ``[Fc, 0]`` with
``Fc`` of (2.32) at the applied voltage), ``/sip/applied_voltage`` (the
voltage the device reports applied, one per state) and ``/diagnostics``
(``sip/plant_bridge``, 1 Hz: link quality and device status); subscribes
``/sip/voltage`` (each message is sent as one COMMAND; nothing is sent on
its own, so the device watchdog stops the motor when the controller stops;
as for ``plant_sim`` the topic must have one publisher, the node
``commander``, and otherwise every command is sent as 0 V with the amplifier
disabled) and ``/sip/disturbance`` (counted and ignored: hardware is
disturbed by hand).

Safety (``docs/safety.md``): every command goes through the envelope
(:class:`sip_plant.envelope.Envelope`, ``envelope.*`` read-only): NaN, inf
and absurd values (1e39) are sent as 0 V with the amplifier off and counted
(``bad_commands``), never raising; beyond ``envelope.soft_limit`` the bridge
never drives outward and, when the cart moves outward, sends a braking
command toward the centre at each state (the only commands it sends of its
own). The watchdog and the command age are the device's (``watchdog_ms``).
Replayed, duplicated or reordered STATE frames (sequence numbers) are
counted and not published. When the bridge stops for any reason it can
catch (Ctrl-C, SIGTERM, an exception, interpreter exit) it sends 0 V with
the amplifier off before closing the port; against SIGKILL or a crash the
device's watchdog stops the motor.

The protocol and the conversions are those of ``docs/protocol.md``,
implemented by :class:`sip_plant.hardware.link.HostLink`; this node only moves bytes
between it and the port (a reader thread, so that a state is published as
soon as its frame arrives) and between it and the topics.

Parameters
----------
``port`` (path of the serial device), ``baudrate`` (921600; ignored by USB
CDC and pseudo-terminals), ``rate`` (Hz, 500: the state rate requested),
``watchdog_ms`` (30, the shipped ``TIMEOUT``: the device watchdog requested), ``cart_resolution``
(m/count, 2.275e-5), ``pendulum_resolution`` (rad/count, 2 pi/4096),
``velocity_cutoff`` (Hz, 20: cut-off of the filtered differentiation),
``state_timeout`` (s, 0.1: host watchdog), ``reconnect_period`` (s, 1.0),
``duration`` (s of publishing after the start, 0 = unbounded; the node
exits at the end, as ``plant_sim``),
and, as ``plant_sim``, ``commander``, ``start_nodes``, ``start_subscribers``
(2), ``start_topics`` and ``start_settle`` (s, 0.5): the first state is
published once the expected nodes, by name, are on their topics
(:class:`sip_plant.startgate.StartGate`) and the counts are met, plus the
settle time (0 and no topics: at once). The device is opened and streams
meanwhile; its states are not published. Plus the shared ``model.*`` and
``limits.*``.
"""

from __future__ import annotations

import atexit
import math
import signal
import sys
import threading
import time

import serial
from rcl_interfaces.msg import IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import Float64

from msg_adapters import topics as T
from msg_adapters.diagnostics import ERROR, OK, WARN, diagnostic_array
from msg_adapters.joint_state import stamp_to_sec, state_to_msg
from msg_adapters.ros.params import declare_model
from msg_adapters.ros.runtime import spin_node
from msg_adapters.scalar import float_to_msg, try_msg_to_float
from sip_plant.commander import AnswerCheck, CommanderCheck, answer_window
from sip_plant.envelope import TIMEOUT
from sip_plant.hardware import protocol as pr
from sip_plant.hardware.link import CART_RESOLUTION, DEFAULT_CUTOFF, PENDULUM_RESOLUTION, HostLink, Sample
from sip_plant.model import motor_force
from sip_plant.nodes.guard import declare_safety
from sip_plant.nodes.plant_guard import CommanderWatch
from sip_plant.nodes.plant_io import plant_topics
from sip_plant.nodes.start import StartWait, parse_start_topics

__all__ = ["PlantBridgeNode", "main"]

LEVELS = {"ok": OK, "warn": WARN, "error": ERROR}


class PlantBridgeNode(CommanderWatch, Node):
    """The hardware plant; see the module docstring."""

    def __init__(self) -> None:
        super().__init__("plant_bridge")
        self.p, self.limits = declare_model(self)
        d = ParameterDescriptor

        def param(name: str, default: object, text: str) -> object:
            return self.declare_parameter(name, default, d(description=text, read_only=True)).value

        self.port_path = param("port", "", "serial device of the cart's board")
        self.baudrate = param("baudrate", 921600, "UART baud rate (ignored by USB CDC and ptys)")
        rate = param("rate", 500.0, "state rate requested from the device (Hz)")
        watchdog_ms = param("watchdog_ms", round(TIMEOUT * 1e3), "device watchdog requested (ms; 0: the device's "
                            "default): no command for this long and the board sets 0 V, amplifier off")
        if not (isinstance(rate, float) and 16.0 <= rate <= 1000.0):
            raise ValueError(f"rate must be within 16..1000 Hz (the protocol's state period), got {rate!r}")
        if not 0 <= watchdog_ms <= 1000:
            raise ValueError(f"watchdog_ms must be within 0..1000 (0: the device's default), got {watchdog_ms!r}")
        self.link = HostLink(
            cart_resolution=param("cart_resolution", CART_RESOLUTION, "cart encoder (m/count)"),
            pendulum_resolution=param("pendulum_resolution", PENDULUM_RESOLUTION,
                                      "pendulum encoder (rad/count), 0 hanging down"),
            cutoff=param("velocity_cutoff", DEFAULT_CUTOFF, "cut-off of the filtered differentiation (Hz)"),
            watchdog_ms=watchdog_ms,
            state_period_us=int(round(1e6 / rate)),
            state_timeout=param("state_timeout", 0.1, "host watchdog: no state for this long (s)"),
        )
        self.reconnect_period = param("reconnect_period", 1.0, "seconds between attempts to open the port")
        self.duration = param("duration", 0.0, "seconds to publish after the start (0 = unbounded)")
        self._t_start = math.inf
        self.start_subs = self.declare_parameter("start_subscribers", 2, d(
            description="subscribers of /sip/joint_states to wait for before the first state",
            integer_range=[IntegerRange(from_value=0, to_value=100, step=1)], read_only=True)).value
        self.start_topics = parse_start_topics(param("start_topics", [""], '"topic=N": wait for N subscribers of each'))
        self.start_settle = param("start_settle", 0.5, "wall seconds to wait after they are matched")
        # the watchdog and the command age are the device's (watchdog_ms); the envelope here is the
        # value checks and the soft limit (its clock rules are not used: now=None)
        self.env, self.gate, commander = declare_safety(self, self.limits, self.start_subs, self.start_topics,
                                                        timeout=(watchdog_ms or 100) * 1e-3)
        self.cmd_check = CommanderCheck(T.VOLTAGE, commander)
        self.cmd_check.learn = not commander and self.gate.immediate  # else the start gate names it
        self.last_X = None          # the last state published (for the soft limit)
        self.last_sent: float | None = None  # the last voltage sent
        self.overrides = 0          # braking commands sent on the bridge's own account
        self.refusal = ""
        self.foreign = ""          # a foreign publisher on a controller's topic: 0 V
        self._refusal_logged = False
        self._stopped = False       # 0 V sent at the stop
        self.finished = False  # the node's run is over: spin_node returns
        self.t_done = math.inf  # monotonic time the run's duration ended (inf: running)
        self.started = self.gate.immediate
        if self.started:
            self._t_start = time.monotonic()
        self.waiter = StartWait(self, self.gate, self.cmd_check, self.start_settle)
        if not self.port_path:
            raise ValueError("parameter 'port' (the serial device) is required")
        self.lock = threading.Lock()
        self.serial: serial.Serial | None = None
        self.port_error = "not opened yet"
        self.port_failures = 0
        self.write_failures = 0
        self.bad_commands = 0
        self.disturbances = 0
        self.published = 0
        self.n_voltage_pubs = 0  # publishers of /sip/voltage; more than one: the motor is off
        self._last_open = -math.inf
        self._running = True

        self.answers = AnswerCheck(answer_window(self.env.hold_limit, rate))
        pubs = plant_topics(self, self.on_voltage, self.on_disturbance, self.answers, self.on_matched)
        self.pub_state, self.pub_applied, self.pub_diag = pubs.state, pubs.applied, pubs.diag
        self.sub_voltage = pubs.voltage_sub
        self.add_on_set_parameters_callback(self.on_set)
        atexit.register(self.stop_motor)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(1.0, self.publish_diagnostics, clock=steady)
        self.create_timer(0.02, self.housekeeping, clock=steady)
        self.reader = threading.Thread(target=self.read_loop, name="plant_bridge-reader", daemon=True)
        self.reader.start()
        self.get_logger().info(f"plant_bridge: port {self.port_path}, {rate:g} Hz requested")

    # -- port -------------------------------------------------------------------
    def open_port(self) -> None:
        self._last_open = time.monotonic()
        try:
            s = serial.Serial(self.port_path, self.baudrate, timeout=0.02, write_timeout=0.05)
            s.reset_input_buffer()
        except (serial.SerialException, OSError, ValueError) as e:
            self.port_failures += 1
            self.report_port(f"cannot open {self.port_path}: {e}")
            return
        with self.lock:
            self.serial = s
            hello = self.link.open(time.monotonic())
        self.port_error = ""
        self.get_logger().info(f"opened {self.port_path}; handshake")
        self.write(hello)

    def lost_port(self, error: Exception) -> None:
        with self.lock:
            s, self.serial = self.serial, None
            self.link.close()
        if s is not None:
            try:
                s.close()
            except (serial.SerialException, OSError):
                pass
        self.port_failures += 1
        self.report_port(f"lost {self.port_path}: {error}")

    def report_port(self, text: str) -> None:
        if text != self.port_error:
            self.get_logger().error(f"{text}; retrying every {self.reconnect_period:g} s")
        self.port_error = text

    def write(self, data: bytes) -> None:
        s = self.serial
        if not data or s is None:
            return
        try:
            s.write(data)
        except serial.SerialTimeoutException:
            self.write_failures += 1
        except (serial.SerialException, OSError) as e:
            self.lost_port(e)

    # -- reader thread ----------------------------------------------------------
    def read_loop(self) -> None:
        while self._running:
            s = self.serial
            if s is None:
                time.sleep(0.02)
                continue
            try:
                data = s.read(s.in_waiting or 1)
            except (serial.SerialException, OSError, TypeError) as e:
                if self._running:
                    self.lost_port(e)
                continue
            if not data:
                continue
            with self.lock:
                samples = self.link.receive(data, time.monotonic())
            if samples:
                self.enforce_envelope(samples[-1])
            if not self.started or self.t_done < math.inf:
                continue
            try:
                for sample in samples:
                    self.publish_sample(sample)
            except Exception:
                if not self.context.ok():  # Ctrl-C shut the context down under this thread
                    return
                raise

    def publish_sample(self, sample: Sample) -> None:
        t = stamp_to_sec(self.get_clock().now().to_msg())
        Fc = float(motor_force(sample.X[2], sample.voltage, self.p))
        self.pub_state.publish(state_to_msg(sample.X, t, Fc))
        self.pub_applied.publish(float_to_msg(sample.voltage))
        self.published += 1

    def enforce_envelope(self, sample: Sample) -> None:
        """Each state: beyond the soft limit moving outward, brake now (the held command may push out).

        Only while the device drives the motor on our command: a cart moved by hand with the
        motor off (watchdog, disabled) is left alone.
        """
        with self.lock:
            self.last_X = sample.X
            if not sample.status & pr.Status.MOTOR_ENABLED:
                return
            u = self.env.output(float(sample.X[0]), float(sample.X[2]))
            if not self.env.reason or (self.last_sent is not None and u == self.last_sent):
                return
            data = self.link.command(u, time.monotonic(), True)
            self.last_sent = u
            self.overrides += 1
        self.write(data)
        self.get_logger().warning(f"envelope: {self.env.reason}", throttle_duration_sec=1.0)

    # -- callbacks ----------------------------------------------------------------
    def on_voltage(self, msg: Float64) -> None:
        v = try_msg_to_float(msg)
        if v is None:
            self.bad_commands += 1  # NaN, inf or not a number: 0 V, whoever sent it
        n = self.sub_voltage.get_publisher_count()  # the writers matched now, for this very message
        if n != self.cmd_check.matched:
            self.on_matched(n)
        with self.lock:
            if not self.accepted_source(v):
                self.env.refuse()
                enable = False
            else:
                enable = self.env.command(getattr(msg, "data", None))
                if not enable and v is not None:
                    self.bad_commands += 1  # finite but absurd (e.g. 1e39)
            X = self.last_X
            u = self.env.output(float(X[0]), float(X[2])) if X is not None else self.env.u
            data = self.link.command(u if enable else 0.0, time.monotonic(), enable)
            self.last_sent = u if enable else 0.0
        self.write(data)

    def motor_off(self) -> None:
        """The commander check has just refused: 0 V to the device now."""
        with self.lock:
            self.env.hold_zero()
            data = self.link.command(0.0, time.monotonic(), False)
            self.last_sent = 0.0
        self.write(data)

    def on_set(self, params) -> SetParametersResult:
        """Every parameter is read-only but ``use_sim_time`` (rclpy's), refused too: the clock is fixed."""
        for p in params:
            if p.name == "use_sim_time":
                return SetParametersResult(successful=False, reason=(
                    "use_sim_time: the bridge's clock is fixed at the start (it never follows /clock)"))
        return SetParametersResult(successful=True)

    def stop_motor(self) -> None:
        """0 V with the amplifier off, once, on any stop the process sees (close, atexit)."""
        if self._stopped:
            return
        self._stopped = True
        try:
            with self.lock:
                data = self.link.command(0.0, time.monotonic(), False)
            self.write(data)
        except Exception as e:  # at exit, the port may be gone: the device's watchdog remains
            print(f"plant_bridge: could not send 0 V at the stop: {e}", file=sys.stderr, flush=True)

    def on_disturbance(self, msg: Float64) -> None:
        self.disturbances += 1
        if self.disturbances == 1:
            self.get_logger().warning("/sip/disturbance is ignored: a real cart is disturbed by hand")

    def wait_for_graph(self) -> None:
        """Start publishing once the graph is connected (as plant_sim)."""
        now = time.monotonic()
        if self.waiter.poll(now):
            self.started = True
            self._t_start = now
            self.get_logger().info(f"graph connected: publishing states; {self.waiter.describe()}")

    def housekeeping(self) -> None:
        self.check_commander()
        if not self.started:
            self.wait_for_graph()
        elif self.t_done < math.inf:
            # as plant_sim: no more states, "finished" on /diagnostics (the supervisor goes to idle
            # instead of faulting on the silence), and a moment for the last messages to go out
            self.finished = time.monotonic() - self.t_done >= 0.5  # spin_node stops spinning
            return
        elif self.duration > 0 and time.monotonic() - self._t_start >= self.duration:
            self.t_done = time.monotonic()
            self.get_logger().info(f"run finished after {self.duration:g} s")
            self.publish_diagnostics()
            return
        if self.serial is None:
            if time.monotonic() - self._last_open >= self.reconnect_period:
                self.open_port()
            return
        with self.lock:
            was = self.link.phase
            data = self.link.poll(time.monotonic())
            now_phase = self.link.phase
        if now_phase != was and now_phase == "stale":
            self.get_logger().error("no state from the device: host watchdog tripped; new handshake")
        self.write(data)

    def publish_diagnostics(self) -> None:
        now = time.monotonic()
        with self.lock:
            level, text = self.link.health(now)
            values = self.link.figures(now)
        if self.serial is None and self.port_error:
            level, text = "error", self.port_error
        elif self.refusal and self.started:
            level, text = "error", f"{self.refusal} (motor off)"
        elif not self.started and level != "error":
            level, text = "warn", "waiting for the graph before publishing states"
        elif self.t_done < math.inf:
            level, text = "ok", "finished"
        values.update(port=self.port_path, port_failures=self.port_failures, write_failures=self.write_failures,
                      bad_commands=self.bad_commands, published=self.published, disturbances_ignored=self.disturbances,
                      voltage_publishers=self.n_voltage_pubs, commander=self.cmd_check.commander,
                      commander_ok=self.cmd_check.ok and not self.foreign, envelope_overrides=self.overrides,
                      untagged=self.answers.refused)
        values.update({k: v for k, v in self.env.figures().items() if k not in ("watchdog", "watchdog_trips")})
        hw = str(values.get("device_id", self.port_path))
        t = stamp_to_sec(self.get_clock().now().to_msg())
        self.pub_diag.publish(diagnostic_array(t, "sip/plant_bridge", LEVELS[level], text, values, hardware_id=hw))

    def close(self) -> None:
        """Stop the reader, send 0 V with the amplifier off, close the port."""
        self._running = False
        self.reader.join(timeout=1.0)
        self.stop_motor()
        s, self.serial = self.serial, None
        if s is not None:
            try:
                s.close()
            except (serial.SerialException, OSError):
                pass


def _hangup(_signum, _frame) -> None:
    raise KeyboardInterrupt  # a closed terminal: stop as for Ctrl-C (0 V is sent at the stop)


def main(args: list[str] | None = None) -> None:
    """Run the bridge until Ctrl-C, SIGTERM, SIGHUP or shutdown."""
    signal.signal(signal.SIGHUP, _hangup)
    sys.exit(spin_node(PlantBridgeNode, args))


if __name__ == "__main__":
    main()
