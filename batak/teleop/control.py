"""Actuator models and the PD controller in actuator space (paper eq. 9).

tau = Kp (phi_cmd - phi) + Kd (phi_dot_cmd - phi_dot), then limited by what the actuator can give
at its present speed: a DC motor behind a gearbox has the torque-speed line
tau in [tau_stall (-1 - w/w0), tau_stall (1 - w/w0)] (voltage limit, back EMF) intersected with
[-tau_limit, tau_limit] (current limit). That line is also the speed limit: no torque is left to
drive faster than the no-load speed w0. Numbers (DOMAIN.md):

* Dynamixel XM540-W270 at 12 V: stall 10.6 N m, no load 30 rpm = 3.14 rad/s, 272.5:1.
* MIT Mini Cheetah actuator, 24 V: 6:1, motor current limit ~3 N m -> 18 N m at the joint;
  Kt 0.05 N m/A and R 0.173 ohm give a voltage-limited stall of 24/0.173*0.05*6 = 41.6 N m and a
  no-load joint speed of 24/(0.05*6) = 80 rad/s.
"""

from __future__ import annotations

from dataclasses import dataclass

from numba.extending import register_jitable

from batak.errors import ConfigError


@dataclass(frozen=True)
class ActuatorSpec:
    """One actuator at its output shaft. Inertias in kg m^2 (reflected rotor + driven link)."""

    name: str
    torque_limit: float
    stall_torque: float
    no_load_speed: float
    rotor_inertia: float
    link_inertia: float
    damping: float
    coulomb: float

    def __post_init__(self) -> None:
        if min(self.torque_limit, self.stall_torque, self.no_load_speed) <= 0:
            raise ConfigError(f"actuator {self.name}: torque and speed limits must be > 0")
        if self.rotor_inertia + self.link_inertia <= 0:
            raise ConfigError(f"actuator {self.name}: inertia must be > 0")
        if self.damping < 0 or self.coulomb < 0:
            raise ConfigError(f"actuator {self.name}: damping and friction must be >= 0")

    @property
    def inertia(self) -> float:
        return self.rotor_inertia + self.link_inertia


@register_jitable
def pd_torque(kp, kd, torque_limit, stall_torque, no_load_speed, phi_cmd, phi_dot_cmd, phi,
              phi_dot):
    """Eq. 9 for one actuator, limited by its torque-speed line and its current limit."""
    tau = kp * (phi_cmd - phi) + kd * (phi_dot_cmd - phi_dot)
    w = phi_dot / no_load_speed
    lo = max(stall_torque * (-1.0 - w), -torque_limit)
    hi = min(stall_torque * (1.0 - w), torque_limit)
    return min(max(tau, lo), hi)


def xm540_w270(link_inertia: float = 0.02) -> ActuatorSpec:
    """Dynamixel XM540-W270 (rotor inertia reflected through 272.5:1 is an estimate)."""
    return ActuatorSpec("xm540_w270", 10.6, 10.6, 3.14, 0.012, link_inertia, 0.05, 0.25)


def mini_cheetah(link_inertia: float = 0.02) -> ActuatorSpec:
    """MIT Mini Cheetah actuator (rotor ~6.5e-5 kg m^2 reflected through 6:1)."""
    return ActuatorSpec("mini_cheetah", 18.0, 41.6, 80.0, 0.0024, link_inertia, 0.01, 0.1)


ACTUATOR_KINDS = {"xm540_w270": xm540_w270, "mini_cheetah": mini_cheetah}


@dataclass(frozen=True)
class PDGains:
    kp: tuple[float, float, float, float]
    kd: tuple[float, float, float, float]

    def __post_init__(self) -> None:
        if len(self.kp) != 4 or len(self.kd) != 4 or min(self.kp) < 0 or min(self.kd) < 0:
            raise ConfigError(f"PD gains need four non-negative kp and kd, got {self}")


class PDController:
    """Actuator-space PD (``pd_torque``) with the actuators' torque-speed limits: the gains
    and actuators the simulated robot (``robot_sim``) is driven by."""

    def __init__(self, gains: PDGains, actuators) -> None:
        self.gains = gains
        self.actuators = tuple(actuators)

    def torque(self, phi_cmd, phi_dot_cmd, phi, phi_dot) -> list[float]:
        """``pd_torque`` for the four actuators: what an emulated actuator reports as its load."""
        kp, kd = self.gains.kp, self.gains.kd
        return [pd_torque(kp[i], kd[i], a.torque_limit, a.stall_torque, a.no_load_speed,
                          phi_cmd[i], phi_dot_cmd[i], phi[i], phi_dot[i])
                for i, a in enumerate(self.actuators)]
