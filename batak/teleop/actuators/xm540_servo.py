"""One emulated XM540-W270: its control table and the rules of reading and writing it.

What a real servo refuses, this one refuses with the same error number: read-only entries and
the EEPROM area with torque on (access error), a goal position outside the position limits in
position mode (data limit error), goal writes after a bus watchdog trip until the watchdog is
written 0 (data range error), torque on with a hardware error latched (result fail). Indirect
data 1-28 mirror the bytes their indirect addresses name. A hardware error in the Shutdown mask
turns torque off; every status packet then carries the alert bit. Motion is the bus's business
(``xm540_emulator``): it reads ``goal_angle``/``torque_on`` and writes ``set_present``.
"""

from __future__ import annotations

from batak.teleop.actuators import dxl_packets as P
from batak.teleop.actuators import xm540_table as X

_READ_ONLY = ((0, 7), (69, 71), (120, 168))
_GOALS = (X.GOAL_CURRENT, X.GOAL_VELOCITY, X.GOAL_POSITION)

_DEFAULTS = {
    X.MODEL_NUMBER: X.MODEL_XM540_W270, X.FIRMWARE_VERSION: 46, X.BAUD_RATE: 1,
    X.RETURN_DELAY_TIME: 250, X.OPERATING_MODE: 3, X.TEMPERATURE_LIMIT: 80,
    X.CURRENT_LIMIT: 2047, X.VELOCITY_LIMIT: 128, X.MAX_POSITION_LIMIT: 4095,
    X.MIN_POSITION_LIMIT: 0, X.SHUTDOWN: 0x34, X.STATUS_RETURN_LEVEL: 2,
    X.POSITION_P_GAIN: 800, X.PRESENT_INPUT_VOLTAGE: 120, X.PRESENT_TEMPERATURE: 35,
    (13, 1, False): 2, (32, 2, False): 160, (34, 2, False): 95, (36, 2, False): 885,
    (24, 4, False): 10, (76, 2, False): 1920, (78, 2, False): 100,
}


class XM540:
    """The servo at ``ident`` (control table in ``mem``), at rest at ``angle`` rad."""

    def __init__(self, ident: int, angle: float = 0.0) -> None:
        self.ident = ident
        self.mem = bytearray(X.TABLE_SIZE)
        for entry, v in _DEFAULTS.items():
            self.put(entry, v)
        self.put(X.ID, ident)
        self.set_present(angle, 0.0, 0.0)
        self.put(X.GOAL_POSITION, self.get(X.PRESENT_POSITION))
        self.watchdog_tripped_at: float | None = None
        self.last_heard = None  # time of the last instruction packet that included this servo

    # ------------------------------------------------------------------ raw table access
    def get(self, entry) -> int:
        addr, size, sign = entry
        v = int.from_bytes(self.mem[addr:addr + size], "little")
        return X.signed(v, size) if sign else v

    def put(self, entry, value: int) -> None:
        addr, size, _ = entry
        self.mem[addr:addr + size] = (int(value) & ((1 << 8 * size) - 1)).to_bytes(size, "little")

    def _map(self, addr: int) -> int:
        """An address, with indirect data resolved to the address it mirrors."""
        k = addr - X.INDIRECT_DATA_1
        if 0 <= k < X.INDIRECT_COUNT:
            a = X.INDIRECT_ADDRESS_1 + 2 * k
            return self.mem[a] | self.mem[a + 1] << 8
        return addr

    @property
    def torque_on(self) -> bool:
        return self.mem[X.TORQUE_ENABLE[0]] == 1

    @property
    def hardware_error(self) -> int:
        return self.mem[X.HARDWARE_ERROR_STATUS[0]]

    def error_byte(self, number: int = 0) -> int:
        return number | (P.ALERT if self.hardware_error else 0)

    def goal_angle(self) -> float:
        return X.from_counts(self.get(X.GOAL_POSITION) - self.get(X.HOMING_OFFSET))

    # ------------------------------------------------------------------ the instructions
    def read(self, addr: int, n: int) -> tuple[int, bytes]:
        if addr < 0 or n < 0 or addr + n > X.TABLE_SIZE:
            return P.ERR_ACCESS, b""
        out = bytes(self.mem[self._map(a)] if self._map(a) < X.TABLE_SIZE else 0
                    for a in range(addr, addr + n))
        return 0, out

    def write(self, addr: int, data: bytes) -> int:
        """Write ``data`` at ``addr``; the error number (0: done). Nothing is written on error."""
        if addr < 0 or addr + len(data) > X.TABLE_SIZE:
            return P.ERR_ACCESS
        targets = [self._map(a) for a in range(addr, addr + len(data))]
        for a in targets:
            if a >= X.TABLE_SIZE or any(lo <= a < hi for lo, hi in _READ_ONLY):
                return P.ERR_ACCESS
            if a < X.EEPROM_END and self.torque_on:
                return P.ERR_ACCESS
        trial = bytearray(self.mem)
        for a, b in zip(targets, data, strict=True):
            trial[a] = b
        err = self._check(trial, set(targets))
        if err:
            return err
        if self.watchdog_tripped_at is not None and trial[X.BUS_WATCHDOG[0]] == 0:
            self.watchdog_tripped_at = None  # writing 0 clears the trip
        self.mem[:] = trial
        return 0

    def _check(self, trial: bytearray, touched: set[int]) -> int:
        def val(entry):
            a, size, sign = entry
            v = int.from_bytes(trial[a:a + size], "little")
            return X.signed(v, size) if sign else v

        def hit(entry):
            return any(entry[0] <= a < entry[0] + entry[1] for a in touched)

        if any(hit(g) for g in _GOALS) and self.watchdog_tripped_at is not None:
            return P.ERR_DATA_RANGE
        if hit(X.TORQUE_ENABLE):
            if val(X.TORQUE_ENABLE) > 1:
                return P.ERR_DATA_RANGE
            if val(X.TORQUE_ENABLE) == 1 and self.hardware_error:
                return P.ERR_RESULT_FAIL
        if hit(X.OPERATING_MODE) and val(X.OPERATING_MODE) not in X.OPERATING_MODES.values():
            return P.ERR_DATA_RANGE
        if hit(X.BUS_WATCHDOG) and not 0 <= val(X.BUS_WATCHDOG) <= 127:
            return P.ERR_DATA_RANGE
        if hit(X.GOAL_POSITION) and val(X.OPERATING_MODE) == X.OPERATING_MODES["position"]:
            if not val(X.MIN_POSITION_LIMIT) <= val(X.GOAL_POSITION) <= val(
                    X.MAX_POSITION_LIMIT):
                return P.ERR_DATA_LIMIT
        if hit(X.CURRENT_LIMIT) and val(X.CURRENT_LIMIT) > 2047:
            return P.ERR_DATA_RANGE
        return 0

    # ------------------------------------------------------------------ what the bus drives
    def set_present(self, angle: float, velocity: float, current_a: float) -> None:
        self.put(X.PRESENT_POSITION, X.to_counts(angle) + self.get(X.HOMING_OFFSET))
        self.put(X.PRESENT_VELOCITY, round(velocity / X.RAD_S_PER_VELOCITY))
        self.put(X.PRESENT_CURRENT, round(current_a / X.AMPS_PER_CURRENT))
        self.put(X.MOVING, int(abs(velocity) > 10 * X.RAD_S_PER_VELOCITY))

    def present_angle(self) -> float:
        return X.from_counts(self.get(X.PRESENT_POSITION) - self.get(X.HOMING_OFFSET))

    def raise_hardware_error(self, bits: int) -> None:
        """A fault of the servo itself (overload, overheating ...), latched until reboot."""
        self.mem[X.HARDWARE_ERROR_STATUS[0]] |= bits
        if bits & X.HW_OVERHEATING:
            self.put(X.PRESENT_TEMPERATURE, self.get(X.TEMPERATURE_LIMIT) + 1)
        if bits & self.get(X.SHUTDOWN):
            self.put(X.TORQUE_ENABLE, 0)

    def trip_watchdog(self, t: float) -> None:
        """Bus watchdog expired: hold where it is, refuse goals until the watchdog is cleared."""
        self.watchdog_tripped_at = t
        self.put(X.BUS_WATCHDOG, -1)
        self.put(X.GOAL_POSITION, self.get(X.PRESENT_POSITION))

    def reboot(self) -> None:
        angle = self.present_angle()
        eeprom = bytes(self.mem[:X.EEPROM_END])
        self.__init__(self.ident, angle)
        self.mem[:X.EEPROM_END] = eeprom
        self.set_present(angle, 0.0, 0.0)
        self.put(X.GOAL_POSITION, self.get(X.PRESENT_POSITION))
