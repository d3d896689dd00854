"""The session runner: the thin edge between the engine and the world.

It carries the engine's actions out in order (board commands wait for their ACK,
records are committed by the store before the next action), feeds the engine
board events, end-effector positions, operator decisions and ticks, and logs
samples. The same runner drives a real session on the wall clock and a simulated
one on virtual time: only the clock, the board port and the sources differ.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from batak.board import messages as m
from batak.board.client import BoardClient, BoardReset, LinkDown
from batak.board.host import FramesLost, Received
from batak.engine import events as ev
from batak.engine.machine import ResumePoint, SessionEngine
from batak.store.store import Store

POLL_S = 0.02
"""Longest the runner waits for the board before it looks at the operator and sources
(a person at a console: keys must feel immediate)."""
POSITION_S = 0.005
"""How often the end-effector is read while the engine waits for it (home, calibration)."""
MIN_WAIT_S = 0.0005
SAMPLES_S = 0.0
"""How often samples are collected from the source (0: at every wake-up). The writer
commits in blocks of about a second, so collecting less often loses nothing a crash
would not lose anyway; a simulation collects once per second to spare the calls."""


class OperatorIO(Protocol):
    """The operator's side: a console, a script, or a simulated experimenter."""

    def prompt(self, text: str, wait: str | None, code: str | None) -> None: ...

    def decisions(self) -> list[ev.Operator]: ...


class EffectorSource(Protocol):
    """Where the striking end-effector is; and the samples logged since the last call."""

    def position(self, now: float) -> tuple[float, float, float] | None: ...

    def samples(self, now: float) -> np.ndarray | None: ...


@dataclass
class ScriptedOperator:
    """An operator who answers every prompt at once: acks, confirms what is asked."""

    log: list[str] = field(default_factory=list)
    _pending: list[ev.Operator] = field(default_factory=list)

    def prompt(self, text: str, wait: str | None, code: str | None) -> None:
        self.log.append(text)
        if wait == "ack":
            self._pending.append(ev.Operator("ack"))
        elif wait == "confirm":
            self._pending.append(ev.Operator("confirm", code))

    def decisions(self) -> list[ev.Operator]:
        out, self._pending = self._pending, []
        return out


def board_inputs(events) -> list[ev.Input]:
    """Board client events as engine inputs."""
    out: list[ev.Input] = []
    for e in events:
        if isinstance(e, Received):
            msg = e.msg
            if isinstance(msg, m.Onset):
                out.append(ev.Onset(m.TARGETS[msg.target], e.board_us))
            elif isinstance(msg, m.Hit):
                out.append(ev.Hit(m.TARGETS[msg.target], m.Source(msg.source).name.lower(),
                                  e.board_us))
            elif isinstance(msg, m.Fault):
                target = m.TARGETS[msg.target] if msg.target < m.N_TARGETS else None
                out.append(ev.Fault(m.FaultCode(msg.code).name.lower(), target, e.board_us))
        elif isinstance(e, FramesLost):
            out.append(ev.Fault("frames_lost", None, None))
        elif isinstance(e, BoardReset):
            out.append(ev.BoardReset(e.boot_count, e.detected_by, e.offset_us))
        elif isinstance(e, LinkDown):
            out.append(ev.Fault("link_down", None, None))
    return out


class SessionRunner:
    """Runs one engine to its end against a board client and a store."""

    def __init__(self, engine: SessionEngine, client: BoardClient, store: Store,
                 session_id: str, operator: OperatorIO,
                 effector: EffectorSource | None = None,
                 switch_mapping: Callable[[object], None] | None = None,
                 sample_writer=None, on_action: Callable[[ev.Action], None] | None = None,
                 robot_stop: Callable[[bool], None] | None = None,
                 poll_s: float = POLL_S, samples_s: float = SAMPLES_S,
                 position_s: float = POSITION_S, lease=None) -> None:
        self.engine = engine
        self.client = client
        self.clock = client.clock
        self.store = store
        self.session_id = session_id
        self.operator = operator
        self.effector = effector
        self.switch_mapping = switch_mapping
        self.writer = sample_writer
        self.on_action = on_action
        self.robot_stop = robot_stop
        self.poll_s = poll_s
        self.samples_s = samples_s
        self.position_s = position_s
        self.lease = lease  # renewed as the loop goes (batak.store.lease.SessionLease)
        self._next_samples = -float("inf")
        self.part_id: str | None = None
        self.test_id: str | None = None
        self.trial_id: str | None = None
        self.stimulus_ids: dict[int, str] = {}
        self._existing = _existing_ids(store, session_id)

    # ------------------------------------------------------------------ loop
    def run(self, stop_when: Callable[[SessionEngine], bool] | None = None) -> str:
        """Run to the end of the session (or until ``stop_when(engine)``, leaving it open)."""
        # The engine's clock starts at 0: tell it the time first, or a session resumed
        # straight into a trial lights it "long ago" and times it out at the first tick.
        self._feed(ev.Tick(self.clock.now()))
        self._do(self.engine.start())
        while not self.engine.done:
            if stop_when is not None and stop_when(self.engine):
                if self.effector is not None:
                    self._log_samples(self.clock.now())
                if self.writer is not None:
                    self.writer.flush()
                return "open"
            now = self.clock.now()
            # Board events end the wait at once; otherwise wake for the operator, for the
            # end-effector while the engine waits on it, and for the engine's deadline.
            wake = now + (min(self.poll_s, self.position_s) if self.engine.wants_position
                          and self.effector is not None else self.poll_s)
            deadline = self.engine.next_deadline()
            if deadline is not None:
                # never a zero wait: time must move on even if a deadline is already due
                wake = min(wake, max(deadline, now + MIN_WAIT_S))
            for inp in board_inputs(self.client.poll(wake)):
                self._feed(inp)
            for decision in self.operator.decisions():
                # a key the phase does not take (p while paused) is no error, just nothing
                if decision.kind in self.engine.state.accepts:
                    self._feed(decision)
            now = self.clock.now()
            if self.lease is not None:
                self.lease.renew(now)
            if self.effector is not None:
                if now >= self._next_samples:
                    self._log_samples(now)
                    self._next_samples = now + self.samples_s
                for detail in getattr(self.effector, "events", lambda _: [])(now):
                    self._do([ev.RecordEvent("safety", detail)])
                pos = self.effector.position(now)
                if pos is not None:
                    self._feed(ev.Effector(pos, now))
            self._feed(ev.Tick(now))
        if self.effector is not None:
            self._log_samples(self.clock.now())
        if self.writer is not None:
            self.writer.flush()
        return self.engine.status

    def interrupt(self) -> None:
        """A safe stop from outside (Ctrl-C): what is committed stays; the session ends
        aborted, the trial in progress incomplete."""
        if not self.engine.done:
            self._do(self.engine.handle(ev.Operator("abort")))

    def leave_open(self, reason: str) -> None:
        """Stop with the session left open (a signal): the trial in progress ends
        incomplete with ``reason``, the board goes dark; ``resume`` goes on from here."""
        if self.trial_id is not None:
            self.store.end_trial(self.trial_id, False, reason)
            self.trial_id = None
        for msg in (m.CancelOnset(), m.SetLeds(0), m.Arm(0)):
            self.client.command(msg)

    def _feed(self, inp: ev.Input) -> None:
        if not self.engine.done:
            self._do(self.engine.handle(inp))

    def _log_samples(self, now: float) -> None:
        rows = self.effector.samples(now)
        if rows is not None and len(rows) and self.writer is not None:
            self.writer.append(rows)

    # --------------------------------------------------------------- actions
    def _do(self, actions: list[ev.Action]) -> None:
        for action in actions:
            self._one(action)
            if self.on_action is not None:
                self.on_action(action)

    def _one(self, a: ev.Action) -> None:
        s, sid = self.store, self.session_id
        if isinstance(a, ev.Board):
            self.client.command(a.msg)
        elif isinstance(a, ev.RecordHit):
            stim = self.stimulus_ids.get(a.stimulus_index) if a.stimulus_index is not None \
                else None
            s.add_hit(self.trial_id, a.index, a.target, a.source, a.board_us, a.rt_us, a.flag,
                      stim)
        elif isinstance(a, ev.RecordStimulus):
            self.stimulus_ids[a.index] = s.add_stimulus(
                self.trial_id, a.index, a.target, a.planned_delay_us, a.onset_board_us)
        elif isinstance(a, ev.StartTrial):
            self.trial_id = s.start_trial(self.test_id, a.number)
            self.stimulus_ids = {}
        elif isinstance(a, ev.EndTrial):
            s.end_trial(self.trial_id, a.complete, a.reason)
            self.trial_id = None
        elif isinstance(a, ev.StartTest):
            key = (self.part_id, a.name)
            self.test_id = self._existing.get(key) or s.add_test(self.part_id, a.name, a.index)
        elif isinstance(a, ev.StartPart):
            self.part_id = self._existing.get(a.index) or s.add_part(sid, a.index, a.mapping_code)
            self._existing[a.index] = self.part_id
            if self.writer is not None:
                if self.effector is not None:  # what came before belongs to the part before
                    self._log_samples(self.clock.now())
                self.writer.set_part(self.part_id)
        elif isinstance(a, ev.Prompt):
            self.operator.prompt(a.text, a.wait, a.code)
        elif isinstance(a, ev.RobotStop):
            if self.robot_stop is not None:
                self.robot_stop(a.engaged)
        elif isinstance(a, ev.SwitchMapping):
            if self.switch_mapping is not None:
                self.switch_mapping(s.sealed_mapping(a.code))
        elif isinstance(a, ev.RecordEvent):
            s.add_event(sid, a.kind, a.detail, part_id=self.part_id)
        elif isinstance(a, ev.RecordInstruction):
            s.add_instruction(sid, a.key, a.text)
        elif isinstance(a, ev.RecordCalibration):
            s.add_calibration(sid, a.target, *a.position, a.proximity_mm)
        elif isinstance(a, ev.Finished):
            if self.writer is not None:
                self.writer.flush()
            s.end_session(sid, a.status)


def _existing_ids(store: Store, session_id: str) -> dict:
    """Part ids by index and test ids by (part id, name), for a resumed session."""
    out: dict = {}
    for part in store.session_progress(session_id).parts:
        out[part.index] = part.part_id
        for test in part.tests:
            out[(part.part_id, test.name)] = test.test_id
    return out


def resume_state(store: Store, session_id: str
                 ) -> tuple[dict[tuple[int, str], ResumePoint], bool, bool]:
    """Where a session stands: per (part, test) the next trial number and the means of
    its complete trials; whether instructions and calibration are done. Trials that
    were started but never ended (a crash) are ended here as incomplete."""
    progress = store.session_progress(session_id)
    hits = store.hits(session_id=session_id)
    resume: dict[tuple[int, str], ResumePoint] = {}
    for part in progress.parts:
        for test in part.tests:
            for trial_id in test.interrupted_ids:
                store.end_trial(trial_id, False, "interrupted")
            h = hits[(hits["test_id"] == test.test_id) & hits["flag"].isna()
                     & hits["rt_us"].notna() & ~hits["excluded"].astype(bool)] \
                if len(hits) else hits
            means = []
            for number in sorted(test.complete):
                rts = h[h["trial_number"] == number]["rt_us"].astype(float)
                if len(rts):
                    means.append(float(rts.mean()) / 1000)
            resume[(part.index, test.name)] = ResumePoint(test.next_number, tuple(means))
    tables = {name: store.table(name) for name in ("instruction", "calibration")}
    instructed = bool((tables["instruction"]["session_id"] == session_id).any()) \
        if len(tables["instruction"]) else False
    calibrated = int((tables["calibration"]["session_id"] == session_id).sum()) \
        >= m.N_TARGETS if len(tables["calibration"]) else False
    return resume, instructed, calibrated
