"""One actuator bus, and the robot link that composes buses into the arm's four actuators.

A bus (``ActuatorBus``) is one serial or CAN line with some of the four actuators on it. It works
in each actuator's own sense and units: radians and rad/s at the actuator's output shaft, before
the rig's direction and offset. Per tick the link calls ``command`` once and ``measure`` once; each
is at most one bus transaction (a group sync write, a group sync read, one CAN frame per
actuator). A bus never raises for a bad or missing reply: it counts it and keeps the last good
state; it raises ``ActuatorFault`` (naming the joint) for what the actuator itself reports as a
hardware error, and ``TeleopError`` for a line that cannot be opened or configured.

``ActuatorRobot`` is a robot link (``send(t, theta_cmd, theta_dot_cmd)``, ``read(t) -> (phi,
phi_dot)``, see ``batak.teleop.sources``), so the loop drives real actuators unchanged. It maps
theta <-> phi with the rig's ``Transmission`` and phi <-> each actuator's own angle with its
direction and offset (phi = direction * angle + offset). Safety, in the link because only the
link knows what the actuators report:

* torque stays off from ``start`` until the operator's ``release`` (the e-stop's release) AND a
  command within ``engage_tolerance`` of the measured pose, so torque-on never jumps;
* ``estop`` (and any fault) disables torque on every bus at once and says so in ``notices``;
* the measured pose is checked against the rig's joint limits (plus a margin) and each actuator's
  velocity against the rig's velocity limit: beyond them is a fault.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

from batak.errors import ActuatorFault, TeleopError

ACTUATOR_NAMES = ("differential A", "differential B", "shoulder pitch", "elbow")


def actuator_fault(joint: int, what: str) -> ActuatorFault:
    """The fault of actuator ``joint`` (0..3), named as the arm names it."""
    return ActuatorFault(joint, what, ACTUATOR_NAMES[joint])
"""The four actuators in the order of phi (``transmission.py``)."""


@dataclass
class BusCounters:
    """What went wrong on one bus, for health and the report (never reset while running)."""

    transactions: int = 0
    corrupt: int = 0        # replies that arrived but failed to decode (CRC, length, id)
    missing: int = 0        # replies that did not arrive in time
    hardware_errors: int = 0
    last_error: str = ""    # one line, naming the joint where there is one
    by_joint: dict[int, int] = field(default_factory=dict)  # corrupt+missing per actuator index

    def count(self, kind: str, joint: int | None, text: str) -> None:
        setattr(self, kind, getattr(self, kind) + 1)
        if joint is not None:
            self.by_joint[joint] = self.by_joint.get(joint, 0) + 1
        self.last_error = text

    def as_dict(self) -> dict:
        return {"transactions": self.transactions, "corrupt": self.corrupt,
                "missing": self.missing, "hardware_errors": self.hardware_errors,
                "last_error": self.last_error}


@runtime_checkable
class ActuatorBus(Protocol):
    """One line of actuators. ``joints[k]`` is the actuator index (0..3, ``ACTUATOR_NAMES``) of
    the bus's k-th actuator; every tuple the bus takes or gives is in that order."""

    kind: str
    joints: tuple[int, ...]
    counters: BusCounters

    def start(self) -> None:
        """Open the line, find every actuator, write its configuration and read it back (a
        mismatch is a TeleopError), torque OFF. Idempotent reads only after this."""

    def measure(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(angle, angular velocity) of each actuator, rad and rad/s: one bus transaction. On a
        bad or missing reply the last good value (counted). Raises ActuatorFault for a hardware
        error the actuator reports."""

    def command(self, angle, velocity) -> None:
        """Position (rad) and velocity feed-forward (rad/s) for each actuator: one transaction.
        Ignored by the actuators while torque is off."""

    def enable(self) -> None:
        """Torque on (DYNAMIXEL torque enable, Cheetah motor mode) at the last commanded pose."""

    def disable(self) -> None:
        """Torque off (exit motor mode). Must work, or try its best, in any state."""

    def close(self) -> None:
        """Disable, then release the line."""


class ActuatorRobot:
    """The robot link over one or more actuator buses (see the module docstring)."""

    def __init__(self, buses, transmission, directions, offsets, joint_min, joint_max,
                 velocity_limit, engage_tolerance: float = 0.05, limit_margin: float = 0.05):
        self.buses = list(buses)
        seen = sorted(j for b in self.buses for j in b.joints)
        if seen != [0, 1, 2, 3]:
            raise TeleopError(f"the buses must drive actuators 1-4 once each, got {seen}")
        self.transmission = transmission
        self.directions = tuple(float(d) for d in directions)
        self.offsets = tuple(float(o) for o in offsets)
        self.joint_min, self.joint_max = tuple(joint_min), tuple(joint_max)
        self.velocity_limit = tuple(velocity_limit)
        self.engage_tolerance = engage_tolerance
        self.limit_margin = limit_margin
        self.phi = (math.nan,) * 4
        self.phi_dot = (math.nan,) * 4
        self.enabled = False
        self.released = False
        self.fault: ActuatorFault | None = None
        self.notices: list[str] = []   # one line each: torque on/off and why
        self.started = False

    # ----------------------------------------------------------------- lifecycle
    def start(self) -> None:
        """Every bus configured and read back, torque off; the pose measured."""
        if self.started:
            return
        try:
            for b in self.buses:
                b.start()
        except Exception:
            self.close()
            raise
        self.started = True
        self._measure()

    def release(self) -> None:
        """The operator confirmed: torque may come on at the next command near the pose."""
        if self.fault is None:
            self.released = True

    def estop(self, reason: str = "e-stop") -> None:
        """Torque off on every bus, at once; torque comes back only after ``release``."""
        self.released = False
        self._disable(f"{reason}: torque disabled on all actuators")

    def close(self) -> None:
        self._disable("link closed: torque disabled on all actuators")
        for b in self.buses:
            try:
                b.close()
            except Exception as exc:  # closing must reach every bus
                self.notices.append(f"{b.kind} bus: close failed: {exc}")

    def _disable(self, why: str) -> None:
        errors = []
        for b in self.buses:
            try:
                b.disable()
            except Exception as exc:  # one bus failing must not keep the others on
                errors.append(f"{b.kind} bus: {exc}")
        if self.enabled or errors:
            self.notices.append(why + (f" (failed: {'; '.join(errors)})" if errors else ""))
        self.enabled = False

    def _fail(self, fault: ActuatorFault) -> None:
        self.fault = fault
        self.released = False
        self._disable(f"{fault}: torque disabled on all actuators")
        raise fault

    # ----------------------------------------------------------------- robot link interface
    def read(self, t: float):
        if not self.started:
            self.start()
        return self.phi, self.phi_dot

    def send(self, t: float, theta_cmd, theta_dot_cmd) -> None:
        if not self.started:
            self.start()
        if self.fault is not None:
            raise self.fault
        tr = self.transmission
        phi_cmd = tr.phi_from_theta(theta_cmd)
        phi_dot_cmd = tr.phi_dot_from_theta_dot(theta_dot_cmd)
        if not self.enabled and self.released:
            self._engage(phi_cmd)
        d, o = self.directions, self.offsets
        for b in self.buses:
            b.command(tuple(d[j] * (phi_cmd[j] - o[j]) for j in b.joints),
                      tuple(d[j] * phi_dot_cmd[j] for j in b.joints))
        self._measure()

    def _engage(self, phi_cmd) -> None:
        gap = max(abs(phi_cmd[j] - self.phi[j]) for j in range(4))
        if not gap <= self.engage_tolerance:
            return  # the safety layer's hold converges on the pose; never jump to it
        # the first command goes out before torque, so each actuator holds where it is
        d, o = self.directions, self.offsets
        for b in self.buses:
            b.command(tuple(d[j] * (phi_cmd[j] - o[j]) for j in b.joints),
                      (0.0,) * len(b.joints))
        for b in self.buses:
            b.enable()
        self.enabled = True
        self.notices.append(f"torque enabled on all actuators (command within {gap:.4f} rad "
                            "of the measured pose)")

    def _measure(self) -> None:
        phi = list(self.phi)
        phi_dot = list(self.phi_dot)
        d, o = self.directions, self.offsets
        for b in self.buses:
            try:
                ang, vel = b.measure()
            except ActuatorFault as fault:
                self._fail(fault)
            for k, j in enumerate(b.joints):
                phi[j] = d[j] * ang[k] + o[j]
                phi_dot[j] = d[j] * vel[k]
        self.phi, self.phi_dot = tuple(phi), tuple(phi_dot)
        self._check_limits()

    def _check_limits(self) -> None:
        """The rig's limits against what the actuators report (joints, then velocities)."""
        if any(math.isnan(p) for p in self.phi):
            return  # nothing measured yet on some bus; counted there as missing
        tr = self.transmission
        th = tr.theta_from_phi(self.phi)
        m = self.limit_margin
        for i in range(4):  # joint i is named by actuator i: it moves it (G^-1[i][i] != 0)
            if not self.joint_min[i] - m <= th[i] <= self.joint_max[i] + m:
                self._fail(actuator_fault(
                    i, f"joint {i + 1} measured at {math.degrees(th[i]):.1f} deg, "
                    f"outside its limits [{math.degrees(self.joint_min[i]):.1f}, "
                    f"{math.degrees(self.joint_max[i]):.1f}] deg"))
        thd = tr.theta_dot_from_phi_dot(self.phi_dot)
        for i in range(4):
            if abs(thd[i]) > 1.5 * self.velocity_limit[i]:
                self._fail(actuator_fault(
                    i, f"joint {i + 1} measured moving at {thd[i]:.2f} rad/s, over "
                    f"1.5 x its limit {self.velocity_limit[i]:.2f} rad/s"))

    # ----------------------------------------------------------------- health
    def health(self) -> dict:
        return {"enabled": self.enabled, "released": self.released,
                "fault": str(self.fault) if self.fault else "",
                "buses": [dict(kind=b.kind, joints=list(b.joints), **b.counters.as_dict())
                          for b in self.buses]}
