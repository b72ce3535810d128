"""The plant's safety policies, pure (no ROS): envelope, start gate, one commander."""

from __future__ import annotations

import math

import pytest

from msg_adapters.answer import carries, stamp_tag, tag_answer
from sip_plant.commander import UNKNOWN, AnswerCheck, CommanderCheck, answer_window
from sip_plant.envelope import Envelope
from sip_plant.params import EnvelopeParams, Limits, ParameterError, load_envelope
from sip_plant.startgate import Endpoint, Graph, StartGate


def _env(**kw) -> Envelope:
    args = dict(voltage_limit=10.0, soft_limit=0.37, brake_voltage=10.0, command_timeout=0.2,
                max_command_age=0.1, max_command=100.0)
    args.update(kw)
    return Envelope(**args)


def test_commands_are_clipped_and_bad_ones_give_0_v_and_are_counted():
    e = _env()
    assert e.command(3.0, 0.0) and e.output(0.0, 0.0, 0.0) == 3.0
    assert e.command(12.0, 0.0) and e.output(0.0, 0.0, 0.0) == 10.0 and e.counts.clipped == 1
    for bad in (math.nan, math.inf, -math.inf, 1e39, -101.0, "x", None):
        assert e.command(5.0, 0.0)
        assert not e.command(bad, 0.0)
        assert e.output(0.0, 0.0, 0.0) == 0.0
    assert e.counts.nonfinite == 5 and e.counts.absurd == 2


def test_watchdog_latches_until_a_fresh_command():
    e = _env()
    assert e.output(0.0, 0.0, 0.0) == 0.0 and not e.watchdog  # no command yet: 0 V, not a trip
    e.command(2.0, 1.0)
    assert e.output(0.0, 0.0, 1.05) == 2.0
    assert e.output(0.0, 0.0, 1.15) == 0.0 and not e.watchdog and e.counts.aged == 1  # older than 0.1 s
    assert e.output(0.0, 0.0, 1.25) == 0.0 and e.watchdog and e.counts.watchdog_trips == 1
    assert e.output(0.0, 0.0, 1.26) == 0.0 and e.counts.watchdog_trips == 1
    e.refuse()  # a refused command does not clear it
    assert e.watchdog and e.output(0.0, 0.0, 1.27) == 0.0
    e.command(-1.0, 1.3)
    assert not e.watchdog and e.output(0.0, 0.0, 1.3) == -1.0


def test_after_a_stall_the_commands_queued_during_it_are_refused():
    """A frozen loop runs again at t = 5.0: the command taken just before (queued while it stood still) and those
    received within the settle time give 0 V; the first one after it is applied."""
    e = _env()
    e.command(4.0, 4.999)                      # processed as the process resumed, sent before the freeze
    e.stalled(5.0, 0.004)
    assert e.output(0.0, 0.0, 5.0) == 0.0 and e.counts.stalls == 1
    assert e.settling(5.002) and e.counts.stale == 1    # the node refuses it (Envelope.refuse)
    assert not e.settling(5.004) and not e.settling(None)
    assert e.command(3.0, 5.005) and e.output(0.0, 0.0, 5.005) == 3.0


def test_the_age_limit_is_at_most_the_watchdog_time():
    e = _env(command_timeout=0.03, max_command_age=0.1)
    e.command(2.0, 0.0)
    assert e.output(0.0, 0.0, 0.029) == 2.0 and e.output(0.0, 0.0, 0.031) == 0.0 and e.watchdog


def test_lockstep_has_no_wall_clock_rules():
    e = _env()
    e.command(2.0, None)
    assert e.output(0.0, 0.0, None) == 2.0


@pytest.mark.parametrize("x, xdot, u, expect", [
    (0.38, 0.5, 5.0, -10.0),    # outward: brake toward the centre, whatever is commanded
    (0.38, 0.5, -3.0, -10.0),
    (-0.38, -0.5, -5.0, 10.0),
    (0.38, 0.0, 5.0, 0.0),      # at rest beyond it: an outward command is 0 V
    (0.38, -0.2, 5.0, 0.0),     # moving inward: still never outward
    (0.38, -0.2, -2.0, -2.0),   # an inward command passes (homing)
    (-0.38, 0.0, 2.0, 2.0),
    (0.36, 0.5, 5.0, 5.0),      # inside: untouched
])
def test_soft_limit_never_pushes_outward(x, xdot, u, expect):
    e = _env()
    e.command(u, 0.0)
    assert e.output(x, xdot, 0.0) == expect


def test_soft_limit_with_the_0_v_rule():
    e = _env(brake_voltage=0.0)
    e.command(5.0, 0.0)
    assert e.output(0.38, 0.5, 0.0) == 0.0
    assert e.output(math.nan, 0.0, 0.0) == 0.0


def test_braking_keeps_the_cart_off_the_end_stops_where_0_v_does_not():
    from sip_plant.integrate import Plant
    from sip_plant.params import load_params
    p, lim = load_params(), load_limits_()
    reach = {}
    for brake in (0.0, 10.0):
        e = _env(brake_voltage=brake)
        plant = Plant(p, [0.30, 0.0, 0.8, 0.0], 1e-3, lim, end_stops=True)
        xmax = 0.0
        for _ in range(1000):
            e.command(10.0, None)  # a runaway commander pushing outward all the time
            plant.advance(e.output(plant.X[0], plant.X[2], None), 2)
            xmax = max(xmax, plant.X[0])
        reach[brake] = xmax
    assert reach[10.0] < reach[0.0] and reach[10.0] < lim.track


def load_limits_() -> Limits:
    from sip_plant.params import load_limits
    return load_limits()


def test_envelope_params_from_the_config_and_their_checks():
    env = load_envelope()
    assert env.soft_limit < Limits().track
    with pytest.raises(ParameterError, match="soft_limit"):
        EnvelopeParams(soft_limit=0.45).check_against(Limits())
    with pytest.raises(ParameterError, match="max_command"):
        EnvelopeParams(max_command=5.0).check_against(Limits())
    with pytest.raises(ParameterError, match="must be > 0"):
        EnvelopeParams(max_command_age=0.0)
    with pytest.raises(ValueError):
        _env(command_timeout=0.0)


# -- start gate -----------------------------------------------------------------

def _graph(subs: dict[str, list[str]], pubs: dict[str, list[str]]) -> Graph:
    return Graph(publishers={t: [Endpoint(n) for n in ns] for t, ns in pubs.items()},
                 subscribers={t: [Endpoint(n) for n in ns] for t, ns in subs.items()})


LAUNCH_TOPICS = {"/sip/voltage": 2, "/sip/stabilizer/voltage": 2, "/sip/swingup/voltage": 2,
                 "/sip/applied_voltage": 1, "/sip/mode": 1}


def test_start_gate_derives_the_nodes_of_sip_launch():
    g = StartGate(4, LAUNCH_TOPICS)
    assert g.nodes == {"stabilizer", "swingup", "recorder"}  # and the commander
    assert StartGate(2, {"/sip/voltage": 1, "/sip/stabilizer/voltage": 1}).nodes == {"stabilizer"}


@pytest.mark.parametrize("commander", ["supervisor", ""])
def test_an_observer_does_not_open_the_gate_before_the_supervisor_listens(commander):
    g = StartGate(2, {"/sip/voltage": 1, "/sip/stabilizer/voltage": 1}, commander)
    # the stabilizer and an observer subscribe; the supervisor publishes but does not listen yet
    early = _graph({"/sip/joint_states": ["stabilizer", "observer"], "/sip/voltage": ["plant_sim", "observer"],
                    "/sip/stabilizer/voltage": ["observer"]},
                   {"/sip/voltage": ["supervisor"], "/sip/stabilizer/voltage": ["stabilizer"]})
    assert not g.ready(early)
    assert "supervisor not subscribed to /sip/joint_states" in g.missing(early)
    full = _graph({"/sip/joint_states": ["stabilizer", "observer", "supervisor"], "/sip/voltage": ["plant_sim"],
                   "/sip/stabilizer/voltage": ["supervisor"]},
                  {"/sip/voltage": ["supervisor"], "/sip/stabilizer/voltage": ["stabilizer"]})
    assert g.ready(full), g.missing(full)
    assert g.commander_in(full) == "supervisor"
    two = _graph(full.subscribers and {t: [e.node for e in es] for t, es in full.subscribers.items()},
                 {"/sip/voltage": ["supervisor", "observer"], "/sip/stabilizer/voltage": ["stabilizer"]})
    assert not g.ready(two)


def test_start_gate_with_a_probe_as_commander_and_at_once():
    g = StartGate(1, {}, commander="probe")
    assert not g.ready(_graph({"/sip/joint_states": ["other"]}, {"/sip/voltage": ["probe"]}))
    assert g.ready(_graph({"/sip/joint_states": ["probe"]}, {"/sip/voltage": ["probe"]}))
    assert StartGate(0, {}).ready(Graph())


# -- one commander ----------------------------------------------------------------

def test_an_observer_publishing_commands_is_not_taken_for_the_commander():
    g = StartGate(2, {"/sip/voltage": 1, "/sip/stabilizer/voltage": 1})
    # the observer publishes /sip/voltage and listens to the states, but not to the stabilizer's voltage
    obs = _graph({"/sip/joint_states": ["stabilizer", "observer"], "/sip/voltage": ["plant_sim"]},
                 {"/sip/voltage": ["observer"], "/sip/stabilizer/voltage": ["stabilizer"]})
    assert "observer not subscribed to /sip/stabilizer/voltage" in g.missing(obs)
    assert "no single named publisher of /sip/voltage (the commander)" in g.missing(
        _graph({}, {"/sip/voltage": ["_NODE_NAME_UNKNOWN_"]}))


def test_the_commander_is_learnt_once_and_then_fixed():
    c = CommanderCheck("/sip/voltage")
    c.learn = True
    assert not c.on_graph([Endpoint("a"), Endpoint("b")]).ok and not c.commander
    assert c.on_graph([Endpoint("first", "/", (1,))]).ok and c.commander == "first"
    assert not c.on_graph([Endpoint("second", "/", (2,))]).ok
    d = CommanderCheck("/sip/voltage")  # a plant with a start gate: it names the commander
    assert not d.on_graph([Endpoint("early", "/", (1,))]).ok
    assert d.set_commander("supervisor").ok is False
    assert d.on_graph([Endpoint("supervisor", "/", (3,))]).ok


def test_only_the_commander_alone_is_accepted():
    c = CommanderCheck("/sip/voltage", "supervisor")
    assert not c.ok
    sup = Endpoint("supervisor", "/", (1,))
    c.on_matched(1)
    assert c.on_graph([sup]).ok and c.gid == (1,)
    # a rogue writer matches: refused at once, before the graph names it
    v = c.on_matched(2)
    assert not v.ok and "2 publishers" in v.reason
    assert not c.on_graph([sup, Endpoint(UNKNOWN, "/", (2,))]).ok
    c.on_graph([sup, Endpoint("rogue", "/", (2,))])
    assert not c.ok and c.refusals == 1
    c.on_matched(1)
    assert not c.ok  # the graph still shows it
    assert c.on_graph([sup]).ok


def test_a_stranger_alone_or_unnamed_is_refused_and_a_restarted_commander_is_taken():
    c = CommanderCheck("/sip/voltage", "supervisor")
    c.on_matched(1)
    assert "is /rogue" in c.on_graph([Endpoint("rogue", "/", (3,))]).reason
    assert not c.on_graph([Endpoint(UNKNOWN, "/", (3,))]).ok
    assert not c.on_graph([Endpoint("supervisor", "/other", (3,))]).ok
    assert c.on_graph([Endpoint("supervisor", "/", (4,))]).ok
    assert c.on_graph([Endpoint("supervisor", "/", (5,))]).ok and c.changes == 1


def test_a_command_is_taken_only_as_an_answer_to_one_of_the_last_states():
    """AnswerCheck: 0 V always, non-finite left to the envelope, else the tag of one of the last ``window``."""
    assert answer_window(0.03, 500.0) == 17 and answer_window(0.1, 500.0) == 52
    a = AnswerCheck(answer_window(0.03, 500.0))
    stamps = [1_700_000_000_000_000_000 + 2_000_000 * k for k in range(40)]
    assert a.answers(0.0) and a.answers(-0.0) and a.answers(math.nan) and a.answers(math.inf)
    assert not a.answers(tag_answer(2.0, stamp_tag(stamps[0])))   # no state published yet
    for t in stamps[:20]:
        a.published(t)
    for k in range(3, 20):   # the last 17
        assert a.answers(tag_answer(-3.5, stamp_tag(stamps[k]))), k
    assert not a.answers(tag_answer(-3.5, stamp_tag(stamps[2])))   # 18 states old: older than any hold
    assert not a.answers(tag_answer(1.0, stamp_tag(stamps[25])))   # a state not published yet
    # a rogue's plausible constant: its low bits are no recent state's tag
    recent = {stamp_tag(t) for t in stamps[3:20]}
    rogue = next(v for v in (7.77, 7.78, 7.79) if not any(carries(v, t) for t in recent))
    assert not a.answers(rogue)
    assert a.refused == 4
    with pytest.raises(ValueError):
        AnswerCheck(0)


# -- the link: values and replayed frames ---------------------------------------------

def _connected():
    from sip_plant.hardware.device import Device
    from sip_plant.hardware.link import HostLink
    from sip_plant.params import PlantParams
    dev, link = Device(PlantParams(), Limits(), None, now=0.0), HostLink()
    link.receive(b"".join(dev.receive(link.open(0.0), 0.0)), 0.0)
    link.receive(b"".join(dev.step(0.002)), 0.002)
    assert link.phase == "streaming"
    return dev, link


@pytest.mark.parametrize("v", [math.nan, math.inf, -math.inf, 1e39, -1e39, 1e6, "x"])
def test_the_link_never_raises_on_a_value_and_sends_0_v_with_the_motor_off(v):
    from sip_plant.hardware import protocol as pr
    dev, link = _connected()
    dev.receive(link.command(2.0, 0.003), 0.003)
    assert dev._cmd_voltage == 2.0
    data = link.command(v, 0.004)  # would be struct.error / OverflowError when packed as it is
    dev.receive(data, 0.004)
    assert link.bad_commands == 1 and dev.stats.rejected == 0
    assert dev.last_command == pr.Command(0.0, False)
    dev.receive(link.command(25.0, 0.005), 0.005)  # within 10x the device's limit: clipped
    assert dev.last_command.voltage == 10.0 and link.bad_commands == 1


def test_replayed_and_reordered_states_are_counted_and_not_returned():
    dev, link = _connected()
    frames = []
    for k in range(3):
        frames += dev.step(0.004 + 0.002 * k)
    got = link.receive(b"".join(frames), 0.01)
    assert len(got) == 3
    again = link.receive(b"".join(frames), 0.011)  # the same frames once more (a replay)
    older = link.receive(frames[0], 0.012)
    assert again == [] and older == [] and link.duplicates == 4
    assert len(link.receive(b"".join(dev.step(0.012)), 0.012)) == 1  # the stream goes on
