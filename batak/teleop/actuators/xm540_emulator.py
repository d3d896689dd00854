"""XM540 servos on one emulated RS-485 bus behind a pty, speaking Protocol 2.0 byte for byte.

``XM540Bus`` parses the host's bytes (``dxl_packets``), answers ping, read, write, sync read and
write, bulk read and write and reboot from each servo's control table (``xm540_servo``), in ID
order as a daisy chain does, and moves the servos with batak's robot dynamics (``robot_sim``: the
rig's actuator model and actuator-space PD, one control period at a time), so that a commanded
angle reads back as the same angle once settled. The servos' bus watchdog trips when no
instruction has included a servo for its set time: it then holds where it is and refuses goals.
Torque off leaves the geared servo where it stands.

Faults for tests (``drop``, ``corrupt``: the next status packet of a servo is lost or has a
wrong CRC; ``fail``: latch a hardware error) come through the methods or, when served
(``python -m batak.teleop.actuators.xm540_emulator --rig R``), through standard input:

    stdout: ``pty <path>`` first, then ``watchdog <id> <t> heard <t>`` (a trip, and when the
            host was last heard; time.monotonic), ``ok``/``error ...``, ``state ...``
    stdin:  ``drop <id>`` | ``corrupt <id>`` | ``fail <id> overload|overheating`` |
            ``state <id>`` | ``quit`` (and the end of input: the parent is gone)
"""

from __future__ import annotations

import math
import os
import select
import sys
import time

from batak.board.pty import open_raw_pty
from batak.teleop.actuators import dxl_packets as P
from batak.teleop.actuators import xm540_table as X
from batak.teleop.actuators.xm540_servo import XM540

FAULTS = {"overload": X.HW_OVERLOAD, "overheating": X.HW_OVERHEATING,
          "voltage": X.HW_INPUT_VOLTAGE, "encoder": X.HW_ENCODER,
          "shock": X.HW_ELECTRICAL_SHOCK}
TORQUE_PER_AMP = 10.6 / 4.4  # XM540-W270 at 12 V: stall torque / stall current (an estimate)


class XM540Bus:
    """Servos ``{id: actuator index}`` driven by the rig's robot dynamics on caller's time."""

    def __init__(self, rig, servos: dict[int, int], angles: dict[int, float] | None = None,
                 on_trip=None) -> None:
        from batak.teleop.chain import build_robot

        self.robot = build_robot(rig)
        self.period = rig.loop.period_s
        self.servos = {i: XM540(i, (angles or {}).get(i, 0.0)) for i in sorted(servos)}
        self.joint = dict(servos)
        self.parser = P.PacketParser()
        self.t: float | None = None
        self.drop: set[int] = set()
        self.corrupt: set[int] = set()
        self.on_trip = on_trip
        self.answered = 0
        for i, s in self.servos.items():
            self.robot.phi[self.joint[i]] = s.present_angle()
        # load the compiled physics now (about 0.25 s from numba's cache), not on the first
        # packet: a servo that took that long would miss the host's first ping
        self.robot.simulate([[0.0] * 4] * 0, [[0.0] * 4] * 0)

    # ------------------------------------------------------------------ host bytes in, out
    def handle(self, data: bytes, t: float, since: float | None = None) -> bytes:
        """Feed the host's bytes, heard at time ``t``; the status packets the servos send back.
        ``since``: the bytes arrived somewhere in (since, t]; the servos move to ``since`` first,
        and count the host as heard at ``t`` (the benefit of the doubt goes to the host)."""
        self.advance(t if since is None else since)
        out = bytearray()
        bad = len(self.parser.bad)
        for pkt in self.parser.feed(data):
            out += self._dispatch(pkt, t)
        for ident in self.parser.bad[bad:]:
            if ident in self.servos:  # a unicast instruction with a bad CRC: say so
                out += self._status(ident, P.ERR_CRC)
        del self.parser.bad[:]
        return bytes(out)

    def _status(self, ident: int, number: int = 0, params: bytes = b"") -> bytes:
        if ident in self.drop:
            self.drop.discard(ident)
            return b""
        s = self.servos[ident]
        pkt = P.encode_status(ident, s.error_byte(number), params)
        if ident in self.corrupt:
            self.corrupt.discard(ident)
            pkt = pkt[:-1] + bytes([pkt[-1] ^ 0x5A])
        self.answered += 1
        return pkt

    def _replies(self, ident: int, inst: int) -> bool:
        level = self.servos[ident].get(X.STATUS_RETURN_LEVEL)
        return inst == P.PING or level >= 2 or (level == 1 and inst in (
            P.READ, P.SYNC_READ, P.BULK_READ))

    def _dispatch(self, pkt: P.Packet, t: float) -> bytes:
        i, p, ours = pkt.inst, pkt.params, self.servos
        if pkt.ident != P.BROADCAST_ID and pkt.ident not in ours:
            return b""
        unicast = pkt.ident != P.BROADCAST_ID
        targets = [pkt.ident] if unicast else list(ours)
        u16 = _u16
        if i in (P.SYNC_READ, P.SYNC_WRITE, P.BULK_READ, P.BULK_WRITE):
            targets = []  # the ids named in the parameters
        out = bytearray()
        if i == P.PING:
            for ident in targets:
                self._heard(ident, t)
                s = ours[ident]
                out += self._status(ident, 0, bytes([*s.mem[0:2], s.mem[6]]))
            return bytes(out)
        if i == P.READ and unicast and len(p) == 4:
            self._heard(pkt.ident, t)
            err, data = ours[pkt.ident].read(u16(p, 0), u16(p, 2))
            return self._status(pkt.ident, err, data) if self._replies(pkt.ident, i) else b""
        if i == P.WRITE and len(p) >= 2:
            for ident in targets:
                self._heard(ident, t)
                err = ours[ident].write(u16(p, 0), p[2:])
                if unicast and self._replies(ident, i):
                    out += self._status(ident, err)
            return bytes(out)
        if i == P.REBOOT and unicast:
            self._heard(pkt.ident, t)
            out += self._status(pkt.ident) if self._replies(pkt.ident, i) else b""
            ours[pkt.ident].reboot()
            self.robot.phi_dot[self.joint[pkt.ident]] = 0.0
            return bytes(out)
        if i == P.SYNC_READ and not unicast and len(p) >= 5:
            addr, n = u16(p, 0), u16(p, 2)
            for ident in p[4:]:
                if ident in ours:
                    self._heard(ident, t)
                    err, data = ours[ident].read(addr, n)
                    out += self._status(ident, err, data)
            return bytes(out)
        if i == P.SYNC_WRITE and not unicast and len(p) >= 4:
            addr, n = u16(p, 0), u16(p, 2)
            for k in range(4, len(p) - n, n + 1):
                ident = p[k]
                if ident in ours:
                    self._heard(ident, t)
                    ours[ident].write(addr, p[k + 1:k + 1 + n])
            return b""
        if i == P.BULK_READ and not unicast:
            for k in range(0, len(p) - 4, 5):
                ident = p[k]
                if ident in ours:
                    self._heard(ident, t)
                    err, data = ours[ident].read(u16(p, k + 1), u16(p, k + 3))
                    out += self._status(ident, err, data)
            return bytes(out)
        if i == P.BULK_WRITE and not unicast:
            k = 0
            while k + 5 <= len(p):
                ident, addr, n = p[k], u16(p, k + 1), u16(p, k + 3)
                if ident in ours:
                    self._heard(ident, t)
                    ours[ident].write(addr, p[k + 5:k + 5 + n])
                k += 5 + n
            return b""
        if unicast:  # not an instruction this servo knows, or malformed
            return self._status(pkt.ident, P.ERR_INSTRUCTION)
        return b""

    def _heard(self, ident: int, t: float) -> None:
        self.servos[ident].last_heard = t

    # ------------------------------------------------------------------ the servos move
    def advance(self, t: float) -> None:
        """Run the dynamics and the bus watchdogs up to time ``t``: whole control periods, in
        one batch up to the next watchdog deadline (a late call catches up, never falls behind)."""
        if self.t is None:
            self.t = t
            return
        n = int((t - self.t) / self.period + 1e-9)
        while n > 0:
            m = n
            for s in self.servos.values():
                wd = s.get(X.BUS_WATCHDOG)
                if wd > 0 and s.last_heard is not None:
                    due = s.last_heard + wd * X.WATCHDOG_S
                    m = min(m, max(1, math.ceil((due - self.t) / self.period - 1e-9)))
            self._step(m)
            self.t += m * self.period
            n -= m
            self._watchdogs(self.t)

    def _watchdogs(self, t: float) -> None:
        for ident, s in self.servos.items():
            wd = s.get(X.BUS_WATCHDOG)
            if (wd > 0 and s.last_heard is not None
                    and t - s.last_heard > wd * X.WATCHDOG_S - 1e-9):
                s.trip_watchdog(t)
                if self.on_trip is not None:
                    self.on_trip(ident, t)

    def _step(self, periods: int) -> None:
        r = self.robot
        cmd = list(r.phi)
        hold = {}
        for ident, s in self.servos.items():
            j = self.joint[ident]
            if s.torque_on:
                cmd[j] = s.goal_angle()
            else:
                hold[j] = r.phi[j]
        r.simulate([cmd] * periods, [[0.0] * 4] * periods)
        for j, angle in hold.items():  # torque off: the geared servo stays where it stands
            r.phi[j], r.phi_dot[j] = angle, 0.0
        tau = r.controller.torque(cmd, [0.0] * 4, r.phi, r.phi_dot)
        for ident, s in self.servos.items():
            j = self.joint[ident]
            amps = tau[j] / TORQUE_PER_AMP if s.torque_on else 0.0
            s.set_present(r.phi[j], r.phi_dot[j], amps)

    # ------------------------------------------------------------------ faults
    def fail(self, ident: int, fault: str) -> None:
        self.servos[ident].raise_hardware_error(FAULTS[fault])


class PtyXM540Bus:
    """An ``XM540Bus`` on the wall clock with the host side on a pty (opened like a U2D2)."""

    def __init__(self, bus: XM540Bus, out=sys.stdout) -> None:
        self.bus = bus
        self.out = out
        self.master, self.slave, self.path = open_raw_pty()
        self.running = True
        bus.on_trip = lambda ident, t: self._say(
            f"watchdog {ident} {t:.4f} heard {bus.servos[ident].last_heard:.4f}")

    def _say(self, line: str) -> None:
        try:
            self.out.write(line + "\n")
            self.out.flush()
        except (BrokenPipeError, ValueError):  # nobody listens any more: go on serving
            pass

    def control(self, line: str) -> None:
        words = line.split()
        if not words:
            return
        try:
            cmd, ident = words[0], int(words[1]) if len(words) > 1 else None
            if cmd == "quit":
                self.running = False
            elif ident not in self.bus.servos:
                raise ValueError(f"no servo {words[1:2]}")
            elif cmd == "drop":
                self.bus.drop.add(ident)
            elif cmd == "corrupt":
                self.bus.corrupt.add(ident)
            elif cmd == "fail":
                self.bus.fail(ident, words[2])
            elif cmd == "state":
                s = self.bus.servos[ident]
                self._say(f"state {ident} angle={s.present_angle():.6f} "
                          f"velocity={s.get(X.PRESENT_VELOCITY) * X.RAD_S_PER_VELOCITY:.6f} "
                          f"torque={int(s.torque_on)} watchdog={s.get(X.BUS_WATCHDOG)} "
                          f"hardware_error={s.hardware_error}")
                return
            else:
                raise ValueError(f"unknown command {cmd!r}")
        except (ValueError, IndexError, KeyError) as exc:
            self._say(f"error {exc}")
            return
        self._say("ok")

    def serve(self, stdin=sys.stdin) -> None:
        """Serve until ``quit``. Bytes found on a wake-up came after the previous one: the
        servos move to then and count the host as heard now (a servo's MCU is never
        descheduled, this process is, and its lateness must not trip a watchdog the host kept
        fed)."""
        self._say(f"pty {self.path}")
        polled = time.monotonic()
        while self.running:
            inputs = [self.master] if stdin is None else [self.master, stdin]
            ready, _, _ = select.select(inputs, [], [], self.bus.period / 2)
            now = time.monotonic()
            if self.master in ready:
                try:
                    data = os.read(self.master, 4096)
                except OSError:
                    data = b""
                reply = self.bus.handle(data, now, polled)
                if reply:
                    try:
                        os.write(self.master, reply)
                    except OSError:
                        pass
            self.bus.advance(now)
            polled = now
            if stdin is not None and stdin in ready:
                line = stdin.readline()
                if line:
                    self.control(line)
                else:  # whoever started it is gone: so are the servos (no orphans)
                    self.running = False
        os.close(self.master)
        os.close(self.slave)


def _u16(p: bytes, k: int) -> int:
    return p[k] | p[k + 1] << 8


def main(argv=None) -> None:
    """Serve the DYNAMIXEL buses of a rig file's ``[[robot.bus]]`` tables (the ``n``-th)."""
    from batak.teleop.actuators.config import rig_and_bus_from_argv

    rig, cfg = rig_and_bus_from_argv(argv, __doc__.splitlines()[0])
    servos = {a.id: a.joint for a in cfg.actuators}
    PtyXM540Bus(XM540Bus(rig, servos)).serve()


if __name__ == "__main__":
    main()
