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
"""

from __future__ import annotations

import numpy as np

from batak.teleop.control import PDController
from batak.teleop.transmission import Transmission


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
        self.controller = controller
        self.transmission = transmission
        self.h = 1.0 / (rate_hz * substeps)
        self.substeps = substeps
        acts = controller.actuators
        self._J = [a.inertia for a in acts]
        self._b = [a.damping for a in acts]
        self._tc = [a.coulomb for a in acts]
        self.watchdog_s = watchdog_s
        self.reset(theta0)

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

    def theta(self):
        return self.transmission.theta_from_phi(self.phi)

    # ---------------------------------------------------------------- physics
    def _advance(self, t: float) -> None:
        if self.t is None:
            self.t = self.last_cmd_t = t
        h = self.h
        while self.t + 0.5 * h <= t:
            if not self.holding and self.t - self.last_cmd_t > self.watchdog_s:
                self.holding = True
                self.watchdog_trips += 1
                self.phi_cmd = list(self.phi)
                self.phi_dot_cmd = [0.0] * 4
            self._substep(h)
            self.t += h

    def _substep(self, h: float) -> None:
        tau = self.controller.torque(self.phi_cmd, self.phi_dot_cmd, self.phi, self.phi_dot)
        phi, v = self.phi, self.phi_dot
        for i in range(4):
            J = self._J[i]
            vf = v[i] + h * (tau[i] - self._b[i] * v[i]) / J
            df = h * self._tc[i] / J
            vf = vf - df if vf > df else (vf + df if vf < -df else 0.0)
            v[i] = vf
            phi[i] += h * vf

    # ---------------------------------------------------------------- fast batch paths
    def simulate(self, phi_cmd, phi_dot_cmd, substeps: int | None = None):
        """Run N control periods (each ``substeps`` integration steps) from the present state
        with commands (N, 4) held per period.

        A tight pure-Python loop over floats (no per-step object or numpy overhead); returns the
        actuator positions and velocities at the end of each period, (N, 4) each, and leaves the
        robot in the final state. Same physics as ``send``/``read``.
        """
        pc = np.asarray(phi_cmd, dtype=float).tolist()
        pdc = np.asarray(phi_dot_cmd, dtype=float).tolist()
        h = self.h
        k = substeps if substeps is not None else self.substeps
        acts = self.controller.actuators
        kp, kd = self.controller.gains.kp, self.controller.gains.kd
        lim = [a.torque_limit for a in acts]
        st = [a.stall_torque for a in acts]
        w0 = [a.no_load_speed for a in acts]
        hJ = [h / j for j in self._J]
        b, fric = self._b, [h * tc / j for tc, j in zip(self._tc, self._J, strict=True)]
        phi, v = list(self.phi), list(self.phi_dot)
        out_p = [None] * len(pc)
        out_v = [None] * len(pc)
        rng4 = range(4)
        for n in range(len(pc)):
            c, cd = pc[n], pdc[n]
            for _ in range(k):
                for i in rng4:
                    vi = v[i]
                    tau = kp[i] * (c[i] - phi[i]) + kd[i] * (cd[i] - vi)
                    w = vi / w0[i]
                    hi = st[i] * (1.0 - w)
                    lo = st[i] * (-1.0 - w)
                    hi = min(hi, lim[i])
                    lo = max(lo, -lim[i])
                    tau = hi if tau > hi else (max(tau, lo))
                    vf = vi + hJ[i] * (tau - b[i] * vi)
                    df = fric[i]
                    vf = vf - df if vf > df else (vf + df if vf < -df else 0.0)
                    v[i] = vf
                    phi[i] += h * vf
            out_p[n] = tuple(phi)
            out_v[n] = tuple(v)
        self.phi, self.phi_dot = phi, v
        return np.array(out_p).reshape(-1, 4), np.array(out_v).reshape(-1, 4)


def simulate_many(controller: PDController, phi0, phi_cmd, phi_dot_cmd, h: float, substeps: int):
    """Vectorised over K independent robots: commands (N, K, 4), phi0 (K, 4) -> phi, phi_dot.

    For whole simulated studies: every trial of every subject advances in one numpy step.
    """
    acts = controller.actuators
    J = np.array([a.inertia for a in acts])
    b = np.array([a.damping for a in acts])
    df = h * np.array([a.coulomb for a in acts]) / J
    pc = np.asarray(phi_cmd, dtype=float)
    pdc = np.asarray(phi_dot_cmd, dtype=float)
    phi = np.array(phi0, dtype=float, copy=True)
    v = np.zeros_like(phi)
    out_p = np.empty_like(pc)
    out_v = np.empty_like(pc)
    for n in range(pc.shape[0]):
        for _ in range(substeps):
            tau = controller.torque_batch(pc[n], pdc[n], phi, v)
            vf = v + h * (tau - b * v) / J
            v = np.where(vf > df, vf - df, np.where(vf < -df, vf + df, 0.0))
            phi = phi + h * v
        out_p[n] = phi
        out_v[n] = v
    return out_p, out_v
