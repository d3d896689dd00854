"""The simulated robot's physics (``robot_sim.actuator_substeps`` with ``control.pd_torque``):
it settles on its command within the friction deadband, friction holds it still, the
torque-speed line caps its speed, and its watchdog holds it when commands stop."""

import numpy as np
import pytest

from batak.teleop.chain import build_robot
from batak.teleop.control import pd_torque
from batak.teleop.rig import load_rig
from batak.teleop.robot_sim import actuator_substeps, integrate


@pytest.fixture(scope="module")
def rig():
    return load_rig()


def test_the_pd_torque_stays_on_the_torque_speed_line():
    kw = dict(kp=100.0, kd=1.0, torque_limit=18.0, stall_torque=41.6, no_load_speed=80.0)
    args = kw.values()
    assert pd_torque(*args, 0.1, 0.0, 0.0, 0.0) == pytest.approx(10.0)  # inside the limits
    assert pd_torque(*args, 10.0, 0.0, 0.0, 0.0) == 18.0  # current limit
    assert pd_torque(*args, -10.0, 0.0, 0.0, 0.0) == -18.0
    # at 3/4 of the no-load speed the voltage line leaves 41.6 / 4 = 10.4 N m forward
    assert pd_torque(*args, 10.0, 0.0, 0.0, 60.0) == pytest.approx(10.4)
    # and none at all at (or above) the no-load speed
    assert pd_torque(*args, 10.0, 0.0, 0.0, 80.0) == 0.0


def test_a_step_settles_on_the_command_within_the_friction_deadband(rig):
    robot = build_robot(rig, (0.0, 0.3, 0.8, 1.0))
    q = robot.terms
    goal = rig.transmission.phi_from_theta((0.2, 0.4, 1.0, 0.8))
    n = 2000
    phis, vs = integrate(q, np.array(robot.phi), np.zeros(4), np.tile(goal, (n, 1)),
                         np.zeros((n, 4)))
    deadband = np.array(q.friction_dv) * np.array(q.inertia) / (q.h * np.array(q.kp))
    assert np.all(np.abs(phis[-1] - goal) <= deadband + 1e-12)
    assert np.all(vs[-1] == 0.0)  # Coulomb friction holds it still, exactly
    # the speed never passes the no-load speed of the torque-speed line
    assert np.all(np.abs(vs) <= np.array(q.no_load_speed))


def test_friction_holds_an_actuator_against_a_command_inside_the_deadband(rig):
    q = build_robot(rig).terms
    for i in range(4):
        small = 0.5 * q.friction_dv[i] * q.inertia[i] / (q.h * q.kp[i])
        phi, v = actuator_substeps(q, i, 0.0, 0.0, small, 0.0, 100)
        assert (phi, v) == (0.0, 0.0)
        phi, v = actuator_substeps(q, i, 0.0, 0.0, 4 * small, 0.0, 100)
        assert phi > 0.0  # beyond it, it moves toward the command


def test_friction_stops_but_never_reverses(rig):
    q = build_robot(rig).terms
    for i in range(4):
        v0 = 0.5 * q.friction_dv[i]  # slower than one substep of friction takes off
        phi, v = actuator_substeps(q, i, 0.0, v0, 0.0, v0, 1)  # no PD torque at phi=0, v=cd
        assert v == 0.0 and phi == 0.0


def test_the_watchdog_holds_where_the_commands_stopped(rig):
    robot = build_robot(rig, (0.0, 0.3, 0.8, 1.0))
    far = (0.4, 0.5, 1.2, 0.6)
    for k in range(5):
        robot.send(k * 1e-3, far, (0.0, 0.0, 0.0, 0.0))
    assert robot.watchdog_trips == 0
    robot.read(0.004 + robot.watchdog_s + 0.0015)  # commands stopped: it trips once
    assert robot.holding and robot.watchdog_trips == 1
    held = robot.phi_cmd
    assert held != list(rig.transmission.phi_from_theta(far))
    robot.read(1.0)
    assert np.allclose(robot.phi, held, atol=0.01) and robot.watchdog_trips == 1
    robot.send(1.001, far, (0.0, 0.0, 0.0, 0.0))  # a fresh command ends the hold
    assert not robot.holding
    for k in range(2, 2000):
        robot.send(1.0 + k * 1e-3, far, (0.0, 0.0, 0.0, 0.0))
    assert np.allclose(rig.transmission.theta_from_phi(robot.phi), far, atol=0.01)
    assert robot.watchdog_trips == 1
