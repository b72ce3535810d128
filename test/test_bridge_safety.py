"""plant_bridge against the emulator: absurd commands never crash it, and it leaves the motor at 0 V."""

from __future__ import annotations

import math
import signal
import subprocess
import time

import pytest
from test_bridge import Probe, _bridge, _values

from sip_plant.hardware import protocol as pr
from sip_plant.hardware.emulator import make_emulator


def _stop(proc: subprocess.Popen, sig: int) -> tuple[int, str]:
    proc.send_signal(sig)
    try:
        _, err = proc.communicate(timeout=15)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
        raise AssertionError(f"plant_bridge did not stop on {sig}: {err}") from None
    return proc.returncode, err


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGHUP])
def test_absurd_commands_and_the_stop_leave_the_motor_at_0_v(ros_env, tmp_path, sig):
    link = str(tmp_path / "board")
    emu = make_emulator(link=link).start()
    bridge = _bridge(ros_env, link)
    probe = Probe()
    try:
        assert probe.wait_for(lambda: len(probe.states) > 50, 30), "no JointState from plant_bridge"
        dev = emu.device
        # driving at 2 V reaches the device (within 5 s: the link may be reconnecting on a loaded machine)
        assert probe.wait_for(lambda: emu.snapshot()["voltage"] == pytest.approx(2.0), 5, voltage=2.0)
        for v in (1e39, -1e39, math.inf, math.nan, 1e6):
            with emu.lock:
                n = dev.stats.commands
            probe.send(v)
            # sent as 0 V, the amplifier off (a loaded machine may delay it, or a 2 V sent before)
            assert probe.wait_for(lambda n=n: dev.stats.commands > n and emu.snapshot()["voltage"] == 0.0, 5)
            assert bridge.poll() is None, f"plant_bridge exited on a command of {v:g} V"
        t0 = time.monotonic()
        assert probe.wait_for(lambda: probe.last_diag(t0) is not None, 4)
        assert int(_values(probe.last_diag(t0))["bad_commands"]) == 5
        assert dev.stats.rejected == 0  # none reached the device as it was
        # driving at 2 V, then the bridge is stopped: its last command is 0 V, before any watchdog
        # driving at 2 V reaches the device (within 5 s: the link may be reconnecting on a loaded machine)
        assert probe.wait_for(lambda: emu.snapshot()["voltage"] == pytest.approx(2.0), 5, voltage=2.0)
        t_stop = time.monotonic()  # the probe sends nothing from here on
        code, err = _stop(bridge, sig)
        assert code == 0 and "Traceback" not in err, err
        with emu.lock:
            last, t_last = dev.last_command, dev._last_cmd
        assert last == pr.Command(0.0, False) and t_last > t_stop  # the bridge's own, at its stop
    finally:
        probe.close()
        if bridge.poll() is None:
            bridge.kill()
        emu.stop()
