"""``sip watch``: the screen's model and formatting (pure), and the screen itself under tmux against a graph."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time

import pytest
from graph_run import REPO, finish_any, launch

from sip_control.watch import ERROR, OK, WARN, WatchState, fmt_age, fmt_signed, parse_value, wrap_deg

# -- the model and its formatting (no ROS) ------------------------------------------------------------

PLANT_VALUES = {"rate": "500.0", "samples": "12000", "answered": "11990", "latency_median": "0.00021",
                "latency_p99": "0.0009", "latency_max": "0.0031", "stale_steps": "12", "stale_share": "0.001",
                "longest_gap": "0.004", "at_stop": "False", "watchdog": "False", "voltage_publishers": "1",
                "clock": "realtime"}


def row(state: WatchState, label: str, now: float = 10.0) -> str:
    (r,) = [r for r in state.lines(now) if r.startswith(label)]
    return r


def test_formatting_helpers():
    assert wrap_deg(0.0) == 0.0 and wrap_deg(3.14159265358979) == pytest.approx(180.0)
    assert wrap_deg(-0.1) == pytest.approx(-5.7296, abs=1e-3) and wrap_deg(2 * 3.14159265358979 + 0.1) == \
        pytest.approx(5.7296, abs=1e-3)
    assert wrap_deg(-3.2) == pytest.approx(176.65, abs=0.01)
    assert fmt_signed(1.23456, 8, 2) == "   +1.23" and fmt_signed(None, 4, 1) == "   -"
    assert fmt_signed(float("nan"), 4, 1) == " nan"
    assert fmt_age(0.0123) == "12 ms" and fmt_age(3.44) == "3.4 s" and fmt_age(600) == "10 min"
    assert parse_value("0.5") == 0.5 and parse_value("True") is True and parse_value("realtime") == "realtime"


def test_empty_screen_says_what_is_missing():
    s = WatchState(started=0.0)
    lines = s.lines(1.0)
    assert lines[0].startswith("sip watch") and "0 states" in lines[0]
    assert row(s, "mode") == "mode        (no mode yet)"
    assert row(s, "state") == "state       (no state yet)"
    assert row(s, "voltage") == ("voltage     stabilizer       - V   swing-up       - V   command       - V   "
                                 "applied       - V")
    assert row(s, "loop") == "loop        (no plant diagnostics yet)"
    assert row(s, "last fault") == "last fault  none"
    assert row(s, "keys") == "keys        g start   s stop   r reset   h home   q quit"
    assert row(s, "status").startswith("status      connected")


def test_state_voltages_and_loop_figures():
    s = WatchState(started=0.0)
    s.on_mode("balance", 2.0)
    s.on_state(1.5, (0.0123, -0.0075, 0.01, -0.2), 9.9)
    for which, v in (("stabilizer", 0.52), ("swingup", -1.2), ("command", 0.52), ("applied", 0.5)):
        s.on_voltage(which, v, 9.9)
    s.on_diagnostic("sip/plant_sim", OK, "running", PLANT_VALUES, 9.0)
    assert row(s, "mode") == "mode        balance     for 8.0 s"
    assert row(s, "state") == ("state       x    +12.3 mm   alpha    -0.43 deg   xdot  +0.010 m/s   "
                               "alphadot   -0.20 rad/s")
    assert row(s, "voltage") == ("voltage     stabilizer  +0.520 V   swing-up  -1.200 V   command  +0.520 V   "
                                 "applied  +0.500 V")
    assert row(s, "loop") == ("loop        500 Hz   12000 steps   latency median 0.210 p99 0.900 max 3.100 ms   "
                              "stale steps 12 (0.10 %)")
    assert row(s, "plant") == "plant       OK    running (sip/plant_sim)"
    # no state for more than a second: said so
    assert row(s, "state", now=12.0).endswith("(no state for 2.1 s)")
    # the bridge's figures lack some keys: the rest still shows
    s.on_diagnostic("sip/plant_bridge", WARN, "waiting for the graph before publishing states",
                    {"rate": "500.0", "watchdog": "True"}, 10.0)
    assert row(s, "loop") == "loop        500 Hz   WATCHDOG"
    assert row(s, "plant") == "plant       WARN  waiting for the graph before publishing states (sip/plant_bridge)"


def test_last_fault_from_the_mode_and_its_reason_from_diagnostics():
    s = WatchState(started=0.0)
    s.on_mode("balance", 1.0)
    s.on_mode("fault", 5.0)
    assert row(s, "last fault", now=6.0) == "last fault  1.0 s ago  /sip/mode: fault (was balance)"
    reason = "fault: pendulum fell: |alpha| = 0.4 rad > 0.35"
    s.on_diagnostic("sip/supervisor", ERROR, reason, {"mode": "fault"}, 5.1)
    assert row(s, "last fault", now=6.0) == f"last fault  1.0 s ago  sip/supervisor: {reason}"
    assert row(s, "supervisor") == f"supervisor  ERROR {reason}"
    s.on_diagnostic("sip/supervisor", ERROR, reason, {"mode": "fault"}, 8.0)  # repeated each second: same fault
    assert s.fault.at == 5.0
    s.on_mode("idle", 9.0)  # a reset: the last fault stays on the screen
    assert "sip/supervisor: fault: pendulum fell" in row(s, "last fault", now=10.0)
    s.on_diagnostic("sip/plant_sim", ERROR, "watchdog: no command, holding 0 V", {}, 11.0)
    assert row(s, "last fault", now=11.5) == "last fault  500 ms ago  sip/plant_sim: watchdog: no command, holding 0 V"
    # an OK or WARN status is no fault
    s.on_diagnostic("sip/plant_sim", WARN, "at end stop", {}, 12.0)
    assert s.fault.source == "sip/plant_sim" and s.fault.at == 11.0


def test_a_lost_mode_message_is_corrected_by_the_supervisors_status():
    s = WatchState(started=0.0)
    s.on_mode("homing", 1.0)
    # the supervisor's status says fault within 1.5 s of the last /sip/mode message: the topic wins
    s.on_diagnostic("sip/supervisor", OK, "balance: start", {"mode": "balance"}, 2.0)
    assert s.mode == "homing"
    s.on_diagnostic("sip/supervisor", ERROR, "fault: stale state", {"mode": "fault"}, 3.0)
    assert s.mode == "fault" and s.fault.source == "sip/supervisor" and s.fault.text == "fault: stale state"


def test_the_status_row_shows_the_last_key():
    s = WatchState(started=0.0)
    s.on_sent("stop", 1.0)
    assert row(s, "status") == "status      stop: requested ..." and "stop" in s.pending
    s.on_result("stop", True, "stopped", 1.1)
    assert row(s, "status") == "status      stop: stopped" and not s.pending
    s.on_result("home", False, "in fault: home starts from idle (reset first)", 2.0)
    assert row(s, "status") == "status      home refused: in fault: home starts from idle (reset first)"
    s.on_error("start", "service /sip/supervisor/start not available", 3.0)
    assert row(s, "status") == "status      start failed: service /sip/supervisor/start not available"


def test_watch_is_a_command():
    from sip_control.cli import COMMANDS, build_parser

    assert COMMANDS["watch"] == "sip_control.commands.watch"
    args = build_parser("watch").parse_args(["watch", "--timeout", "2"])
    assert args.timeout == 2.0


# -- against the graph ----------------------------------------------------------------------------------


def _env(ros_env: dict) -> dict:
    return {**ros_env, "PYTHONPATH": os.pathsep.join(p for p in (str(REPO), ros_env.get("PYTHONPATH")) if p)}


@pytest.mark.ros
def test_no_graph_is_one_line_and_status_1(ros_env):
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "sip_control.cli", "watch", "--timeout", "1"], cwd=REPO,
                       capture_output=True, text=True, timeout=60, env=_env(ros_env), stdin=subprocess.DEVNULL)
    assert r.returncode == 1, (r.stdout, r.stderr)
    assert r.stderr.count("\n") == 1 and r.stderr.startswith("sip watch: error: no running graph: nothing publishes "
                                                             "/sip/mode (waited 1 s)"), r.stderr
    assert r.stdout == "" and time.monotonic() - t0 < 30


class Tmux:
    """A tmux server of the test's own (``-L``), one detached session."""

    def __init__(self, name: str) -> None:
        self.base = ["tmux", "-L", name]

    def __call__(self, *args: str) -> str:
        return subprocess.run([*self.base, *args], capture_output=True, text=True, timeout=30, check=True).stdout

    def screen(self) -> str:
        return self("capture-pane", "-p", "-t", "watch")

    def wait(self, pattern: str, timeout: float, what: str) -> re.Match:
        end = time.monotonic() + timeout
        while True:
            screen = self.screen()
            m = re.search(pattern, screen, re.M)
            if m:
                return m
            if time.monotonic() > end:
                raise AssertionError(f"the screen did not show {what} within {timeout:g} s:\n{screen}")
            time.sleep(0.3)

    def kill(self) -> None:
        subprocess.run([*self.base, "kill-server"], capture_output=True, timeout=30)


def _mode(env: dict) -> str:
    """The supervisor's mode, read independently of the screen (``sip topic echo /sip/mode --once``)."""
    r = subprocess.run([sys.executable, "-m", "sip_control.cli", "topic", "echo", "/sip/mode", "--once",
                        "--timeout", "30"], cwd=REPO, capture_output=True, text=True, timeout=90, env=env)
    m = re.search(r"^data: (\w+)$", r.stdout, re.M)
    assert m, (r.stdout, r.stderr)
    return m.group(1)


BALANCE = r"^mode\s+balance\b(?s:.*)^state .* alpha\s+([+-]\d+\.\d+) deg"


def _until_balance(tmux: Tmux, timeout: float) -> tuple[float, int]:
    """Wait for the screen to show balance with the pendulum up: ``(alpha in deg, restarts)``.

    The graph runs in real time: on a loaded machine it can fault before it balances (a controller late
    by more than its timeout, a stale state). Then the screen's own keys restart it: ``r`` (reset), ``h``
    (home: start is refused beyond the soft limit), ``g`` (start, swinging up from where the pendulum hangs).
    """
    end = time.monotonic() + timeout
    restarts = 0
    while True:
        screen = tmux.screen()
        m = re.search(BALANCE, screen, re.M)
        if m and abs(float(m.group(1))) < 20.0:
            return float(m.group(1)), restarts
        if re.search(r"^mode\s+fault\b", screen, re.M) and restarts < 5:
            tmux("send-keys", "-t", "watch", "r")
            tmux.wait(r"^status\s+reset: reset from", 30, "the answer to reset")
            tmux("send-keys", "-t", "watch", "h")  # back to the centre: start is refused beyond the soft limit
            tmux.wait(r"^status\s+home", 30, "the answer to home")
            deadline = time.monotonic() + 30
            while re.search(r"^mode\s+homing\b", tmux.screen(), re.M) and time.monotonic() < deadline:
                time.sleep(0.3)
            tmux("send-keys", "-t", "watch", "g")
            restarts += 1
            time.sleep(2.0)
        if time.monotonic() > end:
            raise AssertionError(f"the screen did not show balance within {timeout:g} s "
                                 f"({restarts} restarts):\n{screen}")
        time.sleep(0.3)


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.realtime
@pytest.mark.skipif(shutil.which("tmux") is None, reason="tmux is not installed")
def test_watch_under_tmux(ros_env, tmp_path):
    pytest.importorskip("urwid")
    env = _env(ros_env)
    tmux = Tmux(f"sip_watch_{os.getpid()}")
    proc = launch(ros_env, tmp_path, "--duration", "0", "--no-record")
    try:
        passed = ["ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "FASTDDS_BUILTIN_TRANSPORTS", "PYTHONPATH",
                  "SIP_CACHE_DIR", "PATH", "HOME"]
        e_args = [a for k in passed if k in env for a in ("-e", f"{k}={env[k]}")]
        cmd = (f"cd {REPO} && {sys.executable} -m sip_control.cli watch --timeout 120; "
               "echo WATCH_EXIT=$?; sleep 300")
        tmux("new-session", "-d", "-s", "watch", "-x", "120", "-y", "40", "-e", "TERM=xterm-256color",
             "-e", "LANG=C.UTF-8", *e_args, cmd)
        # the graph starts (autostart, in the catch region): balance, the pendulum up
        _until_balance(tmux, 240)
        # the loop figures come with the plant's diagnostics (1 Hz): the first ones may not have a latency yet
        tmux.wait(r"^loop\s+500 Hz\s+\d+ steps\s+latency median [\d.]+ p99 [\d.]+ max [\d.]+ ms\s+"
                  r"stale steps \d+", 10, "the loop's figures")
        tmux.wait(r"^voltage\s+stabilizer\s+[+-][\d.]+ V\s+swing-up\s+[+-][\d.]+ V\s+command\s+[+-][\d.]+ V"
                  r"\s+applied\s+[+-][\d.]+ V", 10, "the voltages")

        tmux("send-keys", "-t", "watch", "s")
        tmux.wait(r"^status\s+stop: (stopped|already idle)", 30, "the answer to stop")
        tmux.wait(r"^mode\s+idle\b", 30, "idle")
        assert _mode(env) == "idle"  # the supervisor really went idle

        tmux("send-keys", "-t", "watch", "g")
        tmux.wait(r"^status\s+start: started in (swing_up|balance)", 30, "the answer to start")
        tmux.wait(r"^mode\s+(swing_up|balance)\b", 30, "running")
        assert _mode(env) != "idle"  # running (swing_up or balance; a fault can only follow a start)

        tmux("send-keys", "-t", "watch", "q")
        tmux.wait(r"^WATCH_EXIT=0$", 30, "a clean exit")
        assert proc.poll() is None, "the graph stopped"
    finally:
        tmux.kill()
        proc.terminate()
        finish_any(proc, 60)
