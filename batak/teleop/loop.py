"""The 1 kHz teleoperation loop on an injected clock.

Per tick: source -> theta_H -> mapping (bumpless blend while switching) -> velocity approximator ->
safety -> IK_phi_theta -> robot link; every ``publish_every`` ticks one ``Sample`` goes to the sink
(200 Hz by default) with theta_H, the human end-effector, theta_cmd, theta_dot_cmd, phi, the robot
end-effector and the safety flags OR-ed over the ticks since the previous sample, so no
intervention is lost to decimation.

Scheduling is drift-free: tick k is due at t0 + k T, computed from the start, never from "now"; a
late tick does not shift later ones, and ticks missed by more than a period are skipped (counted in
``overruns``) rather than bunched. On a VirtualClock the same code runs a simulation at full speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from batak.samplerow import SAMPLE_ROW, Decimation
from batak.teleop import arm
from batak.teleop.blend import blend_terms, blend_tick
from batak.teleop.filters import VelocityApproximator
from batak.teleop.mappings import MAPPINGS
from batak.teleop.safety import SafetyEvent, SafetyLayer
from batak.teleop.transmission import phi_dot_from_theta_dot, phi_from_theta

SAMPLE_DTYPE = SAMPLE_ROW.record_dtype(("mapping", "U8"))
"""Samples as a numpy record array (logging, IPC, replay): a field per sample row group."""


@dataclass(frozen=True, slots=True)
class Sample:
    """One published sample: the sample row's groups by name, and the active mapping."""

    t: float
    theta_h: tuple
    human_ee: tuple
    theta_cmd: tuple
    theta_dot_cmd: tuple
    phi: tuple
    robot_ee: tuple
    flags: int
    mapping: str


def next_tick(t0: float, k: int, T: float, now: float) -> int:
    """The tick to run when tick ``k`` (due t0 + k T) is next and the clock reads ``now``:
    ``k`` itself, or, when it is more than a period late, the latest tick already due (the
    ones between are skipped: overruns)."""
    if now > t0 + (k + 1) * T:
        return int((now - t0) / T)
    return k


def samples_to_array(samples) -> np.ndarray:
    names = SAMPLE_DTYPE.names
    return np.array([tuple(getattr(s, f) for f in names) for s in samples], dtype=SAMPLE_DTYPE)


class TeleopLoop:
    """One pilot, one robot, one mapping at a time."""

    def __init__(self, rig, mapping, source, robot, clock, sink=None, publish_every=None,
                 human=None):
        self.rig = rig
        self.human = human if human is not None else mapping.human
        self.robot_geom = rig.robot
        self.source, self.robot, self.clock = source, robot, clock
        self.sink = sink
        self.T = rig.loop.period_s
        self.logging = Decimation(publish_every or rig.loop.publish_every)
        self.transmission = rig.transmission
        self.velocity = VelocityApproximator(rig.loop.velocity_cutoff_hz, self.T)
        self.safety = SafetyLayer(rig.safety, rig.robot, self.T)
        self.mapping = mapping
        self._blend_from = None
        self._alpha = 1.0
        self._blend = blend_terms(rig.loop)
        self.theta_h = None
        self.ticks = 0
        self.overruns = 0
        self.tick_times: np.ndarray | None = None
        self._flags = 0
        self.last = None
        self._started = False
        self._stop = False

    def request_stop(self) -> None:
        """Make ``run`` return after the current tick."""
        self._stop = True

    # ------------------------------------------------------------------ control from the engine
    def set_mapping(self, mapping) -> None:
        """Switch at run time; the command blends from the old mapping's to the new one's output."""
        if mapping is self.mapping:
            return
        if self.theta_h is None:
            self.mapping = mapping
            return
        self._blend_from = self.mapping if self._blend_from is None else self._blend_from
        self.mapping = mapping
        self._alpha = 0.0

    @property
    def blending(self) -> bool:
        return self._blend_from is not None

    def estop(self, reason: str = "e-stop input") -> None:
        self.safety.estop(self.clock.now(), reason)

    def reset_estop(self) -> None:
        self.safety.reset_estop(self.clock.now())

    def drain_events(self) -> list[SafetyEvent]:
        return self.safety.drain_events()

    # ------------------------------------------------------------------ the step
    def _mapped(self, th):
        cmd = self.mapping.command(th)
        if self._blend_from is None:
            return cmd
        self._alpha, cmd = blend_tick(self._blend, self._alpha, self._blend_from.command(th), cmd)
        if self._alpha >= 1.0:
            self._blend_from = None
        return cmd

    def compute(self, t: float, theta_h, fresh: bool = True):
        """mapping + approximator + safety + transmission for one tick (no I/O).

        Returns (theta_cmd, theta_dot_cmd, phi_cmd, phi_dot_cmd, flags).
        """
        zero = (0.0, 0.0, 0.0, 0.0)
        if fresh and theta_h is not None and not (
                math.isfinite(theta_h[0]) and math.isfinite(theta_h[1])
                and math.isfinite(theta_h[2]) and math.isfinite(theta_h[3])):
            # A non-finite linkage reading is the safety layer's fault (held, counted, a trip
            # when they go on), never the mapping's input nor the velocity approximator's,
            # whose state would keep the NaN for the rest of the session; ``theta_h`` stays
            # the last good reading.
            cmd, tdot = theta_h, zero
        else:
            if fresh and theta_h is not None:
                self.theta_h = theta_h
            else:
                fresh = False
            th = self.theta_h
            if th is None:
                cmd, tdot = tuple(self.safety.prev), zero
            else:
                cmd = self._mapped(th)
                tdot = self.velocity.update(cmd)
        theta, theta_dot, flags = self.safety.filter(t, cmd, tdot, fresh)
        q = self.transmission.terms
        return (theta, theta_dot, phi_from_theta(q, theta), phi_dot_from_theta_dot(q, theta_dot),
                flags)

    def warm(self) -> None:
        """Load the tick's compiled code now rather than in its first ticks (numba loads a
        cached function at its first call, milliseconds), so that memory locked on fault
        (``batak.teleop.realtime``) holds it: every mapping's command, both end-effectors
        and the wall, at the rest pose. Pure: no state moves."""
        rest = (0.0, 0.0, 0.0, 0.0)
        for cls in MAPPINGS.values():
            cls(self.human, self.robot_geom).command(rest)
        arm.end_effector(self.human, rest)
        arm.end_effector(self.robot_geom, rest)
        self.safety.wall_x(rest)

    def start(self) -> None:
        """Align safety and approximator with the robot's present pose before the first tick."""
        t = self.clock.now()
        phi, _ = self.robot.read(t)
        theta_r = self.transmission.theta_from_phi(phi)
        self.safety.reset(theta_r, t)
        self.velocity.reset(theta_r)
        self._started = True

    def tick(self, t: float) -> None:
        if not self._started:
            self.start()
        theta_h = self.source.read(t)
        theta, theta_dot, _, _, flags = self.compute(t, theta_h, theta_h is not None)
        self.robot.send(t, theta, theta_dot)
        k = self.ticks
        self.ticks += 1
        self._flags |= flags
        if self.logging.logs(k):
            self._publish(t, theta, theta_dot)

    def _publish(self, t, theta, theta_dot) -> None:
        phi, _ = self.robot.read(t)
        th_r = self.transmission.theta_from_phi(phi)
        th_h = self.theta_h if self.theta_h is not None else (math.nan,) * 4
        human_ee = arm.end_effector(self.human, th_h)
        s = Sample(t, tuple(th_h), human_ee, tuple(theta), tuple(theta_dot), tuple(phi),
                   arm.end_effector(self.robot_geom, th_r), self._flags, self.mapping.name)
        self._flags = 0
        self.last = s
        if self.sink is not None:
            self.sink(s)

    # ------------------------------------------------------------------ scheduling
    def run(self, steps: int, record_ticks: bool = False, between=None) -> None:
        """Run ``steps`` ticks on the deadline schedule t0 + k T.

        ``between`` (optional callable) runs after each tick within the same period, e.g. to poll
        an IPC pipe; it must be quick. ``record_ticks``: ``tick_times`` holds the clock at each
        tick's start, in a buffer allocated before the first tick (nothing grows per tick).
        """
        clock, T = self.clock, self.T
        if not self._started:
            self.start()
        t0 = clock.now()
        times = np.empty(steps if record_ticks else 0)
        n = 0
        k = 0
        self._stop = False
        while k < steps and not self._stop:
            k += 1
            skip_to = next_tick(t0, k, T, clock.now())
            self.overruns += skip_to - k
            k = skip_to
            due = t0 + k * T
            clock.sleep_until(due)
            if record_ticks:
                times[n] = clock.now()
                n += 1
            self.tick(due)
            if between is not None:
                between()
        if record_ticks:
            self.tick_times = times[:n]
