"""``sip launch``: command lines, clean stop of the processes, the launch file."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from graph_run import REPO, finish, launch

from msg_adapters.bag import read_run
from sip_control import graph as L


def _params(argv: list[str]) -> dict[str, str]:
    """The ``-p node:name:=value`` of a command line (qualified with the node's name)."""
    node = argv[argv.index("-m") + 1].rsplit(".", 1)[1]
    out = {}
    for prev, a in zip(argv, argv[1:], strict=False):
        if prev == "-p":
            name, value = a.split(":=", 1)
            assert name.startswith(node + ":"), a
            out[name[len(node) + 1:]] = value
    return out


@pytest.mark.ros
def test_launch_options_beat_the_node_sections_of_the_params_file(ros_env, tmp_path):
    cfg = tmp_path / "sip.yaml"
    cfg.write_text((REPO / "config" / "sip.yaml").read_text()
                   + "plant_sim:\n  ros__parameters:\n    clock: realtime\n    rate: 250.0\n")
    argv = L.commands(L.GraphOptions(params=str(cfg), clock="lockstep", rate=1000.0, record=False))["plant_sim"]
    code = ("import sys, rclpy; from rclpy.node import Node; rclpy.init(args=sys.argv); n = Node('plant_sim'); "
            "print(n.declare_parameter('clock', '').value, n.declare_parameter('rate', 0.0).value)")
    r = subprocess.run([sys.executable, "-c", code, *argv[argv.index("--ros-args"):]], capture_output=True,
                       text=True, timeout=60, env=ros_env)
    assert r.stdout.split() == ["lockstep", "1000.0"], r.stdout + r.stderr


def _launch_file_nodes(monkeypatch, overrides: dict[str, str]) -> list[dict]:
    """Run ``launch/sip.launch.py``'s generator with stand-ins for launch and launch_ros.

    The stand-ins record what the file asks for: its arguments' defaults and
    the keyword arguments of every ``Node``; the graph definition it calls
    is the real one.
    """
    import importlib.util
    import types

    made: list[dict] = []

    class Recorded:
        def __init__(self, *args, **kwargs):
            self.args, self.kwargs = args, kwargs

    class Node(Recorded):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            made.append(kwargs)

    class LaunchConfiguration:
        def __init__(self, name):
            self.name = name

        def perform(self, context):
            return context[self.name]

    stubs = {
        "ament_index_python": {}, "ament_index_python.packages": {"get_package_share_directory": lambda _: str(REPO)},
        "launch": {"LaunchDescription": Recorded}, "launch.actions": {
            n: Recorded for n in ("DeclareLaunchArgument", "EmitEvent", "OpaqueFunction", "RegisterEventHandler")},
        "launch.event_handlers": {"OnProcessExit": Recorded}, "launch.events": {"Shutdown": Recorded},
        "launch.substitutions": {"LaunchConfiguration": LaunchConfiguration},
        "launch_ros": {}, "launch_ros.actions": {"Node": Node},
    }
    for name, attrs in stubs.items():
        mod = types.ModuleType(name)
        mod.__dict__.update(attrs)
        monkeypatch.setitem(sys.modules, name, mod)
    spec = importlib.util.spec_from_file_location("sip_launch_file", REPO / "launch" / "sip.launch.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    desc = module.generate_launch_description()
    declared = {a.args[0]: a.kwargs["default_value"] for a in desc.args[0] if a.args}
    opaque = desc.args[0][-1]
    opaque.kwargs["function"]({**declared, **overrides})
    return made


@pytest.mark.parametrize("overrides", [
    {},
    {"clock": "lockstep", "rate": "200.0", "duration": "3.0", "record": "false", "method": "sdre"},
    {"initial_state": "[0.0, 3.141592653589793, 0.0, 0.0]", "bag": "/tmp/x_bag", "autostart": "false"},
])
def test_the_launch_file_starts_the_nodes_of_sip_launch(monkeypatch, overrides):
    """Same nodes, executables, parameters and environment defaults as ``sip launch`` for the same options."""
    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)
    monkeypatch.delenv("SIP_EXECUTOR", raising=False)
    made = _launch_file_nodes(monkeypatch, overrides)
    cfg = str(REPO / "config" / "sip.yaml")
    initial = yaml.safe_load(overrides.get("initial_state", "[0.0, 0.17453292519943295, 0.0, 0.0]"))
    o = L.GraphOptions(params=cfg, clock=overrides.get("clock", "realtime"), rate=float(overrides.get("rate", 500)),
                       duration=float(overrides.get("duration", 0)), initial_state=initial,
                       record=overrides.get("record", "true") == "true", bag=overrides.get("bag"),
                       method=overrides.get("method"), autostart=overrides.get("autostart", "true") == "true")
    spec = L.graph_spec(o)
    assert [m["name"] for m in made] == list(spec) == [m["executable"] for m in made]
    for m in made:
        s = spec[m["name"]]
        assert m["parameters"] == [cfg, s.parameters]
        assert m["additional_env"]["ROS_DOMAIN_ID"] == L.ENV_DEFAULTS["ROS_DOMAIN_ID"]
        assert m["additional_env"] == {k: v for k, v in L.graph_env(o.clock).items() if k not in os.environ}
    # and sip launch's command lines carry exactly these parameters, each qualified with its node's name
    argvs = L.commands(o)
    for name, s in spec.items():
        assert L.ros_args(s.parameters, name) == argvs[name][6:]


def test_command_lines_lockstep_and_realtime(tmp_path):
    cfg = REPO / "config" / "sip.yaml"
    o = L.GraphOptions(params=str(cfg), clock="lockstep", rate=1000.0, duration=3.0, record=True,
                       bag=str(tmp_path / "b"), initial_state=[0.0, 0.1, 0.0, 0.0])
    cmds = L.commands(o)
    assert list(cmds)[0] == "plant_sim" and {"stabilizer", "supervisor", "recorder"} <= set(cmds)
    assert list(cmds)[-1] == "recorder"
    for argv in cmds.values():
        assert argv[argv.index("--params-file") + 1] == str(cfg)
    plant = _params(cmds["plant_sim"])
    assert plant["clock"] == "lockstep" and float(plant["rate"]) == 1000.0 and float(plant["duration"]) == 3.0
    assert plant["initial_state"] == "[0.0,0.1,0.0,0.0]"
    assert int(plant["start_subscribers"]) == len(cmds) - 1
    assert "'/sip/applied_voltage=1'" in plant["start_topics"]
    assert _params(cmds["stabilizer"])["use_sim_time"] == "true"
    assert _params(cmds["supervisor"])["use_sim_time"] == "true"
    assert "use_sim_time" not in plant and "use_sim_time" not in _params(cmds["recorder"])
    assert _params(cmds["recorder"])["output"] == str(tmp_path / "b")
    o = L.GraphOptions(params=str(cfg), record=False)
    cmds = L.commands(o)
    assert "recorder" not in cmds and _params(cmds["stabilizer"])["use_sim_time"] == "false"
    assert int(_params(cmds["plant_sim"])["start_subscribers"]) == len(cmds) - 1


TRAP = """
import signal, sys, time
name = sys.argv[1]
def h(s, f):
    print(name, time.monotonic(), flush=True)
    sys.exit(0)
signal.signal(signal.SIGINT, h)
time.sleep(60)
"""


@pytest.mark.realtime
def test_graph_stops_every_process_recorder_last(tmp_path):
    script = tmp_path / "trap.py"
    script.write_text(TRAP)
    names = ["plant_sim", "stabilizer", "supervisor", "recorder"]
    g = L.Graph({n: [sys.executable, str(script), n] for n in names}, log_dir=str(tmp_path / "logs"))
    time.sleep(1.0)
    exits = g.stop(timeout=5.0)
    assert exits == dict.fromkeys(names, 0)
    stopped = {n: float((tmp_path / "logs" / f"{n}.log").read_text().split()[1]) for n in names}
    assert stopped["recorder"] >= max(v for n, v in stopped.items() if n != "recorder")


@pytest.mark.realtime
def test_graph_kills_what_ignores_sigint(tmp_path):
    g = L.Graph({"plant_sim": [sys.executable, "-c",
                               "import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); "
                               "signal.signal(signal.SIGTERM, signal.SIG_IGN); time.sleep(60)"]})
    time.sleep(0.5)
    t0 = time.monotonic()
    # SIGUSR1 before SIGKILL (for a node's stacks): a process without a handler for it dies of that
    assert g.stop(timeout=0.5)["plant_sim"] in (-signal.SIGKILL, -signal.SIGUSR1)
    # Graph.stop: 0.5 s after SIGINT, 0.5 s after SIGTERM, 0.5 s after SIGUSR1, up to 0.5 s after SIGKILL:
    # 2 s by design; the remaining 3 s are for a loaded machine (a wall-clock bound: realtime)
    assert time.monotonic() - t0 < 5.0


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.realtime
def test_realtime_launch_interrupted_shuts_down_cleanly(ros_env, tmp_path):
    bag = tmp_path / "bag"
    proc = launch(ros_env, tmp_path, "--clock", "realtime", "--record", "--bag", str(bag))
    end = time.monotonic() + 60
    while time.monotonic() < end and not (tmp_path / "logs" / "plant_sim.log").exists():
        time.sleep(0.2)
    while time.monotonic() < end and "first state" not in (tmp_path / "logs" / "plant_sim.log").read_text():
        time.sleep(0.2)
    time.sleep(3.0)
    proc.send_signal(signal.SIGINT)
    out = finish(proc, tmp_path, timeout=60)
    assert "steps without a fresh command" in out
    run = read_run(bag)
    assert len(run.t) > 500  # about 3 s at 500 Hz
    assert run.counts["/sip/voltage"] > 0  # how many in time is what sip bench-loop measures
    assert "balance" in [m for _, m in run.modes]  # (a fault on an overloaded machine is possible)
    # the plant never runs ahead of the wall clock: no state reached the recorder before its stamp, the time its
    # sample was due (one clock, the host's; 0.1 ms for the reading of it). A timer's catch-up ticks after a
    # stall once each integrated a period not yet due: states arrived up to 1.2 ms before their stamps
    lead = (run.stamp_ns - run.recv_ns) * 1e-9
    assert lead.max() < 1e-4, f"a state received {lead.max() * 1e3:.3f} ms before its stamp"


def test_launch_reports_a_broken_params_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("not: [valid")
    r = subprocess.run([sys.executable, "-m", "sip_control.cli", "launch", "--params", str(bad), "--no-record",
                        "--duration", "1"], cwd=REPO, capture_output=True, text=True, timeout=60,
                       env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin", "ROS_DOMAIN_ID": "231",
                            "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"})
    assert r.returncode != 0
    assert "Traceback" not in r.stderr
    assert Path(bad).name in r.stderr or "error" in r.stderr.lower()


HUNG = ("import faulthandler, signal, time\n"
        "signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
        "signal.signal(signal.SIGTERM, signal.SIG_IGN)\n"
        "faulthandler.register(signal.SIGUSR1, all_threads=True)\n"
        "def stuck():\n"
        "    time.sleep(60)\n"
        "print('up', flush=True)\n"
        "stuck()\n")


@pytest.mark.realtime
def test_stop_dumps_the_stacks_of_a_node_that_ignores_sigint_and_sigterm(tmp_path, capsys):
    g = L.Graph({"stuck": [sys.executable, "-c", HUNG]}, str(tmp_path))
    log = tmp_path / "stuck.log"
    end = time.monotonic() + 10
    while "up" not in log.read_text() and time.monotonic() < end:
        time.sleep(0.05)
    exits = g.stop(timeout=0.3)
    assert exits == {"stuck": -signal.SIGKILL}
    text = log.read_text()
    assert "in stuck" in text and "Current thread" in text, text  # where it was stuck, before SIGKILL
    err = capsys.readouterr().err
    assert "did not stop on SIGINT and SIGTERM" in err
    assert "in stuck" in err, err  # the stacks reach the caller too (a CI log has no node logs)


@pytest.mark.ros
def test_a_node_prints_its_stacks_on_sigusr1_and_runs_on(ros_env, tmp_path):
    log = open(tmp_path / "swingup.log", "w")
    p = subprocess.Popen([sys.executable, "-m", "sip_control.nodes.swingup", "--ros-args", "-p",
                          "min_subscribers:=0"], cwd=REPO, env={**ros_env, "PYTHONPATH": str(REPO)},
                         stdout=log, stderr=subprocess.STDOUT)
    try:
        end = time.monotonic() + 30
        while "ready" not in (tmp_path / "swingup.log").read_text() and time.monotonic() < end:
            time.sleep(0.1)
        p.send_signal(signal.SIGUSR1)
        time.sleep(0.5)
        assert p.poll() is None  # still running
        p.send_signal(signal.SIGINT)
        assert p.wait(timeout=10) == 0
    finally:
        if p.poll() is None:
            p.kill()
        log.close()
    text = (tmp_path / "swingup.log").read_text()
    assert "spin_node" in text and "Current thread" in text, text


HANGS_IN_TEARDOWN = (
    "import sys, time\n"
    "from rclpy.node import Node\n"
    "from msg_adapters.ros import runtime\n"
    "class Done(Node):\n"
    "    finished = True\n"
    "    def __init__(self):\n"
    "        super().__init__('teardown_hang')\n"
    "    def destroy_node(self):\n"
    "        print('destroying', flush=True)\n"
    "        time.sleep(60)  # as the middleware's node destruction once did\n"
    "sys.exit(runtime.spin_node(Done))\n")


@pytest.mark.ros
def test_a_node_whose_teardown_hangs_exits_within_the_bound_with_its_stacks(ros_env):
    from msg_adapters.ros.runtime import TEARDOWN_LIMIT

    # the 600 s hang would outlast the 120 s of subprocess.run's timeout
    r = subprocess.run([sys.executable, "-c", HANGS_IN_TEARDOWN], cwd=REPO,
                       env={**ros_env, "PYTHONPATH": str(REPO)}, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr  # the run's own status
    assert "destroying" in r.stdout
    assert f"teardown: not over after {TEARDOWN_LIMIT:g} s" in r.stderr, r.stderr
    assert "in destroy_node" in r.stderr, r.stderr  # where it hung


HOLDS_THE_LOCK_IN_TEARDOWN = HANGS_IN_TEARDOWN.replace(
    "time.sleep(60)",
    "import ctypes; ctypes.PyDLL(None).sleep(60)  # a C call that keeps the interpreter's lock, as rcl's did")


@pytest.mark.ros
def test_a_teardown_that_hangs_holding_the_interpreters_lock_is_cut_and_not_counted_as_a_failure(ros_env, tmp_path):
    """The middleware's node destruction hung once holding the GIL (the bound's watcher could not run):
    faulthandler ends the process with status 1 after the bound; the launcher reads the node's log, counts the
    run's status (0) and says that the teardown was cut (``teardown_cut``)."""
    from msg_adapters.ros.runtime import TEARDOWN_LIMIT
    from sip_control.graph.process import Graph

    code = f"import sys; sys.path.insert(0, {str(REPO)!r})\n" + HOLDS_THE_LOCK_IN_TEARDOWN
    t0 = time.monotonic()
    graph = Graph({"hang": [sys.executable, "-c", code]}, str(tmp_path))
    while not graph.exited() and time.monotonic() - t0 < 60:
        time.sleep(0.1)
    assert graph.procs["hang"].returncode == 1  # faulthandler's exit
    assert time.monotonic() - t0 < 30
    log = (tmp_path / "hang.log").read_text()
    assert "Timeout (" in log and " in destroy_node" in log and "teardown: not over" not in log, log
    assert graph.exited() == {"hang": 0} and graph.cut_teardowns == {"hang"}
    assert graph.stop() == {"hang": 0}
    assert TEARDOWN_LIMIT < 30


def test_teardown_cut_is_only_a_hang_in_the_teardowns_calls_after_a_clean_run():
    from sip_control.graph.process import teardown_cut

    stack = ('Timeout (0:00:03)!\nThread 0x00007f05 (most recent call first):\n'
             '  File "/x/rclpy/node.py", line 1965 in {f}\n'
             '  File "/x/msg_adapters/ros/runtime.py", line 162 in spin_node\n'
             '  File "/x/sip_plant/nodes/plant_sim.py", line 496 in main\n')
    assert teardown_cut("run over\n" + stack.format(f="destroy_node"))
    assert teardown_cut(stack.format(f="try_shutdown"))
    assert teardown_cut("teardown: not over after 2 s (the middleware's destruction of the node hangs)")
    assert not teardown_cut(stack.format(f="close"))  # the node's own close (the recorder's bag): not forgiven
    assert not teardown_cut("Traceback (most recent call last):\n  x\nValueError\n" + stack.format(f="destroy_node"))
    assert not teardown_cut("Timeout (0:00:03)!\n  File \"/x/y.py\", line 3 in on_state\n")
    assert not teardown_cut("")


def test_loop_nodes_under_sched_fifo_start_two_at_once():
    """``--rt-priority``: two loop nodes build their stabilizers at once under SCHED_FIFO on this machine.

    As a node starts (its package imported first, :data:`sip_plant.nodes.NODE_ENV`), in the environment of
    the shell without the graph's defaults: with OpenBLAS's default thread pool, its workers spin at the
    priority of the threads they wait for, and two such processes on two cores never finished their Riccati
    solve (the graph of ``sip launch --rt-priority 10`` never started).
    """
    from sip_control.graph.process import _fifo

    code = ("import sip_control.nodes; "  # as a node starts: its package first
            "from sip_control.stabilizers import make_stabilizer; from sip_plant.params import load_params; "
            "p = load_params(); [make_stabilizer(m, p, [800, 150, 1, 1], 0.1) for m in ('lqr', 'power_series')]; "
            "print('built')")
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except OSError:
        pytest.skip("SCHED_FIFO not permitted here (needs root or CAP_SYS_NICE)")
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    procs = [subprocess.Popen([sys.executable, "-c", code], cwd=REPO, env=env, preexec_fn=_fifo(10),
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True) for _ in range(2)]
    outs = []
    try:
        for p in procs:
            outs.append(p.communicate(timeout=60)[0])
    except subprocess.TimeoutExpired:
        pytest.fail("a node's stabilizer build under SCHED_FIFO did not finish in 60 s")
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    assert all(p.returncode == 0 and "built" in o for p, o in zip(procs, outs, strict=True)), outs


def test_rt_priority_puts_the_recorder_one_below_the_loop():
    """``--rt-priority N``: the loop's nodes at N, the recorder at N - 1 (it must keep up, or the reliable
    writers repair its gaps in the loop's time), a viewer at normal scheduling."""
    from sip_control.graph.process import Graph

    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except OSError:
        pytest.skip("SCHED_FIFO not permitted here (needs root or CAP_SYS_NICE)")
    sleeper = [sys.executable, "-c", "import time; time.sleep(30)"]
    g = Graph({n: sleeper for n in ("plant_sim", "supervisor", "recorder", "foxglove_bridge")}, rt_priority=10)
    try:
        got = {n: (os.sched_getscheduler(p.pid), os.sched_getparam(p.pid).sched_priority)
               for n, p in g.procs.items()}
    finally:
        g.stop(timeout=2.0)
    assert got == {"plant_sim": (os.SCHED_FIFO, 10), "supervisor": (os.SCHED_FIFO, 10),
                   "recorder": (os.SCHED_FIFO, 9), "foxglove_bridge": (os.SCHED_OTHER, 0)}, got
