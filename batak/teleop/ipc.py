"""The loop in its own process, and the local IPC the engine uses to talk to it.

Database writes and console rendering happen in the engine's process, so they can never stall the
1 kHz loop. Transport: ``multiprocessing`` (spawn context) with two channels:

* engine -> loop, a one-way Pipe polled by the loop every ``POLL_TICKS`` ticks. Messages are
  tuples: ``("mapping", name)`` (switch, bumpless), ``("estop", reason)``, ``("reset_estop",)``,
  ``("health",)``, ``("stop",)``.
* loop -> engine, a bounded Queue written with ``put_nowait`` (a slow engine costs dropped
  batches, counted in health, never a late tick): ``("ready", health)``,
  ``("samples", SAMPLE_DTYPE array)`` about every ``FLUSH_TICKS`` ticks, ``("events", [dict])``
  for safety events, ``("health", dict)`` on request, ``("ticks", dict)`` before ``stopped``
  when the spec records ticks (each tick's start and robot link time, for the benchmark),
  ``("stopped", health)``, ``("error", text)``.

Real time: the child asks for the measures of ``batak.teleop.realtime`` before ``ready``, so the
queue's feeder thread, started by that first put, inherits the loop thread's policy and CPU: it
holds the GIL only for a pickle at a time, and no ordinary process can preempt it while it
holds the GIL the loop needs (a priority inversion). The GC is off while the loop runs.

Health: ticks, overruns, dropped batches, e-stop state, active mapping, blend state, safety
counts, loop time, and ``realtime``: ``batak.teleop.realtime.report``'s one line (what the
loop process got of SCHED_FIFO, mlockall, its CPU and no GC, and why not). The mapping names
are the only thing the engine sends; which one is active stays the (blinded) engine's business.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import queue
import signal
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass

import numpy as np

from batak.clock import WallClock
from batak.errors import TeleopError
from batak.teleop import realtime

POLL_TICKS = 5
FLUSH_TICKS = 50


@dataclass(frozen=True)
class LoopSpec:
    """Everything the child needs, picklable. ``source``: "sim" | "replay:<file.npy>" |
    "serial:<url>"; ``robot``: "sim" | "serial:<url>" | "rig" (the actuator buses of the rig
    file's ``[[robot.bus]]`` tables, ``batak.teleop.actuators``); ``human``: (L1, upper,
    forearm) or None.
    ``held``: the safety layer is latched in its e-stop hold from the first tick, so the
    robot keeps its pose until ``reset_estop`` (the e-stop's own release) lets it go. An
    e-stop sent after ``start`` would come too late: the loop runs from the moment the child
    is up, and the limits would engage on its first strokes before the e-stop is read.
    ``realtime``: one of ``realtime.MODES`` ("off" for none of the measures: the baseline).
    ``record_ticks``: send each tick's time and robot link time at the end (benchmarks; a
    buffer of max_s * rate entries)."""

    mapping: str = "joint"
    rig_path: str | None = None
    source: str = "sim"
    robot: str = "sim"
    human: tuple[float, float, float] | None = None
    max_s: float = 3600.0
    held: bool = False
    realtime: str = "fifo"
    record_ticks: bool = False


HELD_REASON = "held from the first tick until released"


@contextmanager
def sigint_ignored() -> Iterator[None]:
    """Processes started inside inherit SIGINT ignored (Python keeps an ignored SIGINT).
    Ctrl-C at the terminal reaches the whole process group; the engine, not its children,
    decides what it means (the console's pause, a benchmark's clean stop) and stops them."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    saved = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, saved)


class TimedLink:
    """A robot link that times itself: per tick, the wall time spent in ``send`` and in the
    ``read`` calls before it (the bus time of an actuator link; the physics of the simulated
    robot), into a buffer allocated up front (a ring when the run is longer)."""

    def __init__(self, link, size: int) -> None:
        self.link = link
        self.times = np.zeros(max(1, size))
        self.n = 0
        self._pending = 0.0

    def send(self, t, theta_cmd, theta_dot_cmd) -> None:
        a = time.perf_counter()
        self.link.send(t, theta_cmd, theta_dot_cmd)
        self.times[self.n % len(self.times)] = self._pending + time.perf_counter() - a
        self.n += 1
        self._pending = 0.0

    def read(self, t):
        a = time.perf_counter()
        out = self.link.read(t)
        self._pending += time.perf_counter() - a
        return out

    def recorded(self) -> np.ndarray:
        if self.n <= len(self.times):
            return self.times[: self.n].copy()
        i = self.n % len(self.times)
        return np.concatenate([self.times[i:], self.times[:i]])


def _make_source(spec: LoopSpec, rig, human):
    from batak.teleop.sources import ReplaySource, SerialLinkageSource, SimulatedPilot, open_port

    kind, _, arg = spec.source.partition(":")
    if kind == "sim":
        c = rig.human_targets.centres()
        seq = [c["TM"], c["BL"], c["TR"], c["BM"], c["TL"], c["BR"], c["TM"]]
        return SimulatedPilot(human, seq, [0.6] * (len(seq) - 1), rate_hz=rig.loop.rate_hz,
                              hold_s=0.3, t0=time.perf_counter(), repeat=True)
    if kind == "replay":
        return ReplaySource.from_samples(np.load(arg), t0=time.perf_counter())
    if kind == "serial":
        return SerialLinkageSource(open_port(arg), rig.linkage)
    raise TeleopError(
        f"unknown source {spec.source!r}; allowed: sim, replay:<file.npy>, serial:<url>")


def _child_main(spec: LoopSpec, cmd_conn, out_q) -> None:
    from batak.teleop.arm import ArmGeometry
    from batak.teleop.chain import build_loop, build_robot
    from batak.teleop.loop import samples_to_array
    from batak.teleop.mappings import make_mapping
    from batak.teleop.rig import load_rig
    from batak.teleop.sources import SerialRobotLink, open_port

    dropped = [0]

    def put(msg) -> None:
        try:
            out_q.put_nowait(msg)
        except queue.Full:
            dropped[0] += 1

    actuators = None  # the ActuatorRobot, when the robot is the rig's buses
    try:
        rig = load_rig(spec.rig_path)
        human = ArmGeometry(*spec.human) if spec.human else rig.human
        source = _make_source(spec, rig, human)
        if spec.robot.startswith("serial:"):
            robot = SerialRobotLink(open_port(spec.robot.partition(":")[2]))
        elif spec.robot == "sim":
            robot = build_robot(rig)
        elif spec.robot == "rig":
            from batak.teleop.actuators import open_robot

            robot = actuators = open_robot(rig)
        else:
            raise TeleopError(f"unknown robot {spec.robot!r}; allowed: sim, serial:<url>, rig")
        steps = int(spec.max_s * rig.loop.rate_hz)
        robot = TimedLink(robot, steps if spec.record_ticks else 1024)
        clock = WallClock()
        samples: list = []
        loop = build_loop(rig, spec.mapping, source, clock, human=human, robot=robot,
                          sink=samples.append)
        if spec.held:
            loop.start()  # aligns the safety layer with the robot's pose, which clears a latch
            loop.estop(HELD_REASON)
        loop.warm()  # the tick's compiled code loaded before memory is locked
        request = realtime.plan(spec.realtime, frozenset(os.sched_getaffinity(0)))
        rt_line = realtime.report(realtime.apply(request))
    except Exception as exc:  # report, do not hang the engine waiting for "ready"
        if actuators is not None:
            actuators.close()
        put(("error", f"{type(exc).__name__}: {exc}"))
        return

    def notices() -> list[dict]:
        """What the actuator link did with torque, and why, as study-log events."""
        if actuators is None or not actuators.notices:
            return []
        out = [{"t": clock.now(), "kind": "actuators", "joints": (), "reason": n}
               for n in actuators.notices]
        actuators.notices.clear()
        return out

    def health() -> dict:
        return {
            "ticks": loop.ticks, "overruns": loop.overruns, "dropped": dropped[0],
            "estopped": loop.safety.estopped, "mapping": loop.mapping.name,
            "blending": loop.blending, "safety_counts": dict(loop.safety.counts), "t": clock.now(),
            "realtime": rt_line,
        }

    state = {"n": 0}

    def between() -> None:
        state["n"] += 1
        n = state["n"]
        if n % POLL_TICKS == 0:
            while cmd_conn.poll():
                msg = cmd_conn.recv()
                kind = msg[0]
                if kind == "mapping":
                    loop.set_mapping(make_mapping(msg[1], human, rig.robot))
                elif kind == "estop":
                    loop.estop(msg[1] if len(msg) > 1 else "engine e-stop")
                    if actuators is not None:
                        actuators.estop(msg[1] if len(msg) > 1 else "engine e-stop")
                elif kind == "reset_estop":
                    loop.reset_estop()
                    if actuators is not None:
                        actuators.release()
                elif kind == "health":
                    put(("health", health()))
                elif kind == "stop":
                    loop.request_stop()
        if n % FLUSH_TICKS == 0:
            if samples:
                put(("samples", samples_to_array(samples)))
                samples.clear()
            events = loop.drain_events()
            if events or (actuators is not None and actuators.notices):
                put(("events", [asdict(e) for e in events] + notices()))

    put(("ready", health()))
    try:
        with realtime.gc_paused(request.gc_off):
            loop.run(steps, record_ticks=spec.record_ticks, between=between)
    except Exception as exc:
        put(("error", f"{type(exc).__name__}: {exc}"))
    finally:
        if actuators is not None:  # torque off on every way out, and say so
            actuators.close()
            put(("events", notices()))
    if samples:
        put(("samples", samples_to_array(samples)))
    if spec.record_ticks:
        try:  # the loop is over: this one may wait for room rather than be dropped
            out_q.put(("ticks", {"tick_times": loop.tick_times, "link_s": robot.recorded(),
                                 "T": loop.T}), timeout=5.0)
        except queue.Full:
            dropped[0] += 1
    put(("stopped", health()))


class TeleopProcess:
    """Engine-side handle of the loop process."""

    def __init__(self, spec: LoopSpec, queue_size: int = 256) -> None:
        ctx = mp.get_context("spawn")
        self._cmd_recv, self._cmd_send = ctx.Pipe(duplex=False)
        self._out = ctx.Queue(maxsize=queue_size)
        self._proc = ctx.Process(target=_child_main, args=(spec, self._cmd_recv, self._out),
                                 daemon=True)
        self._samples: list[np.ndarray] = []
        self._events: list[dict] = []
        self._health: dict | None = None
        self.stopped_health: dict | None = None
        self.failed: str | None = None  # the loop's error (an actuator fault ...), once it came
        self.emulated = None  # an emulated rig the caller started for it: closed after it
        self.ticks: dict | None = None
        self.realtime: str | None = None  # the loop's one line of real-time measures

    def start(self, timeout: float = 20.0) -> dict:
        with sigint_ignored():
            self._proc.start()
        msg = self._wait({"ready", "error"}, timeout)
        if msg[0] == "error":
            raise TeleopError(f"teleop loop failed to start: {msg[1]}")
        self.realtime = msg[1].get("realtime")
        return msg[1]

    def _handle(self, msg) -> None:
        kind = msg[0]
        if kind == "samples":
            self._samples.append(msg[1])
        elif kind == "events":
            self._events.extend(msg[1])
        elif kind == "health":
            self._health = msg[1]
        elif kind == "stopped":
            self.stopped_health = msg[1]
        elif kind == "error":
            self.failed = msg[1]
        elif kind == "ticks":
            self.ticks = msg[1]

    def _wait(self, kinds: set, timeout: float):
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TeleopError(
                    f"teleop loop did not answer with {sorted(kinds)} within {timeout} s")
            try:
                msg = self._out.get(timeout=min(left, 0.1))
            except queue.Empty:
                if not self._proc.is_alive() and self._out.empty():
                    raise TeleopError("teleop loop process exited") from None
                continue
            self._handle(msg)
            if msg[0] in kinds:
                return msg
            if msg[0] == "error":
                raise TeleopError(f"teleop loop error: {msg[1]}")

    def wait_stopped(self, timeout: float) -> dict:
        """Wait for the loop to end by itself (``max_s``) and return its final health."""
        return self._wait({"stopped"}, timeout)[1]

    def pump(self) -> None:
        """Collect whatever the loop has sent."""
        while True:
            try:
                self._handle(self._out.get_nowait())
            except queue.Empty:
                return

    def set_mapping(self, name: str) -> None:
        self._cmd_send.send(("mapping", name))

    def estop(self, reason: str = "engine e-stop") -> None:
        self._cmd_send.send(("estop", reason))

    def reset_estop(self) -> None:
        self._cmd_send.send(("reset_estop",))

    def health(self, timeout: float = 5.0) -> dict:
        """The loop's health; once it has failed, its last health with ``failed`` (the
        reason), so that whoever polls it can stop the session in order."""
        if self.failed is None:
            self._cmd_send.send(("health",))
            try:
                return self._wait({"health"}, timeout)[1]
            except TeleopError:
                if self.failed is None:
                    raise
        return dict(self.stopped_health or self._health or {}, failed=self.failed)

    def samples(self) -> np.ndarray | None:
        """All samples received so far (SAMPLE_DTYPE), drained."""
        self.pump()
        if not self._samples:
            return None
        out = np.concatenate(self._samples)
        self._samples = []
        return out

    def events(self) -> list[dict]:
        self.pump()
        out, self._events = self._events, []
        return out

    def stop(self, timeout: float = 10.0) -> dict | None:
        if self._proc.is_alive():
            self._cmd_send.send(("stop",))
            try:
                self._wait({"stopped"}, timeout)
            except TeleopError:
                pass
        self._proc.join(timeout)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(1.0)
        return self.stopped_health
