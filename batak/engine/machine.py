"""The session engine: a state machine driven by board events, end-effector
positions, operator decisions and the clock. It never sleeps and does no I/O.

Feed it inputs with ``handle``; it returns the actions the edges must carry out,
in order (a hit's record always comes before the next stimulus is scheduled, so
the runner commits every hit before it arms the next one). Which inputs each phase
takes, which method handles each and where it may lead is one table,
``batak.engine.transitions.TABLE`` (shown in ENGINE.md); anything else raises
``EngineError`` and leaves the state unchanged.
"""

from __future__ import annotations

from types import MappingProxyType

import numpy as np

from batak.board import messages as m
from batak.engine import events as ev
from batak.engine import transitions as tr
from batak.engine.plan import ResumePoint, SessionPlan
from batak.engine.protocol import TestSpec
from batak.engine.state import EngineState, RunningTrial
from batak.engine.stopping import should_stop
from batak.engine.transitions import ACCEPTS, TABLE, Phase
from batak.errors import EngineError

ALL_TARGETS = (1 << m.N_TARGETS) - 1
TIMEBASE_LOST = frozenset({"board_reset", "frames_lost", "watchdog"})
"""Faults after which a trial in progress cannot be trusted to completion."""


class SessionEngine:
    """Runs one section of one subject's protocol."""

    def __init__(self, plan: SessionPlan, *, track_home: bool = True, instructed: bool = False,
                 calibrated: bool = False,
                 resume: dict[tuple[int, str], ResumePoint] | None = None) -> None:
        self.plan = plan
        self.timing = plan.protocol.timing
        self.track_home = track_home
        self.resume = resume or {}
        self.phase = Phase.INSTRUCT
        self.now = 0.0
        self.position: tuple[float, float, float] | None = None
        self.part_index = 0  # 0-based into plan.mapping_codes
        self.test_index = 0
        self.trial: RunningTrial | None = None
        self.means: list[float] = []
        self.rest_until = 0.0
        self.cal_index = 0
        self.status: str | None = None
        self._resume_to = Phase.REST
        self._cal_deadline = 0.0
        self._estopped = False
        self._lines: tuple[str, ...] = ()
        self._instructed = instructed
        self._calibrated = calibrated
        self._complete = {key: len(point.means_ms) for key, point in self.resume.items()}
        self._view: EngineState | None = None
        self._home = plan.home_m
        self._home_r = self.timing.home_radius_ndl * plan.arm_length_m

    # ------------------------------------------------------------ public API
    @property
    def done(self) -> bool:
        return self.phase is Phase.DONE

    @property
    def state(self) -> EngineState:
        """Where the engine stands, as a frozen copy (made again after each input)."""
        if self._view is None:
            t, codes, tests = self.trial, self.plan.mapping_codes, self.plan.section.tests
            part, test = min(self.part_index, len(codes) - 1), min(self.test_index, len(tests) - 1)
            spec, seq = tests[test], t is not None and tests[test].name == "Seq"
            self._view = EngineState(
                phase=self.phase, status=self.status, accepts=ACCEPTS[self.phase],
                subject=self.plan.subject, section=self.plan.section.name, part=part + 1,
                parts=len(codes), mapping_code=codes[part], test=spec.name,
                test_number=test + 1, targets=spec.targets, trial=t and t.number,
                target=t and t.target, seq_pos=t.seq_pos if seq else None,
                stimuli=t.stimulus if t else 0, hits=t.hit if t else 0,
                valid=t.valid if t else 0, complete=MappingProxyType(dict(self._complete)),
                calibrated=self._calibrated, calibrated_targets=m.TARGETS if self._calibrated
                else m.TARGETS[:self.cal_index])
        return self._view

    @property
    def test(self) -> TestSpec:
        return self.plan.section.tests[self.test_index]

    @property
    def mapping_code(self) -> str | None:
        return self.plan.mapping_codes[self.part_index]

    def start(self) -> list[ev.Action]:
        """The first actions of the session: instructions, or straight on when resumed."""
        return self._step(tr.START, None)

    def next_deadline(self) -> float | None:
        """Host time at which a Tick is needed even if nothing else happens."""
        if self.phase is Phase.REST:
            return self.rest_until
        if self.phase in (Phase.LIT, Phase.SEQ) and self.trial:
            return self.trial.lit_at + self.timing.miss_timeout_s
        if self.phase is Phase.CALIBRATE:
            return self._cal_deadline
        return None

    @property
    def wants_position(self) -> bool:
        """True while the engine waits for the end-effector (home check, calibration)."""
        return self.phase in (Phase.HOME, Phase.CALIBRATE)

    def handle(self, inp: ev.Input) -> list[ev.Action]:
        """One input through its row of the table; no row: EngineError, nothing changed."""
        return self._step(tr.input_name(inp), inp)

    def _step(self, name: str, inp: ev.Input | None) -> list[ev.Action]:
        before = self.phase
        step = TABLE[before].get(name)
        if step is None:
            raise EngineError(self._refusal(name, inp))
        if isinstance(inp, (ev.Tick, ev.Effector)):
            self.now = max(self.now, inp.host_t)
            if isinstance(inp, ev.Effector):
                self.position = inp.position
        out = _HANDLERS[step.handler](self, inp)
        self._view = None
        if self.phase not in step.to:
            raise EngineError(f"engine bug: '{name}' while {before.value} led to "
                              f"{self.phase.value}, which the transition table does not allow")
        return out

    def _refusal(self, name: str, inp: ev.Input | None) -> str:
        if name not in (*tr.WORLD, *tr.OPERATOR, tr.START):
            return f"unknown engine input {inp!r}"
        if self.phase is Phase.DONE:
            return f"the session is finished; '{name}' is not possible while done"
        allowed = ", ".join(sorted(ACCEPTS[self.phase])) or "nothing"
        return f"'{name}' is not possible while {self.phase.value}; possible: {allowed}"

    # ------------------------------------------------------- operator inputs
    def _start(self, _) -> list[ev.Action]:
        out: list[ev.Action] = [ev.Board(m.SetLeds(0)), ev.Board(m.Arm(0))]
        if self._instructed:
            return out + self._after_instructions()
        lines = self.plan.instructions
        text = "Read to the subject:\n" + "\n".join(f"  {i + 1}. {s}" for i, s in enumerate(lines))
        self._lines = lines
        return [*out, ev.Prompt(text, wait="ack")]

    def _op_ack(self, _: ev.Operator) -> list[ev.Action]:
        out: list[ev.Action] = [ev.RecordInstruction(f"{i + 1}", s)
                                for i, s in enumerate(self._lines)]
        return out + self._after_instructions()

    def _op_confirm(self, op: ev.Operator) -> list[ev.Action]:
        code = self.mapping_code
        if op.code != code:
            raise EngineError(f"the operator confirmed mapping {op.code!r}, "
                              f"but the engine asked for mapping {code!r}")
        out: list[ev.Action] = [ev.SwitchMapping(code),
                                ev.RecordEvent("mapping_switch", {"code": code})]
        return out + self._start_test()

    def _op_pause(self, _: ev.Operator) -> list[ev.Action]:
        return [*self._halt("paused"), ev.RecordEvent("pause", {}),
                ev.Prompt("Paused.", wait="resume")]

    def _op_estop(self, _: ev.Operator) -> list[ev.Action]:
        phase = self.phase.value
        self._estopped = True
        return [ev.RobotStop(True), *self._halt("estop"), ev.RecordEvent("estop", {"phase": phase}),
                ev.Prompt("E-STOP: robot halted. Resume when safe.", wait="resume")]

    def _halt(self, reason: str) -> list[ev.Action]:
        out = self._interrupt(reason)
        if self.phase is not Phase.PAUSED:  # an e-stop while paused keeps where to go back to
            self._resume_to = self.phase if self.phase in (
                Phase.INSTRUCT, Phase.CALIBRATE, Phase.SWITCH) else Phase.REST
        self.phase = Phase.PAUSED
        return out

    def _op_resume(self, _: ev.Operator) -> list[ev.Action]:
        out: list[ev.Action] = [ev.RecordEvent("resume", {})]
        if self._estopped:  # the operator's resume is the explicit release
            self._estopped = False
            out.insert(0, ev.RobotStop(False))
        back = self._resume_to
        if back is Phase.INSTRUCT:
            self.phase = Phase.INSTRUCT
            return out + self._start(None)
        if back is Phase.CALIBRATE:
            self.phase = Phase.CALIBRATE
            return out + self._calibration_step()
        if back is Phase.SWITCH:
            return out + self._start_part()
        self.phase = Phase.REST
        self.rest_until = self.now
        return out + self._rest_tick(None)

    def _op_abort(self, _: ev.Operator) -> list[ev.Action]:
        out = self._interrupt("aborted")
        return [*out, *self._finish("aborted")]

    def _interrupt(self, reason: str) -> list[ev.Action]:
        out: list[ev.Action] = [ev.Board(m.CancelOnset()), ev.Board(m.SetLeds(0))]
        if self.trial is not None and self.phase in tr.IN_TRIAL:
            out.append(ev.EndTrial(False, reason, None))
            self.trial = None
        return out

    # ----------------------------------------------------------- the flow
    def _after_instructions(self) -> list[ev.Action]:
        if self._calibrated:
            return self._start_part()
        self.phase = Phase.CALIBRATE
        self.cal_index = 0
        return self._calibration_step()

    def _calibration_step(self) -> list[ev.Action]:
        name = m.TARGETS[self.cal_index]
        i = self.cal_index
        self._cal_deadline = self.now + self.timing.calibration_timeout_s
        return [ev.Board(m.SetLeds(0)), ev.Board(m.SetLeds(1 << i)), ev.Board(m.Arm(1 << i)),
                ev.Prompt(f"Calibration: touch the centre of {name}.")]

    def _start_part(self) -> list[ev.Action]:
        self.test_index = 0
        out: list[ev.Action] = [ev.StartPart(self.part_index + 1, self.mapping_code)]
        if self.mapping_code is None:
            return out + self._start_test()
        self.phase = Phase.SWITCH
        code = self.mapping_code
        return [*out, ev.Board(m.SetLeds(0)), ev.Board(m.Arm(0)),
                ev.Prompt(f"Switch the teleoperation to mapping {code}, then confirm.",
                          wait="confirm", code=code)]

    def _start_test(self) -> list[ev.Action]:
        spec = self.test
        done = self.resume.get((self.part_index + 1, spec.name))
        self.means = list(done.means_ms) if done else []
        self._complete[(self.part_index + 1, spec.name)] = len(self.means)
        self._number = done.next_number if done else 1
        if done and should_stop(spec.stop, self.means):
            return self._next_test()
        self.phase = Phase.REST
        self.rest_until = self.now
        return [ev.StartTest(spec.name, self.test_index + 1), ev.Board(m.Arm(ALL_TARGETS)),
                *self._rest_tick(None)]

    def _next_test(self) -> list[ev.Action]:
        self.test_index += 1
        if self.test_index < len(self.plan.section.tests):
            return self._start_test()
        self.part_index += 1
        if self.part_index < len(self.plan.mapping_codes):
            return self._start_part()
        return self._finish("complete")

    def _finish(self, status: str) -> list[ev.Action]:
        self.phase = Phase.DONE
        self.status = status
        self.trial = None
        return [ev.Board(m.SetLeds(0)), ev.Board(m.Arm(0)), ev.Finished(status)]

    def _begin_trial(self) -> list[ev.Action]:
        number = self._number
        self._number += 1
        spec, part = self.test, self.part_index + 1
        plan = () if spec.name == "Seq" else self.plan.target_plan(part, spec, number)
        rng = self.plan.rng(part, f"{spec.name}/{number}")
        self.trial = RunningTrial(number, rng=rng, plan=plan)
        return [ev.StartTrial(number), *self._next_stimulus()]

    def _next_stimulus(self) -> list[ev.Action]:
        self.phase = Phase.HOME
        # A position read before this moment says where the striker was before the
        # response (the runner reads it once per wake-up): the home check waits for a
        # newer one, or a striker still on its way out would pass it (see TRIALS.md).
        self.position = None
        return self._home_check(None)

    def _at_home(self) -> bool:
        if not self.track_home:
            return True
        return self.position is not None and float(
            np.linalg.norm(np.asarray(self.position) - self._home)) <= self._home_r

    def _present(self) -> list[ev.Action]:
        """Home reached: light the first Seq target, or schedule a reaction onset."""
        t = self.trial
        spec = self.test
        if spec.name == "Seq":
            self.phase = Phase.SEQ
            t.seq_pos = 0
            t.target = spec.targets[0]
            t.lit_at = self.now
            return [ev.Board(m.SetLeds(1 << m.target_index(t.target)))]
        lo, hi = self.timing.delay_s
        t.delay_us = round(t.rng.uniform(lo, hi) * 1e6)
        # The planned target stays until it gets a valid hit: an anticipation, a wrong
        # target or a miss re-presents it (a fresh delay), so the valid hits keep the
        # planned mix whatever the errors (see TRIALS.md).
        t.target = t.plan[t.valid]
        t.onset_us = None
        self.phase = Phase.SCHEDULED
        # Home-gated: the delay runs from now on the board (the subject is home).
        # Without tracking: from the previous hit, as the paper words it.
        if self.track_home or t.last_hit_us is None:
            cmd = m.ScheduleOnset(m.target_index(t.target), m.OnsetMode.AFTER_NOW, t.delay_us)
        else:
            cmd = m.ScheduleOnset(m.target_index(t.target), m.OnsetMode.AFTER_HIT, t.delay_us)
        return [ev.Board(m.SetLeds(0)), ev.Board(cmd)]

    def _end_trial(self, complete: bool, reason: str | None) -> list[ev.Action]:
        t = self.trial
        mean = float(np.mean(t.times_ms)) if complete and t.times_ms else None
        out: list[ev.Action] = [ev.Board(m.SetLeds(0)), ev.EndTrial(complete, reason, mean)]
        self.trial = None
        if mean is not None:
            self.means.append(mean)
            self._complete[(self.part_index + 1, self.test.name)] = len(self.means)
        if should_stop(self.test.stop, self.means):
            return out + self._next_test()
        self.phase = Phase.REST
        self.rest_until = self.now + self.timing.inter_trial_s
        return out

    # ------------------------------------------------------- world inputs
    def _idle(self, _) -> list[ev.Action]:
        return []  # the time or the position, kept by _step; nothing due

    def _rest_tick(self, _) -> list[ev.Action]:
        return self._begin_trial() if self.now >= self.rest_until else []

    def _calibration_tick(self, _) -> list[ev.Action]:
        if self.now < self._cal_deadline:
            return []
        # No touch in time: cue the target again (its LED goes off and on).
        out = [ev.RecordEvent("calibration_retry", {"target": m.TARGETS[self.cal_index]})]
        return out + self._calibration_step()

    def _lit_tick(self, _) -> list[ev.Action]:
        t = self.trial
        if self.now < t.lit_at + self.timing.miss_timeout_s:
            return []
        out = self._record_hit(t.target, None, None, None, "miss", t.stimulus - 1)
        return [*out, ev.Board(m.SetLeds(0)), *self._next_stimulus()]

    def _seq_tick(self, _) -> list[ev.Action]:
        t = self.trial
        if self.now < t.lit_at + self.timing.miss_timeout_s:
            return []
        out = self._record_hit(t.target, None, None, None, "miss", None)
        return out + self._end_trial(False, "timeout")

    def _fault(self, fault: ev.Fault) -> list[ev.Action]:
        return [ev.RecordEvent("board_fault", {
            "code": fault.code, "target": fault.target, "board_us": fault.board_us})]

    def _fault_in_trial(self, fault: ev.Fault) -> list[ev.Action]:
        out = self._fault(fault)
        return out + self._timebase_lost(fault.code) if fault.code in TIMEBASE_LOST else out

    def _reset(self, reset: ev.BoardReset) -> list[ev.Action]:
        """A board reboot, recorded. Outside a trial (instructions, calibration, switch,
        rest, pause) the session goes on where it was: the client has given the board
        back its LEDs and arming."""
        return [ev.RecordEvent("board_reset", {
            "boot_count": reset.boot_count, "detected_by": reset.detected_by,
            "offset_us": reset.offset_us, "phase": self.phase.value})]

    def _reset_in_trial(self, reset: ev.BoardReset) -> list[ev.Action]:
        """A reboot in a trial: it ends incomplete, the next follows."""
        return self._reset(reset) + self._timebase_lost("board_reset")

    def _timebase_lost(self, reason: str) -> list[ev.Action]:
        # Times before and after cannot be compared: the trial cannot be completed.
        out = [*self._interrupt(reason), ev.Board(m.Arm(ALL_TARGETS))]
        self.phase = Phase.REST
        self.rest_until = self.now + self.timing.inter_trial_s
        return out

    def _home_check(self, _) -> list[ev.Action]:
        return self._present() if self._at_home() else []

    def _late_onset(self, onset: ev.Onset) -> list[ev.Action]:
        # An onset that fired while its cancel was on the way: put the light out.
        return [ev.Board(m.SetLeds(0)),
                ev.RecordEvent("late_onset", {"target": onset.target,
                                              "board_us": onset.board_us})]

    def _onset(self, onset: ev.Onset) -> list[ev.Action]:
        t = self.trial
        if onset.target != t.target:
            return self._late_onset(onset)
        t.onset_us = onset.board_us
        t.lit_at = self.now
        self.phase = Phase.LIT
        index = t.stimulus
        t.stimulus += 1
        return [ev.RecordStimulus(index, t.target, t.delay_us, onset.board_us)]

    def _record_hit(self, target, source, board_us, rt_us, flag, stim) -> list[ev.Action]:
        t = self.trial
        index = t.hit
        t.hit += 1
        return [ev.RecordHit(index, target, source, board_us, rt_us, flag, stim)]

    def _stray_hit(self, hit: ev.Hit) -> list[ev.Action]:
        return [ev.RecordEvent("stray_hit", {"target": hit.target, "source": hit.source,
                                             "board_us": hit.board_us})]

    def _stray_in_trial(self, hit: ev.Hit) -> list[ev.Action]:
        return self._record_hit(hit.target, hit.source, hit.board_us, None, "stray", None)

    def _early_hit(self, hit: ev.Hit) -> list[ev.Action]:
        """Before the onset: an anticipation. Keep the planned stimulus, then repeat it."""
        t = self.trial
        index = t.stimulus
        t.stimulus += 1
        t.last_hit_us = hit.board_us
        return [ev.Board(m.CancelOnset()),
                ev.RecordStimulus(index, t.target, t.delay_us, None),
                *self._record_hit(hit.target, hit.source, hit.board_us, None,
                                  "anticipation", index),
                *self._next_stimulus()]

    def _reaction_hit(self, hit: ev.Hit) -> list[ev.Action]:
        t = self.trial
        rt = hit.board_us - t.onset_us
        stim = t.stimulus - 1
        t.last_hit_us = hit.board_us
        if rt < self.timing.anticipation_ms * 1000:
            flag = "anticipation"
        elif hit.target != t.target:
            flag = "wrong_target"
        else:
            flag = None
        out = self._record_hit(hit.target, hit.source, hit.board_us, rt, flag, stim)
        out.append(ev.Board(m.SetLeds(0)))
        if flag is None:
            t.valid += 1
            t.times_ms.append(rt / 1000)
            if t.valid >= self.test.hits:
                return out + self._end_trial(True, None)
        return out + self._next_stimulus()

    def _seq_hit(self, hit: ev.Hit) -> list[ev.Action]:
        t = self.trial
        order = self.test.targets
        if hit.target != t.target:
            return self._record_hit(hit.target, hit.source, hit.board_us, None,
                                    "wrong_target", None)
        rt = None if t.last_hit_us is None else hit.board_us - t.last_hit_us
        out = self._record_hit(hit.target, hit.source, hit.board_us, rt, None, None)
        if rt is not None:
            t.times_ms.append(rt / 1000)
        t.last_hit_us = hit.board_us
        t.seq_pos += 1
        t.lit_at = self.now
        if t.seq_pos >= len(order):
            return out + self._end_trial(True, None)
        t.target = order[t.seq_pos]
        return [*out, ev.Board(m.SetLeds(1 << m.target_index(t.target)))]

    def _calibration_hit(self, hit: ev.Hit) -> list[ev.Action]:
        name = m.TARGETS[self.cal_index]
        if hit.target != name:
            return [ev.RecordEvent("stray_hit", {"target": hit.target, "phase": "calibrate"})]
        mm = self.timing.proximity_mm
        out: list[ev.Action] = []
        position = self.position
        if position is None:  # no end-effector tracking: keep the layout's position, say so
            position = tuple(float(v) for v in self.plan.targets_m[name])
            out.append(ev.RecordEvent("calibration_nominal", {"target": name}))
        out += [ev.RecordCalibration(name, position, mm),
                ev.Board(m.SetProximity(self.cal_index, mm))]
        self.cal_index += 1
        if self.cal_index < m.N_TARGETS:
            return out + self._calibration_step()
        self._calibrated = True
        return [*out, ev.Board(m.SetLeds(0)), ev.Board(m.Arm(0)), *self._start_part()]


_HANDLERS = {step.handler: getattr(SessionEngine, step.handler)
             for rows in TABLE.values() for step in rows.values()}
"""The table's handlers, looked up once (a name the engine lacks fails at import)."""
