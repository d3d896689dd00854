import math

import numpy as np
import serial

from batak.clock import VirtualClock
from batak.samplerow import Decimation
from batak.teleop.chain import build_loop, build_robot, simulate_chain
from batak.teleop.loop import samples_to_array
from batak.teleop.mappings import make_mapping
from batak.teleop.safety import SafetyFlag
from batak.teleop.sources import (
    BytePipe,
    ReplaySource,
    RobotEndpoint,
    SerialLinkageSource,
    SerialRobotLink,
    SimulatedPilot,
    encode_linkage_frame,
)


def pilot(rig, **kw):
    c = rig.human_targets.centres()
    return SimulatedPilot(rig.human, [c["TM"], c["BL"], c["TR"]], [0.5, 0.5], hold_s=0.5, **kw)


def test_loop_on_virtual_clock_publishes_at_200_hz(rig):
    clock = VirtualClock()
    samples = []
    loop = build_loop(rig, "task", pilot(rig), clock, sink=samples.append)
    loop.run(1000)
    assert math.isclose(clock.now(), 1.0)
    assert len(samples) == 200
    t = np.array([s.t for s in samples])
    assert np.allclose(np.diff(t), 0.005)
    s = samples[-1]
    assert (len(s.theta_h) == 4 and len(s.human_ee) == 3 and len(s.robot_ee) == 3
            and s.mapping == "task")
    arr = samples_to_array(samples)
    assert arr["theta_cmd"].shape == (200, 4)


def test_robot_follows_pilot_to_the_board(rig):
    clock = VirtualClock()
    p = pilot(rig, linkage=rig.linkage)
    th0 = make_mapping("task3d", rig.human, rig.robot).command(p.theta_h[0])
    loop = build_loop(rig, "task3d", p, clock, theta0=th0)
    loop.run(1500)
    target = np.array(rig.robot_targets.centres()["TR"])
    # near the board; the wall margin allows no more than 3 cm beyond the plane
    assert np.linalg.norm(np.array(loop.last.robot_ee) - target) < 0.02
    assert loop.last.robot_ee[0] <= rig.safety.target_plane_x + rig.safety.wall_margin


def test_bumpless_switch_bounds_the_command_step(rig):
    clock = VirtualClock()
    samples = []
    p = ReplaySource(np.arange(3000) * 1e-3, np.tile([0.1, 0.6, 0.5, 1.3], (3000, 1)))
    loop = build_loop(rig, "joint", p, clock, sink=samples.append, theta0=(0.1, 0.6, 0.5, 1.3))
    loop.logging = Decimation(1)
    loop.run(300)
    new = make_mapping("task3d", rig.human, rig.robot)
    gap = np.max(np.abs(np.array(new.command((0.1, 0.6, 0.5, 1.3))) - (0.1, 0.6, 0.5, 1.3)))
    assert gap > 0.05  # the mappings really differ here
    loop.set_mapping(new)
    loop.run(1500)
    cmd = np.array([s.theta_cmd for s in samples])
    steps = np.max(np.abs(np.diff(cmd, axis=0)), axis=1)
    assert steps.max() <= rig.loop.blend_rate_rad_s * loop.T + 1e-12
    assert np.allclose(cmd[-1], new.command((0.1, 0.6, 0.5, 1.3)), atol=1e-9)
    assert not loop.blending
    assert not any(s.flags & SafetyFlag.WORKSPACE_WALL for s in samples)


def test_loop_watchdog_holds_when_source_stops(rig):
    clock = VirtualClock()
    samples = []
    p = ReplaySource(np.arange(100) * 1e-3, np.tile([0.1, 0.6, 0.5, 1.3], (100, 1)))
    loop = build_loop(rig, "joint", p, clock, sink=samples.append, theta0=(0.1, 0.6, 0.5, 1.3))
    loop.run(300)
    assert samples[-1].flags & SafetyFlag.WATCHDOG
    assert samples[-1].theta_dot_cmd == (0.0, 0.0, 0.0, 0.0)
    assert any(e.kind == "watchdog" for e in loop.drain_events())


def test_estop_through_loop(rig):
    clock = VirtualClock()
    samples = []
    loop = build_loop(rig, "joint", pilot(rig), clock, sink=samples.append)
    loop.run(100)
    loop.estop("test")
    held = loop.safety.prev[:]
    loop.run(100)
    assert samples[-1].flags & SafetyFlag.ESTOP and list(samples[-1].theta_cmd) == held


def test_serial_linkage_source_over_loopback(rig):
    port = serial.serial_for_url("loop://", timeout=0)
    src = SerialLinkageSource(port, rig.linkage)
    th = np.array([0.2, 0.5, 0.9, 1.1])
    counts = rig.linkage.counts_from_q(rig.linkage.inverse(th))
    port.write(b"\x13\x37garbage\x00" + encode_linkage_frame(7, 123456, counts))
    got = src.read(0.0)
    assert np.allclose(got, th, atol=2e-3)
    assert src.reader.rejects == 1 and src.board_t_us == 123456
    assert src.read(0.001) is None


def test_serial_robot_link_with_endpoint(rig):
    host, dev = BytePipe.pair()
    link = SerialRobotLink(host)
    robot = build_robot(rig, (0.0, 0.3, 0.8, 1.0))
    ep = RobotEndpoint(dev, robot)
    for k in range(1, 400):
        t = k * 1e-3
        link.send(t, (0.1, 0.3, 0.8, 1.0), (0, 0, 0, 0))
        ep.service(t)
        phi, _ = link.read(t)
    theta = rig.transmission.theta_from_phi(phi)
    assert abs(theta[0] - 0.1) < 0.01  # within the Coulomb-friction deadband tau_c / kp


def test_simulate_chain_batch(rig):
    p = pilot(rig)
    th = np.array(p.theta_h)
    for name in ("joint", "task", "task3d"):
        r = simulate_chain(th, name, rig=rig)
        assert r.robot_ee.shape == (len(th), 3) and np.all(np.isfinite(r.robot_ee))
        k = simulate_chain(th, name, rig=rig, dynamics=False)
        # dynamics settle on the command
        assert np.linalg.norm(r.robot_ee[-1] - k.robot_ee[-1]) < 0.01


def test_robot_sim_batch_equals_step_path(rig):
    a = build_robot(rig, (0.0, 0.3, 0.8, 1.0))
    b = build_robot(rig, (0.0, 0.3, 0.8, 1.0))
    phi_cmd = np.tile(rig.transmission.phi_from_theta((0.2, 0.4, 1.0, 0.8)), (200, 1))
    pa, _ = a.simulate(phi_cmd, np.zeros((200, 4)))
    for k in range(200):
        b.send(k * 1e-3, (0.2, 0.4, 1.0, 0.8), (0, 0, 0, 0))
        b.read((k + 1) * 1e-3)
    assert np.allclose(pa[-1], b.phi, atol=1e-12)


def test_warming_the_loop_moves_no_state(rig):
    """``warm`` (before the real-time lock) runs the tick's compiled code and changes nothing
    the next tick reads."""
    clock = VirtualClock()
    loop = build_loop(rig, "task3d", pilot(rig), clock)
    loop.run(20)
    before = (list(loop.safety.prev), list(loop.safety.v_prev), list(loop.velocity.z),
              loop.theta_h, loop.mapping, loop.ticks, dict(loop.safety.counts))
    loop.warm()
    assert before == (list(loop.safety.prev), list(loop.safety.v_prev), list(loop.velocity.z),
                      loop.theta_h, loop.mapping, loop.ticks, dict(loop.safety.counts))
