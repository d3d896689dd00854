"""Actuator transmission IK_phi_theta of the robot (paper eqs. 7-8) and its inverse.

Actuators, in order: phi1, phi2 = the two Dynamixel XM540-W270 of the differential shoulder,
phi3 = the shoulder-pitch Mini Cheetah actuator, phi4 = the elbow Mini Cheetah actuator.

* Differential (bevel gimbal): yaw is the common mode and roll the differential mode of the two
  motors, phi1 = N_d (theta1 + theta2), phi2 = N_d (theta1 - theta2).
* Pitch: direct drive at the actuator output, phi3 = N_p theta3.
* Elbow through a parallelogram: its crank sits on the pitch body's base, so the crank angle is the
  forearm's angle in the workplane, phi4 = N_e (theta4 + c theta3) with coupling c = 1.

All of these are linear, phi = G theta + phi0, so velocities map with G alone (eq. 8 is exact) and
the inverse is exact. Ratios, signs, coupling and offsets are rig data.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from batak.errors import ConfigError


@dataclass(frozen=True)
class Transmission:
    differential_ratio: float = 1.0
    pitch_ratio: float = 1.0
    elbow_ratio: float = 1.0
    elbow_coupling: float = 1.0
    signs: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    offsets: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        for key in ("differential_ratio", "pitch_ratio", "elbow_ratio"):
            if getattr(self, key) == 0:
                raise ConfigError(f"transmission {key} must be non-zero")
        if any(s not in (-1.0, 1.0) for s in self.signs):
            raise ConfigError(f"transmission signs must be +1 or -1, got {self.signs}")

    @property
    def G(self) -> np.ndarray:
        """d phi / d theta (4x4)."""
        nd, s = self.differential_ratio, self.signs
        G = np.array(
            [
                [nd, nd, 0.0, 0.0],
                [nd, -nd, 0.0, 0.0],
                [0.0, 0.0, self.pitch_ratio, 0.0],
                [0.0, 0.0, self.elbow_ratio * self.elbow_coupling, self.elbow_ratio],
            ]
        )
        return np.asarray(s, dtype=float)[:, None] * G

    @property
    def G_inv(self) -> np.ndarray:
        return np.linalg.inv(self.G)

    # scalar paths (pure math; four lines each so the 1 kHz step stays cheap)
    def phi_from_theta(self, th):
        """IK_phi_theta: actuator positions for topological joint positions."""
        nd, s, o = self.differential_ratio, self.signs, self.offsets
        ne = self.elbow_ratio
        return (
            s[0] * nd * (th[0] + th[1]) + o[0],
            s[1] * nd * (th[0] - th[1]) + o[1],
            s[2] * self.pitch_ratio * th[2] + o[2],
            s[3] * ne * (th[3] + self.elbow_coupling * th[2]) + o[3],
        )

    def phi_dot_from_theta_dot(self, td):
        nd, s, ne = self.differential_ratio, self.signs, self.elbow_ratio
        return (
            s[0] * nd * (td[0] + td[1]),
            s[1] * nd * (td[0] - td[1]),
            s[2] * self.pitch_ratio * td[2],
            s[3] * ne * (td[3] + self.elbow_coupling * td[2]),
        )

    def theta_from_phi(self, phi):
        """Inverse of ``phi_from_theta``: what the robot's joints are, from its actuators."""
        nd, s, o = self.differential_ratio, self.signs, self.offsets
        a = s[0] * (phi[0] - o[0]) / nd
        b = s[1] * (phi[1] - o[1]) / nd
        t3 = s[2] * (phi[2] - o[2]) / self.pitch_ratio
        t4 = s[3] * (phi[3] - o[3]) / self.elbow_ratio - self.elbow_coupling * t3
        return (0.5 * (a + b), 0.5 * (a - b), t3, t4)

    def theta_dot_from_phi_dot(self, pd):
        nd, s = self.differential_ratio, self.signs
        a, b = s[0] * pd[0] / nd, s[1] * pd[1] / nd
        t3 = s[2] * pd[2] / self.pitch_ratio
        return (0.5 * (a + b), 0.5 * (a - b), t3,
                s[3] * pd[3] / self.elbow_ratio - self.elbow_coupling * t3)

    # batch paths
    def phi_from_theta_batch(self, theta):
        return np.asarray(theta, dtype=float) @ self.G.T + np.asarray(self.offsets)

    def phi_dot_from_theta_dot_batch(self, theta_dot):
        return np.asarray(theta_dot, dtype=float) @ self.G.T

    def theta_from_phi_batch(self, phi):
        return (np.asarray(phi, dtype=float) - np.asarray(self.offsets)) @ self.G_inv.T
