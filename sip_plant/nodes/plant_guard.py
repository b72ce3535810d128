"""plant_sim's safety wiring: commands through the commander check and the envelope.

A mixin of :class:`sip_plant.nodes.plant_sim.PlantSimNode` (kept apart so
that the node stays short); the rules are the pure ones of
:mod:`sip_plant.envelope` and :mod:`sip_plant.commander`.
"""

from __future__ import annotations

from std_msgs.msg import Float64

from msg_adapters import topics as T
from msg_adapters.scalar import try_msg_to_float
from sip_plant.commander import UNKNOWN
from sip_plant.nodes.guard import endpoints

__all__ = ["CommanderWatch", "PlantGuard"]


class CommanderWatch:
    """Who may command the motor, judged from the graph; shared by plant_sim and plant_bridge.

    The commander (:class:`sip_plant.commander.CommanderCheck`) must be the
    one publisher of ``/sip/voltage``, each controller's topic may be
    published only by that controller and ``/sip/joint_states`` only by the
    plant itself: any other publisher is *foreign*, and commands are refused
    (0 V) while it is there. Needs, on the node:
    ``cmd_check``, ``exclusive_states``, ``started``, ``foreign``, ``refusal``, ``_refusal_logged``,
    ``n_voltage_pubs``, ``answers``, ``motor_off()`` and ``publish_diagnostics()``.
    """

    def accepted_source(self, v: float | None) -> bool:
        """Whether a command of ``v`` (V; None: NaN, inf or broken) may be taken by its source: the commander
        alone (by the graph), and the command answers one of the plant's recent states
        (:class:`sip_plant.commander.AnswerCheck`: a new writer's first messages can come before its match
        is counted)."""
        if not self.cmd_check.ok or self.foreign:
            return False
        if v is None or self.answers.answers(v):
            return True
        self.get_logger().error(
            f"a command of {v:g} V on {T.VOLTAGE} answers none of the last {self.answers.window} states "
            f"(another process's?): refused, 0 V ({self.answers.refused} so far)", throttle_duration_sec=1.0)
        return False

    def on_matched(self, count: int) -> None:
        """The /sip/voltage subscription's matched writers changed: judge the commander at once."""
        self.cmd_check.on_matched(count)
        self.check_commander()

    def check_commander(self) -> None:
        """The publishers of /sip/voltage and of the controllers' topics against the graph."""
        before = self.cmd_check.ok and not self.foreign
        v = self.cmd_check.on_graph(endpoints(self.get_publishers_info_by_topic(T.VOLTAGE)))
        foreign = []
        for topic, name in ((T.STABILIZER_VOLTAGE, "stabilizer"), (T.SWINGUP_VOLTAGE, "swingup")):
            others = sorted({i.node_name for i in self.get_publishers_info_by_topic(topic)} - {name, UNKNOWN})
            if others:
                foreign.append(f"{', '.join(others)} publishing {topic}")
        # the plant's own topic: states from anyone else would steer the controllers
        others = sorted({i.node_name for i in self.get_publishers_info_by_topic(T.STATE)}
                        - {self.get_name(), UNKNOWN}) if self.exclusive_states else []
        if others:
            foreign.append(f"{', '.join(others)} publishing {T.STATE}")
        self.foreign = ("foreign publisher: " + "; ".join(foreign) + ": holding 0 V") if foreign else ""
        n = max(self.cmd_check.matched or 0, len(self.cmd_check.publishers))
        ok = v.ok and not self.foreign
        refusal = "" if ok else (self.foreign or v.reason)
        if before and not ok:
            self.motor_off()
        if refusal != self.refusal or n != self.n_voltage_pubs:
            self.n_voltage_pubs = n
            if self.started:
                if refusal:
                    self.get_logger().error(refusal)
                elif self.refusal and self._refusal_logged:
                    self.get_logger().info(f"commands from {self.cmd_check.commander} accepted again")
                self._refusal_logged = bool(refusal)
            self.refusal = refusal
            self.publish_diagnostics()


class PlantGuard(CommanderWatch):
    """Needs, on the node: ``env``, ``cmd_check``, ``answers``, ``sub_voltage``, ``plant``, ``started``,
    ``dropped``, ``commands``, ``foreign``, ``refusal``, ``env_reason``, ``n_voltage_pubs``,
    ``cmd_timeout``, ``publish_diagnostics``."""

    def take_command(self, msg: Float64, now: float | None) -> bool:
        """Through the commander check and the envelope; False: refused or rejected (0 V held)."""
        v = try_msg_to_float(msg)
        if v is None:
            self.dropped += 1  # NaN, inf or broken, whoever sent it
        # the writers matched with the subscription now, asked of the DDS reader for this very message
        # (its matched event may be dispatched after a new writer's first messages)
        n = self.sub_voltage.get_publisher_count()
        if n != self.cmd_check.matched:
            self.on_matched(n)
        if not self.accepted_source(v) or self.env.settling(now):
            self.env.refuse()  # whose command is it? (or: queued while the loop stood still) 0 V
            return False
        ok = self.env.command(getattr(msg, "data", None), now)
        if ok:
            self.commands += 1
        elif v is not None:
            self.dropped += 1  # finite but absurd
        return ok

    def envelope_output(self, now: float | None, periods: int = 1) -> float:
        """The voltage the envelope lets through now, logging a change of the reason."""
        was = self.env.watchdog
        X = self.plant.X
        u = self.env.output(float(X[0]), float(X[2]), now, periods)
        if self.env.watchdog and not was:
            self.get_logger().error(f"watchdog: no command for {self.cmd_timeout:g} s: holding 0 V")
            self.publish_diagnostics()
        elif was and not self.env.watchdog:
            self.get_logger().info("watchdog: commands again")
        reason = self.env.reason
        if reason != self.env_reason:
            if reason and not self.env.watchdog and "older" not in reason:
                self.get_logger().warning(f"envelope: {reason}", throttle_duration_sec=1.0)
            self.env_reason = reason
        return u

    def motor_off(self) -> None:
        """The commander check has just refused: 0 V now."""
        self.env.hold_zero()

