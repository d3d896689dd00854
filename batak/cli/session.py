"""``batak run``, ``batak resume``, ``batak calibrate``: a subject's session at the rig."""

from __future__ import annotations

import getpass
import signal
import sys
from typing import Annotated

import typer

from batak.cli.common import DB_HELP, console, err_console, open_db
from batak.errors import ConfigError, EngineError, SessionStopped, StoreError, TeleopError

SECTION_HELP = "Section: human or robot."
BOARD_HELP = "Board serial port or pyserial URL, or 'virtual' for the virtual board."


def _arm_length(store, subject: str, section: str) -> float:
    subj = {s.code: s for s in store.subjects()}.get(subject)
    if subj is None:
        raise StoreError(f"unknown subject {subject!r}: add it with 'batak subject add'")
    if section == "human":
        return subj.upper_arm_m + subj.forearm_m
    from batak.teleop.rig import load_rig

    robot = load_rig().robot
    return robot.length


TELEOP_HELP = ("Teleop loop: 'none' (no end-effector tracking), 'sim' (a simulated pilot and "
               "robot), or 'source=serial:URL,robot=serial:URL' for the rig's linkage and robot; "
               "robot=RIG.toml drives the actuator buses of that rig file, "
               "robot=emulated:RIG.toml the same through emulated actuators.")


def _teleop(spec: str, store, subject: str, section: str):
    """Start the teleop loop in its own process; in the robot section held (e-stopped) from
    its first tick until the mapping switch releases it as an operator's e-stop is released."""
    if spec == "none":
        return None
    from batak.teleop.ipc import LoopSpec, TeleopProcess

    opts = {"source": "sim", "robot": "sim"}
    if spec != "sim":
        for item in spec.split(","):
            key, sep, value = item.partition("=")
            if not sep or key not in opts:
                raise ConfigError(f"--teleop {spec!r}: expected none, sim, or "
                                  "source=...,robot=... (source: sim|replay:F|serial:URL; "
                                  "robot: sim|serial:URL|RIG.toml|emulated:RIG.toml)")
            opts[key] = value
    from batak.teleop.actuators.emulate import robot_link

    robot, rig_path, emulated = robot_link(opts["robot"])  # a rig's actuators, maybe emulated
    subj = {x.code: x for x in store.subjects()}[subject]
    proc = TeleopProcess(LoopSpec(source=opts["source"], robot=robot, rig_path=rig_path,
                                  human=(subj.l1_m, subj.upper_arm_m, subj.forearm_m),
                                  held=section == "robot"))
    proc.emulated = emulated  # closed after the loop stops
    try:
        proc.start()
    except Exception:
        if emulated is not None:
            emulated.close()
        raise
    console.print(proc.realtime)  # what the loop got of SCHED_FIFO, mlockall, ..., and why not
    return proc


class _Signals:
    """SIGTERM and SIGHUP stop the session open (resumable), after the runner's current
    step; SIGINT (Ctrl-C) goes to the console, which pauses and asks. Handlers only set
    flags: the session loop looks at them between steps."""

    STOP = (signal.SIGTERM, signal.SIGHUP)

    def __init__(self, on_interrupt) -> None:
        self.stop: int | None = None
        self.on_interrupt = on_interrupt
        self._saved: dict = {}

    def _stop(self, signum, _frame) -> None:
        self.stop = signum

    def _interrupt(self, _signum, _frame) -> None:
        self.on_interrupt()

    def __enter__(self) -> _Signals:
        for sig in self.STOP:
            self._saved[sig] = signal.signal(sig, self._stop)
        self._saved[signal.SIGINT] = signal.signal(signal.SIGINT, self._interrupt)
        return self

    def __exit__(self, *exc) -> None:
        for sig, handler in self._saved.items():
            signal.signal(sig, handler)


def _need_terminal() -> None:
    """A session needs its operator at a terminal: refuse at once without one."""
    if not sys.stdin.isatty():
        raise ConfigError("standard input is not a terminal: a session needs its operator "
                          "at the console (keys Enter, c, p, r, e, a); run it from a terminal "
                          "(simulated subjects without one: 'batak demo')")


def _check_resumable(store, subject: str, section: str) -> None:
    """``resume`` with nothing open: say what became of the last session and what to do."""
    from batak.cli.study import stopped_at

    mine = [s for s in store.sessions(subject) if s.section == section]
    if not mine:
        raise EngineError(f"subject {subject} has no open {section} session to resume")
    if any(s.status is None for s in mine):
        return
    last = mine[-1]
    if last.status == "complete":
        raise EngineError(f"subject {subject} has completed the {section} section; "
                          "there is nothing to resume")
    raise EngineError(f"session {last.id} of subject {subject} ({section}) was {last.status} "
                      f"at {stopped_at(store, last.id)} on {last.ended_at[:19]}; it cannot be "
                      f"resumed: 'batak run --subject {subject} --section {section}' starts a "
                      "new session from trial 1 (the aborted one stays in the data)")


def _session(subject: str, section: str, board: str, db: str | None, operator: str | None,
             realtime: bool, resume: bool, calibrate_only: bool, show: bool,
             teleop: str = "none") -> None:
    from batak.store.lease import SessionLease

    if section not in ("human", "robot"):
        raise ConfigError(f"--section is {section!r}; allowed: human, robot")
    store = open_db(db)
    length = _arm_length(store, subject, section)
    if resume:
        _check_resumable(store, subject, section)
    if board == "virtual" and not realtime:
        raise ConfigError("--board virtual needs --realtime (rehearsal at the keyboard); "
                          "simulated subjects run with 'batak demo'")
    if show:
        _need_terminal()
    lease = SessionLease(store, subject, section)
    lease.acquire()  # before anything is written: a second host is refused here
    try:
        sid, status, signum = _held_session(store, lease, subject, section, board, operator,
                                            resume, calibrate_only, show, teleop, length)
    finally:
        lease.release()
    if signum is not None:
        name = signal.Signals(signum).name
        raise SessionStopped(f"{name}: session {sid} stopped, the trial in progress kept as "
                             f"interrupted; 'batak resume --subject {subject} --section "
                             f"{section}' goes on from the next trial", signum)
    console.print(f"Session {sid}: {status}. Data in {store.where}.")
    if status == "aborted":
        from batak.cli.study import stopped_at

        err_console.print(f"aborted by the operator at {stopped_at(store, sid)}; "
                          "'batak status' shows the options")
        raise typer.Exit(1)


def _held_session(store, lease, subject, section, board, operator, resume, calibrate_only,
                  show, teleop, length):
    """The session proper, while this host holds the subject's lease."""
    from batak.board.check import board_client
    from batak.clock import WallClock
    from batak.engine.runner import SessionRunner
    from batak.engine.study import open_or_resume

    clock = WallClock()
    client, vboard = board_client(board, clock)
    press = None
    if vboard is not None:
        def press(i: int) -> None:
            vboard.press(i, vboard.board_us(clock.now()) + 1000)

    hello = client.connect()
    proc = _teleop(teleop, store, subject, section)
    effector = writer = sid = None
    signum = None
    try:
        sid, engine = open_or_resume(
            store, subject, section, operator or getpass.getuser(),
            f"board={board} teleop={teleop}", length, resume=resume,
            firmware=f"{hello.fw_major}.{hello.fw_minor}.{hello.fw_patch}",
            board_id=f"{hello.board_id:08x}", boot_count=hello.boot_count,
            track_home=proc is not None and teleop != "sim")
        if proc is not None:
            store.add_event(sid, "teleop_realtime", {"report": proc.realtime})
        est = client.sync(n=10, spacing_s=0.02)
        store.add_clock_sync(sid, est.offset_us, est.drift_ppm, est.residual_us,
                             est.rtt_us_min)
        from batak.cli.console import LiveConsole

        kw = {}
        if proc is not None:
            from batak.store import SampleWriter
            from batak.teleop.effector import LoopEffector

            effector = LoopEffector(proc, section)
            writer = SampleWriter(store, sid, clock=client.clock)

            def switch(sealed) -> None:
                proc.set_mapping(sealed.unseal())
                proc.reset_estop()

            kw = {"effector": effector, "sample_writer": writer, "switch_mapping": switch,
                  "robot_stop": lambda on: proc.estop("operator e-stop") if on
                  else proc.reset_estop()}
        live = LiveConsole(engine.plan, client, engine=engine, console=console, press=press,
                           keyboard=show, health=effector.health if effector else None)
        runner = SessionRunner(engine, client, store, sid, live, on_action=live.observe,
                               lease=lease, **kw)
        signals = _Signals(live.ctrl_c)

        def stop(e) -> bool:
            return (signals.stop is not None or (calibrate_only and e.state.calibrated)
                    or (proc is not None and proc.failed is not None))

        try:
            with live, signals:
                status = runner.run(stop_when=stop)
                if signals.stop is not None:
                    signum = signals.stop
                    runner.leave_open("interrupted")
                elif proc is not None and proc.failed is not None:  # an actuator fault ...
                    runner.leave_open(f"teleop loop stopped: {proc.failed}")
        except KeyboardInterrupt:  # before the console took Ctrl-C over
            runner.interrupt()
            status = "aborted"
    finally:
        if writer is not None:
            report = writer.close()
            if report.dropped:
                err_console.print(f"{report.dropped} samples could not be written", style="red")
        if proc is not None:
            proc.stop()
            for ev in proc.events():  # what the actuators did last: torque off, and why
                if ev["kind"] == "actuators":
                    console.print(ev["reason"])
                    if sid is not None:
                        store.add_event(sid, "safety", ev)
            if proc.emulated is not None:
                proc.emulated.close()
        client.close()
    if proc is not None and proc.failed is not None:
        raise TeleopError(f"teleop loop stopped: {proc.failed}; session {sid} left open, the "
                          f"trial in progress ended incomplete: once the cause is fixed, 'batak "
                          f"resume --subject {subject} --section {section}' goes on from there")
    return sid, status, signum


# The options every session command takes, declared once.
Subject = Annotated[str, typer.Option(help="Subject code.")]
Section = Annotated[str, typer.Option(help=SECTION_HELP)]
Board = Annotated[str, typer.Option(help=BOARD_HELP)]
Realtime = Annotated[bool, typer.Option(
    "--realtime", help="With --board virtual: rehearse in real time, keys 1-6 press targets.")]
Operator = Annotated[str | None, typer.Option(help="Operator name (default: the login name).")]
Teleop = Annotated[str, typer.Option(help=TELEOP_HELP)]
Db = Annotated[str | None, typer.Option("--db", help=DB_HELP, show_default=False)]


def run(subject: Subject, section: Section, board: Board = "virtual", realtime: Realtime = False,
        operator: Operator = None, teleop: Teleop = "none", db: Db = None) -> None:
    """Run a subject's section with the live operator console."""
    _session(subject, section, board, db, operator, realtime, resume=_calibrated_only(
        db, subject, section), calibrate_only=False, show=True, teleop=teleop)


def resume(subject: Subject, section: Section, board: Board = "virtual",
           realtime: Realtime = False, operator: Operator = None, teleop: Teleop = "none",
           db: Db = None) -> None:
    """Resume an interrupted session at its next trial (the interrupted one stays, incomplete)."""
    _session(subject, section, board, db, operator, realtime, resume=True,
             calibrate_only=False, show=True, teleop=teleop)


def calibrate(subject: Subject, section: Section, board: Board = "virtual",
              realtime: Realtime = False, operator: Operator = None, teleop: Teleop = "none",
              db: Db = None) -> None:
    """Open a session and run its instructions and calibration touches only; 'run' goes on."""
    _session(subject, section, board, db, operator, realtime, resume=False,
             calibrate_only=True, show=True, teleop=teleop)


def _calibrated_only(db, subject: str, section: str) -> bool:
    """True when the open session of this subject and section has calibrated but no trials."""
    store = open_db(db)
    open_ = [s for s in store.sessions(subject) if s.section == section and s.status is None]
    if not open_:
        return False
    progress = store.session_progress(open_[-1].id)
    return not any(t.ended or t.interrupted for p in progress.parts for t in p.tests)
