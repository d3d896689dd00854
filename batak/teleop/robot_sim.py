"""A deterministic simulated 4-DoF robot arm: per-actuator dynamics under the PD controller.

Each actuator i is a rigid inertia J_i (reflected rotor + its share of the link) driven by the PD
torque limited by the torque-speed line (``control``), with viscous damping b_i and Coulomb
friction tau_c,i that can stick:  J_i phi_dd = tau_i - b_i phi_d - tau_c,i sgn(phi_d).
Gravity and the coupling of link inertias are left out: the arm moves in front of the shoulder
near its own balance and the study only needs the actuators' response times. Integration is
semi-implicit Euler at ``rate_hz * substeps`` (>= 1 kHz); Coulomb friction is applied as an
impulse that can stop but never reverse the velocity, so the model is stable and deterministic.

The robot's own watchdog: if no command arrives within ``watchdog_s`` it holds the position where
it tripped (phi_dot_cmd = 0) until a fresh command comes.

One implementation of the physics, ``actuator_substeps`` (with ``control.pd_torque``): the
interpreter runs it in ``send``/``read`` (a few substeps per tick), compiled loops inline it
(``integrate`` here, the simulation's ``batak.sim.kernels``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba.extending import register_jitable

from batak.jit import jit
from batak.teleop.control import PDController, pd_torque
from batak.teleop.terms import floats
from batak.teleop.transmission import Transmission


class RobotTerms(NamedTuple):
    """The simulated robot's physics as the compiled integrator reads it (per actuator,
    in actuator order; ``robot_terms`` builds it)."""

    kp: tuple[float, float, float, float]
    kd: tuple[float, float, float, float]
    torque_limit: tuple[float, float, float, float]
    stall_torque: tuple[float, float, float, float]
    no_load_speed: tuple[float, float, float, float]
    inertia: tuple[float, float, float, float]
    damping: tuple[float, float, float, float]
    friction_dv: tuple[float, float, float, float]
    """h tau_c / J: the velocity Coulomb friction takes off in one substep."""
    h: float
    """Substep, s."""
    substeps: int
    """Substeps per control period."""


def robot_terms(controller: PDController, h: float, substeps: int) -> RobotTerms:
    acts = controller.actuators
    return RobotTerms(floats(controller.gains.kp), floats(controller.gains.kd),
                      floats(a.torque_limit for a in acts), floats(a.stall_torque for a in acts),
                      floats(a.no_load_speed for a in acts), floats(a.inertia for a in acts),
                      floats(a.damping for a in acts),
                      floats(h * a.coulomb / a.inertia for a in acts), float(h), int(substeps))


@register_jitable
def actuator_substeps(q, i, phi, v, c, cd, n):
    """n integration substeps of actuator i under the held command (c, cd): (phi, v) after.

    J phi_dd = tau - b phi_d, semi-implicit Euler, then Coulomb friction as an impulse that
    can stop the actuator but never reverse it."""
    kp, kd, lim, st, w0 = q.kp[i], q.kd[i], q.torque_limit[i], q.stall_torque[i], \
        q.no_load_speed[i]
    J, b, df, h = q.inertia[i], q.damping[i], q.friction_dv[i], q.h
    for _ in range(n):
        tau = pd_torque(kp, kd, lim, st, w0, c, cd, phi, v)
        vf = v + h * (tau - b * v) / J
        if vf > df:
            v = vf - df
        elif vf < -df:
            v = vf + df
        else:
            v = 0.0
        phi += h * v
    return phi, v


def advance(q, phi, v, phi_cmd, phi_dot_cmd, t, t_end, last_cmd_t, watchdog_s, holding):
    """Substeps from robot time t while t + h / 2 <= t_end, the watchdog checked before
    each (no command for more than ``watchdog_s``: hold where it tripped). The state
    lists are updated in place; returns (t, holding, watchdog trips)."""
    h = q.h
    trips = 0
    while t + 0.5 * h <= t_end:
        if not holding and t - last_cmd_t > watchdog_s:
            holding = True
            trips += 1
            phi_cmd[:] = phi
            phi_dot_cmd[:] = [0.0] * 4
        for i in range(4):
            phi[i], v[i] = actuator_substeps(q, i, phi[i], v[i], phi_cmd[i], phi_dot_cmd[i], 1)
        t += h
    return t, holding, trips


@jit
def integrate(q, phi0, v0, pc, pdc):  # pragma: no cover (compiled)
    """N control periods of commands (N, 4) held per period, from (phi0, v0): the states
    at the start of each period and after the last, (N + 1, 4) twice."""
    n = pc.shape[0]
    phis = np.empty((n + 1, 4))
    vs = np.empty((n + 1, 4))
    for i in range(4):
        phi, v = phi0[i], v0[i]
        for m in range(n):
            phis[m, i] = phi
            vs[m, i] = v
            phi, v = actuator_substeps(q, i, phi, v, pc[m, i], pdc[m, i], q.substeps)
        phis[n, i] = phi
        vs[n, i] = v
    return phis, vs


class SimulatedRobot:
    """A robot link (``send``/``read``) whose physics follow the injected time."""

    def __init__(
        self,
        controller: PDController,
        transmission: Transmission,
        rate_hz: float = 1000.0,
        substeps: int = 2,
        watchdog_s: float = 0.010,
        theta0=(0.0, 0.0, 0.0, 0.0),
    ) -> None:
        self.transmission = transmission
        self.h = 1.0 / (rate_hz * substeps)
        self.substeps = substeps
        self.controller = controller
        self.watchdog_s = watchdog_s
        self.reset(theta0)

    @property
    def controller(self) -> PDController:
        return self._controller

    @controller.setter
    def controller(self, controller: PDController) -> None:
        """A new controller (an emulated actuator takes the gains of each command) takes
        effect from the next substep: the physics' terms are rebuilt with it."""
        self._controller = controller
        self.terms = robot_terms(controller, self.h, self.substeps)

    def reset(self, theta0=(0.0, 0.0, 0.0, 0.0), t: float | None = None) -> None:
        """At rest at theta0. With t None the robot's time starts at the first send/read."""
        self.phi = list(self.transmission.phi_from_theta(theta0))
        self.phi_dot = [0.0] * 4
        self.phi_cmd = list(self.phi)
        self.phi_dot_cmd = [0.0] * 4
        self.t = t
        self.last_cmd_t = t
        self.holding = False
        self.watchdog_trips = 0

    # ---------------------------------------------------------------- robot link interface
    def send(self, t: float, theta_cmd, theta_dot_cmd) -> None:
        """Take a command: the microcontroller's IK_phi_theta (eqs. 7-8)."""
        self._advance(t)
        tr = self.transmission
        self.phi_cmd = list(tr.phi_from_theta(theta_cmd))
        self.phi_dot_cmd = list(tr.phi_dot_from_theta_dot(theta_dot_cmd))
        self.last_cmd_t = t
        self.holding = False

    def read(self, t: float):
        """Actuator state (phi, phi_dot) at time t, simulating up to it."""
        self._advance(t)
        return tuple(self.phi), tuple(self.phi_dot)

    # ---------------------------------------------------------------- physics
    def _advance(self, t: float) -> None:
        if self.t is None:
            self.t = self.last_cmd_t = t
        self.t, self.holding, trips = advance(
            self.terms, self.phi, self.phi_dot, self.phi_cmd, self.phi_dot_cmd, self.t, t,
            self.last_cmd_t, self.watchdog_s, self.holding)
        self.watchdog_trips += trips

    def simulate(self, phi_cmd, phi_dot_cmd):
        """Run N control periods from the present state with commands (N, 4) held per period
        (``integrate``); returns the actuator positions and velocities at the end of each
        period, (N, 4) each, and leaves the robot in the final state. Same physics as
        ``send``/``read``, without the watchdog."""
        pc = np.ascontiguousarray(np.reshape(np.asarray(phi_cmd, dtype=float), (-1, 4)))
        pdc = np.ascontiguousarray(np.reshape(np.asarray(phi_dot_cmd, dtype=float), (-1, 4)))
        phis, vs = integrate(self.terms, np.array(self.phi, float), np.array(self.phi_dot, float),
                             pc, pdc)
        self.phi, self.phi_dot = phis[-1].tolist(), vs[-1].tolist()
        return phis[1:], vs[1:]
