"""Cheetah-type actuators emulated on a python-can bus, moved by batak's robot dynamics.

Each emulated actuator answers the frames of ``cheetah`` as the Mini Cheetah motor controller
does: special frames enter and exit motor mode and zero the encoder, an 8-byte command sets the PD
target (p_des, v_des, kp, kd, t_ff) that the actuator itself runs, and every frame addressed to
it is answered with a 6-byte reply of its encoder position, velocity and torque. Out of motor mode
it drives nothing (commands are answered, not obeyed); entering motor mode starts with zero gains
until the next command, so entering never moves the arm.

Command timeout: no command for ``command_timeout_s`` and the actuator stops driving (zero kp,
kd and torque, as the Mini Cheetah firmware does when its CAN timeout is set); it stays in motor
mode and the next command drives again. The timeout is modelled exactly in the emulator's time:
the dynamics run to the instant it expires, whenever the emulator notices; time the emulator
itself was not running (a loaded machine) never counts as host silence.

The physics are ``SimulatedRobot``'s (one inertia per actuator, the torque-speed line, viscous and
Coulomb friction), run on the actuators' shaft angles, with the PD law of each actuator's latest
command as its controller gains (t_ff folded into the position target: kp (p + t_ff / kp - q) is
the same torque). A pure torque command (kp = kd = 0, t_ff != 0) is not
modelled: it drives nothing and is counted in ``unmodelled``; batak never sends one.

The actuator's mounting (``mounting``: direction d and offset o per actuator, phi = d q + o) is
the emulator's own ground truth, apart from the host's rig file, so a test can tell a rig file
with a wrong direction from a right one.

Time comes from the injected clock: ``handle`` and ``advance`` take the time, and ``serve`` (a
thread or a process's main loop) reads ``clock.now()``, so the same emulator runs stepped on a
``VirtualClock`` in tests and on the wall clock for a rehearsal.
"""

from __future__ import annotations

import math
import sys
import threading

from batak.teleop.actuators.cheetah import (
    COMMAND_LEN,
    ENTER_MOTOR_MODE,
    EXIT_MOTOR_MODE,
    ZERO_POSITION,
    CheetahConfig,
    config_from_bus,
    open_can,
    pack_reply,
    unpack_command,
)
from batak.teleop.control import PDController, PDGains
from batak.teleop.robot_sim import SimulatedRobot
from batak.teleop.transmission import Transmission


class _Actuator:
    __slots__ = (
        "cmd",
        "direction",
        "frames",
        "last_cmd_t",
        "motor",
        "motor_mode",
        "offset",
        "slot",
        "zero",
    )

    def __init__(self, motor, direction: float, offset: float) -> None:
        self.motor, self.slot = motor, motor.joint
        self.direction, self.offset = direction, offset
        self.zero = 0.0            # encoder reading = shaft angle - zero
        self.motor_mode = False
        self.cmd = None            # (p_des, v_des, kp, kd, t_ff) while driving
        self.last_cmd_t = 0.0
        self.frames = 0


class CheetahEmulator:
    """The actuators of one ``CheetahConfig`` on its CAN line (or on ``can_bus``)."""

    def __init__(self, config: CheetahConfig, actuators, clock, mounting=None,
                 phi0=(0.0, 0.0, 0.0, 0.0), can_bus=None, rate_hz: float = 1000.0,
                 substeps: int = 2) -> None:
        self.config, self.clock = config, clock
        self.specs = tuple(actuators)
        mounting = mounting or [(1.0, 0.0)] * len(config.motors)
        self.acts = [_Actuator(m, float(d), float(o))
                     for m, (d, o) in zip(config.motors, mounting, strict=True)]
        self._by_id = {a.motor.can_id: a for a in self.acts}
        q0 = [0.0] * 4
        for a in self.acts:
            q0[a.slot] = a.direction * (phi0[a.slot] - a.offset)
        self._gains = ((0.0,) * 4, (0.0,) * 4)
        # the robot's state is set and read in shaft angles (phi, phi_cmd), so its
        # transmission (theta <-> phi, used by its send) is never used here
        self.robot = SimulatedRobot(PDController(PDGains(*self._gains), self.specs),
                                    Transmission(), rate_hz, substeps, watchdog_s=math.inf)
        self.robot.phi, self.robot.phi_cmd = list(q0), list(q0)
        self.can = can_bus
        self._own_can = can_bus is None
        self.lock = threading.Lock()
        self.timeouts: list[tuple[int, float]] = []   # (actuator index, time it expired)
        self.unmodelled = 0
        self.ignored = 0            # frames of a length no actuator takes
        self.drop_replies = 0       # fault injection: the next n replies are not sent
        self.corrupt_next: str | None = None   # "length" or "id": the next reply is bad
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._woke = 0.0            # when serve last came back from waiting on the line

    # ------------------------------------------------------------------ ground truth
    def phi(self) -> tuple[float, ...]:
        """The actuators' true output angles (phi order; slots not emulated here are nan)."""
        with self.lock:
            out = [math.nan] * 4
            for a in self.acts:
                out[a.slot] = a.direction * self.robot.phi[a.slot] + a.offset
            return tuple(out)

    def velocity(self, joint: int) -> float:
        with self.lock:
            a = next(a for a in self.acts if a.slot == joint)
            return a.direction * self.robot.phi_dot[a.slot]

    def motor_mode(self, joint: int) -> bool:
        with self.lock:
            return next(a for a in self.acts if a.slot == joint).motor_mode

    def driving(self, joint: int) -> bool:
        """In motor mode with a command in force (no timeout since): torque can flow."""
        with self.lock:
            a = next(a for a in self.acts if a.slot == joint)
            return a.motor_mode and a.cmd is not None

    # ------------------------------------------------------------------ the actuators
    def _drive(self) -> None:
        """The robot's controller and targets from every actuator's present command."""
        kp, kd = [0.0] * 4, [0.0] * 4
        r = self.robot
        target, vel = list(r.phi), [0.0] * 4
        for a in self.acts:
            if not a.motor_mode or a.cmd is None:
                continue
            p, v, gp, gd, tff = a.cmd
            s = a.slot
            kp[s], kd[s], vel[s] = gp, gd, v
            target[s] = p + a.zero
            if gp > 0:
                target[s] += tff / gp
            elif gd > 0:
                vel[s] += tff / gd
            elif tff != 0:
                self.unmodelled += 1
        gains = (tuple(kp), tuple(kd))
        if gains != self._gains:
            self._gains = gains
            r.controller = PDController(PDGains(*gains), self.specs)
        r.phi_cmd, r.phi_dot_cmd = target, vel

    def _advance_locked(self, t: float, heard: float | None = None) -> None:
        limit = self.config.command_timeout_s
        until = t if heard is None else min(t, heard)
        while True:
            due = [(a.last_cmd_t + limit, a) for a in self.acts if a.cmd is not None]
            due = [d for d in due if d[0] < until]
            if not due:
                break
            t_out, a = min(due, key=lambda d: d[0])
            self.robot.read(t_out)
            a.cmd = None
            self.timeouts.append((a.slot, t_out))
            self._drive()
        self.robot.read(t)

    def advance(self, t: float, heard: float | None = None) -> None:
        """Run the dynamics up to time t, and any command timeout up to ``heard`` (default t:
        until when the line is known to have been silent)."""
        with self.lock:
            self._advance_locked(t, heard)

    def handle(self, msg, t: float, heard: float | None = None):
        """Take one CAN frame at time t; the reply frame's data (or None: not for us / dropped).

        ``heard`` (<= t): the frame may have waited in the line's queue since then (the
        emulator was not running), so no command timeout expires after it."""
        if msg.is_extended_id:
            return None
        a = self._by_id.get(msg.arbitration_id)
        if a is None:
            return None
        d = bytes(msg.data)
        with self.lock:
            self._advance_locked(t, heard)
            a.frames += 1
            if d == ENTER_MOTOR_MODE:
                a.motor_mode, a.cmd, a.last_cmd_t = True, None, t
            elif d == EXIT_MOTOR_MODE:
                a.motor_mode, a.cmd = False, None
            elif d == ZERO_POSITION:
                if not a.motor_mode:
                    a.zero = self.robot.phi[a.slot]
            elif len(d) == COMMAND_LEN:
                if a.motor_mode:
                    a.cmd, a.last_cmd_t = unpack_command(a.motor.ranges, d), t
            else:
                self.ignored += 1
                return None
            self._drive()
            return self._reply(a)

    def _reply(self, a: _Actuator):
        if self.drop_replies > 0:
            self.drop_replies -= 1
            return None
        r = self.robot
        s = a.slot
        tau = r.controller.torque(r.phi_cmd, r.phi_dot_cmd, r.phi, r.phi_dot)[s]
        data = pack_reply(a.motor.ranges, a.motor.can_id, r.phi[s] - a.zero, r.phi_dot[s], tau)
        bad, self.corrupt_next = self.corrupt_next, None
        if bad == "length":
            data = data[:5]
        elif bad == "id":
            data = bytes([(data[0] + 0x40) & 0xFF]) + data[1:]
        return data

    # ------------------------------------------------------------------ on the line
    def serve_once(self, timeout: float) -> bool:
        """Wait up to ``timeout`` for one frame, answer it; run the dynamics to now either way.

        A frame read now came at some time since the last wake-up: the emulator's own
        descheduling (a loaded machine) is not host silence, so no timeout expires after it."""
        import can

        waiting = self.clock.now()
        msg = self.can.recv(timeout=timeout)
        t = self.clock.now()
        heard, self._woke = self._woke, t
        if msg is None:  # silent from when it began waiting, for as long as it waited
            self.advance(t, waiting + timeout)
            return False
        data = self.handle(msg, t, heard)
        if data is not None:
            self.can.send(can.Message(arbitration_id=self.config.host_id, data=data,
                                      is_extended_id=False))
        return True

    def serve(self, poll_s: float = 0.005) -> None:
        """Answer frames until ``stop``; between frames the dynamics follow the clock. A frame
        is answered as it comes; ``poll_s`` is only how often a silent line is looked at (a
        timeout expires at its exact time whenever it is noticed)."""
        while not self._stop.is_set():
            self.serve_once(poll_s)

    def start(self) -> CheetahEmulator:
        """Open the line (unless given one) and serve it on a daemon thread."""
        if self.can is None:
            self.can = open_can(self.config)
        self._stop.clear()
        self._woke = self.clock.now()
        self._thread = threading.Thread(target=self.serve, name="cheetah-emulator",
                                        daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        if self.can is not None and self._own_can:
            self.can.shutdown()
            self.can = None

    def __enter__(self) -> CheetahEmulator:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def from_rig(cfg, rig, clock, theta0=(0.0, 0.0, 0.0, 0.0), can_bus=None) -> CheetahEmulator:
    """The emulator of one ``[[robot.bus]]`` of kind cheetah (``BusConfig``) of ``rig``: the
    rig's actuator models and gains, each actuator mounted as the rig file says, at theta0."""
    return CheetahEmulator(config_from_bus(cfg, rig), rig.actuators, clock,
                           [(a.direction, a.offset) for a in cfg.actuators],
                           rig.transmission.phi_from_theta(theta0), can_bus,
                           rig.loop.rate_hz, rig.sim_substeps)


def main(argv=None, stdin=None, out=None) -> None:
    """Serve a rig file's ``n``-th ``[[robot.bus]]`` (kind cheetah) on its own interface (one
    that reaches other processes: udp_multicast here, socketcan vcan where the kernel has it).
    Says ``can <interface>:<channel>`` when up; reads ``state <id>`` (answers ``state <id>
    angle=.. velocity=.. motor_mode=0|1 driving=0|1``) and ``quit`` from stdin; before each
    answer says ``timeout <id> <t>`` for each command timeout since the last."""
    from batak.clock import WallClock
    from batak.teleop.actuators.config import rig_and_bus_from_argv

    stdin, out = stdin or sys.stdin, out or sys.stdout
    rig, cfg = rig_and_bus_from_argv(argv, __doc__.splitlines()[0])
    emu = from_rig(cfg, rig, WallClock()).start()
    said = 0
    try:
        print(f"can {emu.config.where}", file=out, flush=True)
        for line in stdin:
            words = line.split()
            ids = {a.slot: a.motor.can_id for a in emu.acts}
            for joint, t in emu.timeouts[said:]:
                print(f"timeout {ids[joint]} {t:.6f}", file=out, flush=True)
            said = len(emu.timeouts)
            if words[:1] == ["quit"]:
                break
            if words[:1] == ["state"] and len(words) == 2 and words[1].isdigit():
                a = emu._by_id.get(int(words[1]))
                if a is not None:
                    with emu.lock:
                        q, v = emu.robot.phi[a.slot] - a.zero, emu.robot.phi_dot[a.slot]
                    print(f"state {words[1]} angle={q:.6f} velocity={v:.6f} "
                          f"motor_mode={int(a.motor_mode)} driving={int(emu.driving(a.slot))}",
                          file=out, flush=True)
                    continue
            print(f"error {line.strip()!r}", file=out, flush=True)
    finally:
        emu.stop()


if __name__ == "__main__":
    main()
