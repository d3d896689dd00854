"""Host and emulated Cheetah-type actuators in separate processes, joined by python-can's
udp_multicast interface on loopback (socketcan's vcan is not available on every machine; this
one has none): kill -9 of the host leaves the actuators out of motor mode at their command
timeout; a rig file's bus served by the emulator's own process drives through open_robot."""

import json
import os
import signal
import socket
import subprocess
import sys
import time

import pytest

from batak.clock import WallClock
from batak.teleop.actuators import open_robot
from batak.teleop.actuators.cheetah import CheetahConfig, CheetahMotor, Ranges
from batak.teleop.actuators.cheetah_emulator import CheetahEmulator
from batak.teleop.control import mini_cheetah
from batak.teleop.rig import load_rig
from tests.teleop.actuators.test_cheetah_config import rig_file

pytest.importorskip("msgpack", reason="python-can's udp_multicast needs msgpack")

GROUP = "239.74.163.2"

HOST = """
import json, math, sys, time
from batak.teleop.actuators.cheetah import CheetahBus, CheetahConfig, CheetahMotor
GROUP, port = json.loads(sys.argv[1])
cfg = CheetahConfig("udp_multicast", GROUP, (CheetahMotor(2, 1, kp=134.0, kd=3.1),
                    CheetahMotor(3, 2, kp=31.0, kd=0.72)), 0.05, reply_timeout_s=0.05,
                    options=(("port", port),))
bus = CheetahBus(cfg)
bus.start()
here = bus.measure()[0]
bus.command(here, (0.0, 0.0))
bus.enable()
print("driving", flush=True)
t0 = time.perf_counter()
while True:
    t = time.perf_counter() - t0
    bus.command((here[0] + 0.5 * math.sin(3 * t), here[1] - 0.5 * math.sin(3 * t)),
                (1.5 * math.cos(3 * t), -1.5 * math.cos(3 * t)))
    bus.measure()
    time.sleep(0.001)
"""


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("", 0))
        return s.getsockname()[1]


def wait_for(cond, seconds: float, what: str) -> None:
    deadline = time.monotonic() + seconds
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.01)


def test_kill_9_of_the_host_stops_the_actuators_within_their_command_timeout():
    port = free_udp_port()
    cfg = CheetahConfig("udp_multicast", GROUP, (CheetahMotor(2, 1, Ranges()),
                                                 CheetahMotor(3, 2, Ranges())),
                        0.2, options=(("port", port),))   # no timeout from a loaded host
    emu = CheetahEmulator(cfg, (mini_cheetah(),) * 4, WallClock(), phi0=(0, 0, 0.3, 0.6))
    try:
        emu.start()
    except Exception as exc:  # pragma: no cover - a machine without multicast on loopback
        pytest.skip(f"udp_multicast not available here: {exc}")
    host = subprocess.Popen([sys.executable, "-c", HOST, json.dumps([GROUP, port])],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert host.stdout.readline().strip() == "driving", host.stderr.read()
        wait_for(lambda: min(a.frames for a in emu.acts) > 300, 30, "300 commands")
        assert emu.driving(2) and emu.driving(3) and not emu.timeouts
        os.kill(host.pid, signal.SIGKILL)
        host.wait()
        wait_for(lambda: len(emu.timeouts) == 2, 10, "both command timeouts")
        for joint, t_out in emu.timeouts:
            a = next(a for a in emu.acts if a.slot == joint)
            assert t_out == pytest.approx(a.last_cmd_t + cfg.command_timeout_s, abs=1e-9)
            assert not emu.driving(joint)
        # no torque from the timeout on: friction brings the moving arm to rest
        wait_for(lambda: emu.velocity(2) == 0.0 and emu.velocity(3) == 0.0, 10, "rest")
    finally:
        if host.poll() is None:
            host.kill()
            host.wait()
        host.stdout.close()
        host.stderr.close()
        emu.stop()


def state_line(emu):
    """The next ``state`` answer (``timeout`` lines before it: a loaded machine's host gaps)."""
    while not (words := emu.stdout.readline().split()) or words[0] != "state":
        assert words and words[0] == "timeout", words
    return words


@pytest.mark.slow   # 10-40 s of wall clock on a loaded two-core machine
def test_a_rig_file_s_bus_served_by_the_emulator_process_drives_through_open_robot(tmp_path):
    port = free_udp_port()
    path = rig_file(tmp_path, f"udp_port = {port}\nreply_timeout_ms = 20")
    path.write_text(path.read_text().replace('interface = "virtual"\nchannel = "rig-test"',
                                             f'interface = "udp_multicast"\nchannel = "{GROUP}"'))
    rig = load_rig(path)
    emu = subprocess.Popen([sys.executable, "-m", "batak.teleop.actuators.cheetah_emulator",
                            "--rig", str(path)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True, bufsize=1)
    robot = open_robot(rig)
    try:
        assert emu.stdout.readline().strip() == f"can udp_multicast:{GROUP}", emu.stderr.read()
        robot.start()
        assert rig.transmission.theta_from_phi(robot.read(0.0)[0]) == pytest.approx(
            (0.0,) * 4, abs=3e-3)   # the elbow's p_max of 95.5 rad: 2.9 mrad a step
        robot.release()
        theta1 = (0.1, 0.2, 0.3, 0.4)
        # 2 s at 200 Hz on the wall clock: four actuators' frames through msgpack and UDP in
        # both directions (and each side hearing its own) is a lot of Python for 1 kHz on a
        # loaded machine, and not what this test is about
        for k in range(1, 401):
            s = min(1.0, k / 250)
            robot.send(0.0, tuple(s * x for x in theta1), (0.0,) * 4)
            time.sleep(0.005)
        assert robot.enabled
        assert rig.transmission.theta_from_phi(robot.read(0.0)[0]) == pytest.approx(
            theta1, abs=0.02)
        emu.stdin.write("state 3\n")
        state = state_line(emu)
        assert state[:2] == ["state", "3"] and state[-2:] == ["motor_mode=1", "driving=1"]
        robot.close()
        emu.stdin.write("state 3\n")
        assert state_line(emu)[-2:] == ["motor_mode=0", "driving=0"]
        emu.stdin.write("quit\n")
        assert emu.wait(20) == 0
    finally:
        robot.close()
        if emu.poll() is None:
            emu.kill()
            emu.wait()
        for f in (emu.stdin, emu.stdout, emu.stderr):
            f.close()
