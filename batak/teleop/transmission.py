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

Each map is one scalar function of a ``TransmissionTerms`` and four numbers: the interpreter
runs it in the 1 kHz loop (no dispatch to compiled code for four lines of arithmetic), numpy
over whole columns in the batch forms, and compiled loops inline it
(``numba.extending.register_jitable``: the simulation's ``batak.sim.kernels``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np
from numba.extending import register_jitable

from batak.errors import ConfigError
from batak.teleop.terms import floats


class TransmissionTerms(NamedTuple):
    """A ``Transmission`` as the compiled functions read it (``Transmission.terms``)."""

    differential_ratio: float
    pitch_ratio: float
    elbow_ratio: float
    elbow_coupling: float
    signs: tuple[float, float, float, float]
    offsets: tuple[float, float, float, float]


@register_jitable
def phi_from_theta(p, th):
    """IK_phi_theta (eq. 7): actuator positions for topological joint positions th (4)."""
    nd, pr, ne, c, s, o = p  # one unpacking: cheaper than six field look-ups, interpreted
    return (s[0] * nd * (th[0] + th[1]) + o[0],
            s[1] * nd * (th[0] - th[1]) + o[1],
            s[2] * pr * th[2] + o[2],
            s[3] * ne * (th[3] + c * th[2]) + o[3])


@register_jitable
def phi_dot_from_theta_dot(p, td):
    """Eq. 8: actuator velocities for joint velocities td (4)."""
    nd, pr, ne, c, s, _ = p
    return (s[0] * nd * (td[0] + td[1]),
            s[1] * nd * (td[0] - td[1]),
            s[2] * pr * td[2],
            s[3] * ne * (td[3] + c * td[2]))


@register_jitable
def theta_from_phi(p, phi):
    """Inverse of ``phi_from_theta``: what the robot's joints are, from its actuators."""
    nd, pr, ne, c, s, o = p
    a = s[0] * (phi[0] - o[0]) / nd
    b = s[1] * (phi[1] - o[1]) / nd
    t3 = s[2] * (phi[2] - o[2]) / pr
    t4 = s[3] * (phi[3] - o[3]) / ne - c * t3
    return (0.5 * (a + b), 0.5 * (a - b), t3, t4)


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

    @cached_property
    def terms(self) -> TransmissionTerms:
        return TransmissionTerms(float(self.differential_ratio), float(self.pitch_ratio),
                                 float(self.elbow_ratio), float(self.elbow_coupling),
                                 floats(self.signs), floats(self.offsets))

    @cached_property
    def velocity_terms(self) -> TransmissionTerms:
        """The terms without offsets: velocities map by G alone, so the inverse of eq. 8 is
        ``theta_from_phi`` over these (one formula for positions and velocities)."""
        return self.terms._replace(offsets=(0.0, 0.0, 0.0, 0.0))

    # one joint state (tuples), as the 1 kHz loop and the robot's microcontroller use them
    def phi_from_theta(self, th) -> tuple:
        return phi_from_theta(self.terms, th)

    def phi_dot_from_theta_dot(self, td) -> tuple:
        return phi_dot_from_theta_dot(self.terms, td)

    def theta_from_phi(self, phi) -> tuple:
        return theta_from_phi(self.terms, phi)

    def theta_dot_from_phi_dot(self, phi_dot) -> tuple:
        """Joint velocities from actuator velocities (what real actuators report)."""
        return theta_from_phi(self.velocity_terms, phi_dot)

    # the same functions over (N, 4) arrays: numpy evaluates them a column at a time
    def phi_from_theta_batch(self, theta) -> np.ndarray:
        return np.stack(phi_from_theta(self.terms, _columns(theta)), axis=1)

    def phi_dot_from_theta_dot_batch(self, theta_dot) -> np.ndarray:
        return np.stack(phi_dot_from_theta_dot(self.terms, _columns(theta_dot)), axis=1)

    def theta_from_phi_batch(self, phi) -> np.ndarray:
        return np.stack(theta_from_phi(self.terms, _columns(phi)), axis=1)


def _columns(x) -> np.ndarray:
    return np.reshape(np.asarray(x, dtype=float), (-1, 4)).T
