"""The ``plant_sim`` node: the simulated cart-pendulum, in real time or in lockstep.

Wraps :class:`sip_plant.integrate.Plant` (RK4 at ``dt``, amplifier
saturation, end stops) with the parameters ``model.*`` and ``limits.*`` of
the shared section of ``config/sip.yaml``.

Topics
------
publishes ``/sip/joint_states`` (one state per sample, ``header.stamp`` = plant
time), ``/sip/applied_voltage`` (the saturated, delayed voltage held over the next
period, one per period), ``/diagnostics`` (``sip/plant_sim``: counts of
samples, commands, stale steps, end-stop hits, disturbances), and in
lockstep ``/clock``; subscribes ``/sip/voltage`` (V, zero-order hold) and
``/sip/disturbance``.

Parameters
----------
``rate`` (Hz, 500), ``dt`` (s, 0.001; ``1/rate`` must be a multiple of it),
``clock`` (``realtime`` | ``lockstep``), ``initial_state`` ([x, alpha, xdot,
alphadot]), ``duration`` (s of plant time, 0 = unbounded; the node exits at
the end), ``end_stops`` (bool), ``disturbance_kind`` (``angle`` | ``rate``),
``start_subscribers`` and ``start_settle`` (see Start), ``lockstep_timeout``,
``stats_file`` (JSON of the loop figures, written at exit; empty = none),
``disturbance_schedule`` ([t1, v1, ...]: pulses at plant times t, as if
received on ``/sip/disturbance``; deterministic in lockstep), ``sensing``
(publish encoder counts and filtered-difference rates, as the
hardware bridge does, instead of the true state; ``sensing_cutoff`` Hz,
``sensing_noise`` counts, 0 by default; :mod:`sip_plant.sensing`), the plant's dry friction ``friction.*`` and
the amplifier's delay ``amplifier.delay_samples`` of the shared section
(which the controllers' model lacks; :mod:`sip_plant.friction`),
``command_timeout`` (wall s, real time, > 0; see Watchdog), ``commander`` (the
node whose commands are applied, ``supervisor``), ``start_nodes`` (see Start),
the envelope ``envelope.*`` of the shared section, ``stall_report`` (wall s,
real time; 0 = off: a tick that does not start within it has the stack of the
plant's threads printed to its log; about 30 us a tick).

Safety (``docs/safety.md``)
---------------------------
Every command goes through the plant's envelope
(:class:`sip_plant.envelope.Envelope`): NaN, inf and absurd values give 0 V
and are counted (``dropped``), the voltage is clipped to ``limits.voltage``,
beyond ``envelope.soft_limit`` the plant never pushes outward (it brakes
toward the centre when the cart moves outward), and in real time a command
is held at most ``envelope.max_command_age``. Watchdog: when no command
arrived on ``/sip/voltage`` for ``command_timeout`` (the supervisor died or
hangs), the plant holds 0 V, latched until a fresh command, and reports it
in ``/diagnostics`` (``watchdog``, ``watchdog_trips``). These parameters are
read-only (set in the params file before the start); only ``disturbance_kind``
changes live.

One commander (:mod:`sip_plant.commander`): commands are applied only while
``/sip/voltage`` has one matched writer and the graph shows it to be the node
``commander``, and only if they answer (carry the tag of) one of the last
states published or are exactly 0 V; otherwise refused, 0 V held, and
``/diagnostics`` says why (``voltage_publishers``, ``untagged``). A foreign
publisher on the controllers' topics or on the states also holds 0 V.

Start
-----
In both clocks the first state is published only once the expected nodes,
by name, are on the topics they use (:class:`sip_plant.startgate.StartGate`:
``start_nodes``, or the nodes ``start_topics`` implies; the commander the
only publisher of ``/sip/voltage``), ``start_subscribers`` subscribers of
``/sip/joint_states`` are there and every ``"topic=N"`` of ``start_topics``
has N subscribers (so that, for instance, the recorder listens to every
topic before the run begins), plus ``start_settle`` seconds (wall) for the
connections to be made (0 subscribers and no topics: start at once, as hardware
does). An extra subscriber (an observer) does not open the gate.

Clocks
------
Real time: a wall-clock timer at ``rate``; at each tick the plant integrates
one sample period with the last command received (held) and publishes the
new state, stamped with the time its sample was due (the ROS clock at the
first state plus ``k`` periods, :meth:`PlantSimNode.sample_stamp`), so that
two stamps differ by exactly the plant time between them. Plant time keeps up with
wall time, never ahead (a tick with no period due does nothing): a late
tick integrates every period due, all with the held command (one applied voltage
each: the amplifier's delay counts periods), and publishes the state once
(``missed_samples`` counts the periods that had no state of their own).
A step with no command since the previous tick is a *stale step*; the latency
is the wall time from publishing a state to the next command.

Lockstep: the plant publishes ``/clock`` = t_k and state k (stamp
``t_k = k / rate``), then waits for the answer. Matching rule: the
supervisor answers every state exactly once, in order, so the n-th message
on ``/sip/voltage`` answers the n-th state published (reliable, keep-last
QoS: none is lost). Only then does the plant integrate one period with that
command and publish state k+1, so the run is the same on a loaded machine as
on an idle one, and equals :func:`sip_plant.integrate.simulate`. If
no answer comes within ``lockstep_timeout`` (wall) the step is taken with
the held command and counted stale; the late answer, when it comes, is
recognized by its count and discarded. With ``duration`` set, the plant
stops after the answer to the last state (``duration * rate`` periods).

Disturbance
-----------
A value on ``/sip/disturbance`` is applied before the next integration step
as a pulse like the dissertation's section 3.5.3 (a 1.5 degree angular pulse, after
which the angle's largest excursion equals the pulse): with
``disturbance_kind = angle`` (default) the value (rad) is added to alpha, the
pendulum being knocked to a new angle in a time short against the sample
period (an impulsive displacement, rates unchanged); with ``rate`` it is
added to alphadot (rad/s), the effect of an impulsive torque on the pendulum
(a tap), of angular impulse ``Jp * value``.
"""

from __future__ import annotations

import json
import math
import sys
import time

import numpy as np
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Float64

from msg_adapters import topics as T
from msg_adapters.diagnostics import ERROR, OK, WARN, diagnostic_array
from msg_adapters.joint_state import ns_to_stamp, sec_to_stamp, state_to_msg
from msg_adapters.ros.params import declare_model, declare_plant_effects
from msg_adapters.ros.qos import CONTROL_QOS
from msg_adapters.ros.runtime import spin_node
from msg_adapters.scalar import float_to_msg, try_msg_to_float
from sip_plant.commander import AnswerCheck, CommanderCheck, answer_window
from sip_plant.integrate import Plant, steps_per_sample
from sip_plant.loopstats import LoopRecord, format_summary
from sip_plant.model import motor_force
from sip_plant.nodes.guard import declare_safety
from sip_plant.nodes.plant_guard import PlantGuard
from sip_plant.nodes.plant_io import plant_topics
from sip_plant.nodes.stall_watch import StallWatch
from sip_plant.nodes.start import StartWait, parse_start_topics
from sip_plant.sensing import Encoders

__all__ = ["PlantSimNode", "main"]

CLOCKS = ("realtime", "lockstep")
DISTURBANCES = {"angle": 1, "rate": 3}
#: Real time: a state's stamp further than this (s) from the ROS clock means the clock was set: the stamps follow.
CLOCK_STEP = 0.1


class PlantSimNode(PlantGuard, Node):
    """The simulated plant; see the module docstring."""

    def __init__(self) -> None:
        super().__init__("plant_sim")
        self.p, self.limits = declare_model(self)
        d = ParameterDescriptor
        rate = self.declare_parameter("rate", 500.0, d(description="sample rate (Hz)", read_only=True)).value
        dt = self.declare_parameter("dt", 1e-3, d(description="RK4 step (s); 1/rate a multiple of it",
                                                  read_only=True)).value
        self.mode = self.declare_parameter("clock", "realtime", d(
            description="realtime: wall-clock timer; lockstep: wait for each command",
            additional_constraints="realtime | lockstep", read_only=True)).value
        X0 = self.declare_parameter("initial_state", [0.0, 0.0, 0.0, 0.0], d(
            description="initial [x (m), alpha (rad), xdot (m/s), alphadot (rad/s)]", read_only=True)).value
        self.duration = self.declare_parameter("duration", 0.0, d(
            description="plant time to run (s), 0 = unbounded", read_only=True)).value
        end_stops = self.declare_parameter("end_stops", True, d(description="model the track's end stops",
                                                                read_only=True)).value
        self.dist_kind = self.declare_parameter("disturbance_kind", "angle", d(
            description="/sip/disturbance adds to alpha (rad) or to alphadot (rad/s)",
            additional_constraints="angle | rate")).value
        self.start_subs = self.declare_parameter("start_subscribers", 2, d(
            description="subscribers of /sip/joint_states to wait for before the first state",
            integer_range=[IntegerRange(from_value=0, to_value=100, step=1)], read_only=True)).value
        topics = self.declare_parameter("start_topics", [""], d(
            description='"topic=N": wait for N subscribers of each topic before the first state',
            read_only=True)).value
        self.start_topics = parse_start_topics(topics)
        self.start_settle = self.declare_parameter("start_settle", 0.5, d(
            description="wall seconds to wait after they are matched", read_only=True)).value
        self.lock_timeout = self.declare_parameter("lockstep_timeout", 5.0, d(
            description="lockstep: wall seconds to wait for an answer", read_only=True)).value
        self.stats_file = self.declare_parameter("stats_file", "", d(
            description="write the loop figures (JSON) here at exit", read_only=True)).value
        sensing = self.declare_parameter("sensing", False, d(
            description="publish what the encoders and a filtered difference measure, not the true state",
            read_only=True)).value
        cutoff = self.declare_parameter("sensing_cutoff", 20.0, d(
            description="sensing: cut-off of the differentiating filter (Hz)", read_only=True)).value
        noise = self.declare_parameter("sensing_noise", 0.0, d(
            description="sensing: position noise before quantization (counts)", read_only=True)).value
        schedule = self.declare_parameter("disturbance_schedule", Parameter.Type.DOUBLE_ARRAY, d(
            description="[t1, v1, t2, v2, ...]: disturbances of /sip/disturbance's kind at plant times t (s)",
            read_only=True)).value or []
        friction, amplifier = declare_plant_effects(self)
        self.env, self.gate, commander = declare_safety(self, self.limits, self.start_subs, self.start_topics)
        self.cmd_timeout = self.env.command_timeout
        self.cmd_check = CommanderCheck(T.VOLTAGE, commander)
        self.cmd_check.learn = not commander and self.gate.immediate  # else the start gate names it
        stall = self.declare_parameter("stall_report", 0.0, d(
            description="real time: print the plant's stacks when no tick started for this long (wall s), 0 = off",
            read_only=True, floating_point_range=[FloatingPointRange(from_value=0.0, to_value=60.0)])).value
        self.stall_watch = StallWatch(stall, name="plant_sim") if stall > 0 and self.mode == "realtime" else None
        self.add_on_set_parameters_callback(self.on_set)
        if self.mode not in CLOCKS:
            raise ValueError(f"clock must be one of {CLOCKS}, got {self.mode!r}")
        if self.dist_kind not in DISTURBANCES:
            raise ValueError(f"disturbance_kind must be one of {tuple(DISTURBANCES)}, got {self.dist_kind!r}")
        if not (math.isfinite(rate) and rate > 0):
            raise ValueError(f"rate must be > 0 Hz, got {rate!r}")
        if len(X0) != 4 or not all(math.isfinite(v) for v in X0):
            raise ValueError(f"initial_state must be 4 finite values, got {list(X0)}")
        self.rate = rate
        self.period = 1.0 / rate
        self.n_steps = steps_per_sample(self.period, dt)
        self.K = int(round(self.duration * rate)) if self.duration > 0 else None
        self.plant = Plant(self.p, np.array(X0, dtype=float), dt, self.limits, end_stops, friction,
                           amplifier.delay_samples)
        if len(schedule) % 2 or not all(math.isfinite(v) for v in schedule):
            raise ValueError(f"disturbance_schedule must be pairs of finite [t, value], got {list(schedule)}")
        self.schedule = sorted(zip(schedule[0::2], schedule[1::2], strict=True))
        self.encoders = Encoders(self.period, cutoff, noise=noise) if sensing else None

        self.k = 0                 # index of the last published state
        self.u = 0.0               # held command (V)
        self.fresh = False         # a command arrived since the last step
        self.n_published = 0
        self.n_answers = 0
        self.commands = 0
        self.dropped = 0
        self.late = 0
        self.hits = 0
        self.disturbances = 0
        self.missed = 0            # real time: periods integrated late, without a sample of their own
        self._t0 = 0.0             # real time: monotonic time of the first state (sample k due k periods later)
        self._stamp0: int | None = None  # real time: the ROS-clock time (ns) of sample 0 (see sample_stamp)
        self.clock_steps = 0       # real time: times the ROS clock was set during the run
        self.pending = None        # disturbance state increment for the next step
        self.t_pub = 0.0           # wall time of the last state's publication (perf_counter)
        self.answered = True
        self.loop = LoopRecord()    # latencies and fresh/stale steps, in bounded memory
        self.started = False
        self.done = False
        self.finished = False      # the node's run is over: spin_node returns
        self.waiter = StartWait(self, self.gate, self.cmd_check, self.start_settle)
        self._wait_since = 0.0
        self.n_voltage_pubs, self.foreign = 0, ""  # /sip/voltage's publishers (> 1: 0 V); a foreign publisher
        self.env_reason, self.refusal = "", ""  # why the envelope changed the command; why commands are refused
        self._refusal_logged = False

        self.answers = AnswerCheck(answer_window(self.env.hold_limit, rate))
        pubs = plant_topics(self, self.on_voltage, self.on_disturbance, self.answers, self.on_matched)
        self.pub_state, self.pub_applied, self.pub_diag = pubs.state, pubs.applied, pubs.diag
        self.sub_voltage = pubs.voltage_sub
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(1.0, self.publish_diagnostics, clock=steady)
        if self.mode == "lockstep":
            self.pub_clock = self.create_publisher(ClockMsg, T.CLOCK, CONTROL_QOS)
        self.create_timer(0.02, self.watch, clock=steady)
        # created now and started later: executors need not pick up entities added while spinning
        self.tick_timer = self.create_timer(self.period, self.realtime_tick, autostart=False)
        self.exit_timer = self.create_timer(0.5, self._exit, clock=steady, autostart=False)
        self.get_logger().info(
            f"plant_sim: {self.mode}, {rate:g} Hz, {self.n_steps} RK4 step(s) of {dt:g} s, X0 = {list(X0)}; "
            f"dry friction {friction}; amplifier delay {amplifier.delay_samples} sample(s)")

    # -- common ---------------------------------------------------------------
    def t_k(self) -> float:
        return self.k * self.period

    def publish_state(self) -> None:
        X = self.plant.X if self.encoders is None else self.encoders(self.plant.X)
        Fc = float(motor_force(X[2], self.plant.applied, self.p))
        if self.mode == "lockstep":
            stamp = sec_to_stamp(self.t_k())
            self.pub_clock.publish(ClockMsg(clock=stamp))
        else:
            stamp = ns_to_stamp(self.sample_stamp())
        self.t_pub = time.perf_counter()
        self.answered = False
        msg = state_to_msg(X, 0.0, Fc)
        msg.header.stamp = stamp
        self.pub_state.publish(msg)
        self.n_published += 1

    def sample_stamp(self) -> int:
        """Real time: the ROS-clock time (ns) at which sample ``k`` was due, ``origin + k * period``.

        The origin is the ROS clock at the first state; the sum is formed in
        integer nanoseconds (float seconds since the epoch resolve 0.2 us), so
        two stamps differ by exactly the plant time between them, not by the
        ticks' jitter. A setting of the ROS clock during the run (a stamp
        more than :data:`CLOCK_STEP` from it) moves the origin with it,
        logged and counted (``clock_steps``).

        Returns
        -------
        int
            The stamp (ns).
        """
        now = self.get_clock().now().nanoseconds
        offset = int(round(self.k * self.period * 1e9))
        if self._stamp0 is None:
            self._stamp0 = now - offset
        t = self._stamp0 + offset
        if abs(now - t) > CLOCK_STEP * 1e9:
            self.clock_steps += 1
            self.get_logger().warning(
                f"the ROS clock moved {(now - t) * 1e-9:+.3f} s from the samples' time line; stamps follow it")
            self._stamp0 = now - offset
            t = now
        return t

    def step(self, periods: int = 1) -> None:
        """Integrate ``periods`` sample periods with the held command (one applied sample each), publish the state."""
        was = bool(self.plant.at_stop)
        for i in range(periods):
            self.pub_applied.publish(float_to_msg(self.plant.next_applied(self.u)))
            while self.schedule and self.schedule[0][0] <= (self.k + i) * self.period + 1e-9:
                self.disturb(self.schedule.pop(0)[1])
            self.plant.advance(self.u, self.n_steps, self.pending)
            self.pending = None
        if bool(self.plant.at_stop) and not was:
            self.hits += 1
            self.get_logger().warning(f"end stop hit at x = {self.plant.X[0]:.4f} m")
        self.k += periods
        self.publish_state()

    def on_voltage(self, msg: Float64) -> None:
        realtime = self.mode == "realtime"
        if not realtime:
            # lockstep: every message answers a state, in order; a late one is discarded
            self.n_answers += 1
            if self.n_answers < self.n_published:
                self.late += 1
                return
        ok = self.take_command(msg, time.monotonic() if realtime else None)
        if ok and not self.answered:
            self.loop.latency(time.perf_counter() - self.t_pub)
            self.answered = True
        if realtime:
            self.fresh = self.fresh or ok
            return
        # lockstep: a refused or broken message still answers its state (at 0 V)
        self.u = self.envelope_output(None)
        self.loop.steps(ok)
        self.lockstep_advance()

    def on_disturbance(self, msg: Float64) -> None:
        v = try_msg_to_float(msg)
        if v is None:
            self.dropped += 1
            return
        self.disturb(v)

    def disturb(self, v: float) -> None:
        """Add a pulse of ``v`` (rad or rad/s, by ``disturbance_kind``) before the next step."""
        dX = np.zeros(4)
        dX[DISTURBANCES[self.dist_kind]] = v
        self.pending = dX if self.pending is None else self.pending + dX
        self.disturbances += 1
        self.get_logger().info(f"disturbance {v:g} ({self.dist_kind}) at t = {self.t_k():.3f} s")

    # -- real time --------------------------------------------------------------
    def realtime_tick(self) -> None:
        """One wall-clock tick: integrate every period due since the start (plant time tracks wall time).

        A late tick (the process was not scheduled in time) integrates the missed periods too,
        with the held command (stale steps); a tick with none due does nothing (see Clocks).
        """
        if self.stall_watch is not None:
            self.stall_watch.tick()
        if self.done:
            return
        if self.K is not None and self.k >= self.K:
            self.finish()
            return
        now = time.monotonic()
        periods = int((now - self._t0) / self.period) - self.k   # the periods due
        if periods < 1:
            return  # none due (a catch-up tick of the timer after a stall): the plant never runs ahead
        if (periods - 1) * self.period > self.env.hold_limit:
            # the loop stood still: commands queued meanwhile (old answers, arriving over the next milliseconds)
            self.env.stalled(now, max(2 * self.period, self.env.hold_limit))
        if self.K is not None:
            periods = min(periods, self.K - self.k)
        self.u = self.envelope_output(now, periods)
        if self.commands:
            self.loop.steps(self.fresh, periods)
        self.missed += periods - 1
        self.fresh = False
        self.step(periods)

    # -- lockstep ---------------------------------------------------------------
    def watch(self) -> None:
        """Start once the graph is connected; in lockstep, the answer timeout."""
        now = time.monotonic()
        if self.done:
            return
        self.check_commander()
        if not self.started:
            if self.waiter.poll(now):
                self.started = True
                self._wait_since = now
                self._t0 = time.monotonic()  # real time: sample k is due k periods after
                self.publish_state()
                if self.mode == "realtime":
                    self.tick_timer.reset()  # before the log line, which can take a while on a loaded machine
                self.get_logger().info(f"graph connected, first state published; {self.waiter.describe()}")
            return
        if self.mode == "lockstep" and now - self._wait_since > self.lock_timeout:
            self.loop.steps(False)
            self.get_logger().warning(
                f"lockstep: no answer to state {self.k} within {self.lock_timeout} s; holding {self.u:g} V")
            self.lockstep_advance()

    def lockstep_advance(self) -> None:
        if self.K is not None and self.k >= self.K:
            self.pub_applied.publish(float_to_msg(self.plant.next_applied(self.u)))
            self.finish()
            return
        self.step()
        self._wait_since = time.monotonic()

    # -- reporting ----------------------------------------------------------------
    def summary(self) -> dict:
        s = self.loop.summary(self.rate)
        c = self.env.counts
        s.update(clock=self.mode, published=self.n_published, commands=self.commands, dropped=self.dropped,
                 late=self.late, missed_samples=self.missed, end_stop_hits=self.hits,
                 disturbances=self.disturbances, t=self.t_k(), refused=c.refused, clipped=c.clipped,
                 braked_samples=c.braked, blocked_samples=c.blocked, aged_samples=c.aged,
                 watchdog_trips=c.watchdog_trips, clock_steps=self.clock_steps, untagged=self.answers.refused)
        return s

    def publish_diagnostics(self) -> None:
        level = WARN if (self.plant.at_stop or self.loop.stale or self.dropped) else OK
        msg = "finished" if self.done else ("at end stop" if self.plant.at_stop else "running")
        if self.env_reason and not self.done:
            level, msg = WARN, f"envelope: {self.env_reason}"
        if self.env.watchdog or (self.refusal and self.started and not self.done):
            level = ERROR  # the refusal first: it is why the commands stopped counting
            msg = self.refusal if (self.refusal and self.started) else "watchdog: no command, holding 0 V"
        values = {k: v for k, v in self.summary().items() if not isinstance(v, float) or math.isfinite(v)}
        values["at_stop"] = bool(self.plant.at_stop)
        values.update(self.env.figures())
        values.update(voltage_publishers=self.n_voltage_pubs, commander=self.cmd_check.commander,
                      commander_ok=self.cmd_check.ok and not self.foreign, commander_changes=self.cmd_check.changes)
        self.pub_diag.publish(diagnostic_array(self.t_k(), "sip/plant_sim", level, msg, values))

    def finish(self) -> None:
        """End of the run: report, then exit the node after letting the last messages out."""
        if self.done:
            return
        self.done = True
        self.publish_diagnostics()
        self.get_logger().info(f"run finished at t = {self.t_k():.3f} s")
        self.exit_timer.reset()

    def _exit(self) -> None:
        self.finished = True  # spin_node stops spinning

    def close(self) -> None:
        """Write the loop figures (log and ``stats_file``)."""
        if self.stall_watch is not None:
            self.stall_watch.close()
        s = self.summary()
        # the context may already be shut down (signal): print rather than log to /rosout
        print(f"plant_sim: {format_summary(s)}", file=sys.stderr, flush=True)
        if self.stats_file:
            with open(self.stats_file, "w") as fh:
                json.dump(s, fh, indent=1)

    def on_set(self, params: list[Parameter]) -> SetParametersResult:
        """Validate a change of ``disturbance_kind`` (the one live parameter); apply it or refuse with the reason.

        Every other parameter is read-only (rclpy refuses it before this is
        called), except ``use_sim_time``, which rclpy declares writable: the
        plant's clock is fixed at the start, so it is refused here.
        """
        kind = self.dist_kind
        for p in params:
            if p.name == "disturbance_kind":
                if p.value not in DISTURBANCES:
                    return SetParametersResult(successful=False, reason=(
                        f"disturbance_kind must be one of {tuple(DISTURBANCES)}, got {p.value!r}"))
                kind = p.value
            elif p.name == "use_sim_time":
                return SetParametersResult(successful=False, reason=(
                    "use_sim_time: the plant's clock is fixed at the start (it never follows /clock)"))
        self.dist_kind = kind
        return SetParametersResult(successful=True)


def main(args: list[str] | None = None) -> None:
    """Run the plant until its duration ends, Ctrl-C or shutdown."""
    sys.exit(spin_node(PlantSimNode, args))


if __name__ == "__main__":
    main()
