"""``batak run``, ``batak resume``, ``batak calibrate``: a subject's session at the rig."""

from __future__ import annotations

import getpass
from typing import Annotated

import typer

from batak.cli.common import DB_HELP, console, err_console, open_db
from batak.errors import ConfigError, StoreError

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
               "robot), or 'source=serial:URL,robot=serial:URL' for the rig's linkage and robot.")


def _teleop(spec: str, store, subject: str, section: str):
    """Start the teleop loop in its own process, held (e-stopped) until a mapping is chosen."""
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
                                  "robot: sim|serial:URL)")
            opts[key] = value
    subj = {x.code: x for x in store.subjects()}[subject]
    proc = TeleopProcess(LoopSpec(source=opts["source"], robot=opts["robot"],
                                  human=(subj.l1_m, subj.upper_arm_m, subj.forearm_m)))
    proc.start()
    if section == "robot":
        proc.estop("held until the session selects a mapping")
    return proc


def _session(subject: str, section: str, board: str, db: str | None, operator: str | None,
             realtime: bool, resume: bool, calibrate_only: bool, show: bool,
             teleop: str = "none") -> None:
    from batak.board.client import BoardClient
    from batak.clock import WallClock
    from batak.engine.runner import SessionRunner
    from batak.engine.study import open_or_resume

    if section not in ("human", "robot"):
        raise ConfigError(f"--section is {section!r}; allowed: human, robot")
    store = open_db(db)
    length = _arm_length(store, subject, section)
    press = None
    if board == "virtual":
        if not realtime:
            raise ConfigError("--board virtual needs --realtime (rehearsal at the keyboard); "
                              "simulated subjects run with 'batak demo'")
        from batak.board.virtual import BoardWorld, VirtualBoard, VirtualPort

        clock = WallClock()
        vboard = VirtualBoard(clock, BoardWorld())
        client = BoardClient(lambda: VirtualPort(vboard, clock), clock)

        def press(i: int) -> None:
            vboard.press(i, vboard.board_us(clock.now()) + 1000)

    else:
        client = BoardClient.for_url(board, WallClock())
    hello = client.connect()
    proc = _teleop(teleop, store, subject, section)
    effector = writer = None
    try:
        sid, engine = open_or_resume(
            store, subject, section, operator or getpass.getuser(),
            f"board={board} teleop={teleop}", length, resume=resume,
            firmware=f"{hello.fw_major}.{hello.fw_minor}.{hello.fw_patch}",
            board_id=f"{hello.board_id:08x}", boot_count=hello.boot_count,
            track_home=proc is not None and teleop != "sim")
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
        live = LiveConsole(engine.plan, client, console=console, press=press, keyboard=show,
                           health=effector.health if effector else None)
        runner = SessionRunner(engine, client, store, sid, live, on_action=live.observe, **kw)
        stop = (lambda e: e._calibrated) if calibrate_only else None
        try:
            with live:
                status = runner.run(stop_when=stop)
        except KeyboardInterrupt:
            runner.interrupt()
            status = "aborted"
    finally:
        if writer is not None:
            report = writer.close()
            if report.dropped:
                err_console.print(f"{report.dropped} samples could not be written", style="red")
        if proc is not None:
            proc.stop()
        client.close()
    console.print(f"Session {sid}: {status}. Data in {store.where}.")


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
