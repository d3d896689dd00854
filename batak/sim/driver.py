"""The simulation driver: a simulated subject at a virtual board, through the real teleop chain.

``SimulatedRig`` is one object per session. It watches the board's LEDs (``board.listeners``),
lets the ``SimulatedSubject`` decide what the person does, plans the fist's path, runs it
through the chain (robot section: fist -> human IK with the natural swivel -> mapping ->
velocity approximator -> safety -> robot dynamics -> robot end-effector; human section: the
fist itself) and turns the striker's path into proximity-switch edges on the board. It is
also the runner's ``EffectorSource`` (home check and 200 Hz samples) and its
``switch_mapping`` callable (it unseals the mapping for the chain and never shows the name).

Two evaluators share every decision: ``mode="fast"`` computes whole movements in batch
(``batak.sim.batchstages``) and schedules the exact edge ticks; ``mode="step"`` runs the real
``TeleopLoop`` tick by tick at 1 kHz and feeds ``board.effector`` every millisecond. Decisions
happen at well-defined virtual times (an LED change, a perceived hit, a missed-hit check,
a scheduled onset seen by the subject), so both modes take the same random draws in the
same order and must give the same hits; ``tests/simdriver`` checks that they do.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np

from batak.board import messages as m
from batak.engine.machine import Phase
from batak.sim.behaviour import Movement, Response, Segment, SimulatedSubject
from batak.sim.reaching import MinJerkPath, fitts_duration
from batak.sim.stepchain import StepChain
from batak.sim.ticks import RATE_HZ, tick_after, tick_at_or_before
from batak.sim.tracechain import TraceChain
from batak.teleop import arm
from batak.teleop.mappings import make_mapping
from batak.teleop.rig import Rig, load_rig
from batak.teleop.sources import NATURAL_SWIVEL

CALIBRATION_MAPPING = "task"
"""Mapping the robot runs before the session's first (blinded) switch: the calibration
touches. The same for every subject and session, so it tells nothing about the codes."""
CHECK_AFTER_S = 0.35
"""After a stroke ends the subject looks this long for the hit before correcting."""
MAX_CORRECTIONS = 2
SETTLE_POINT_M = 0.005
"""A resting fist closer than this to where it should be does not move again."""
REST_AFTER_S = 1e-6
"""Past its end by this much, every stroke of a movement is at s > 1 whatever the rounding."""
PACE_SHARE = 1.0
"""How much of a joint's velocity and acceleration limit a simulated teleoperator's stroke
asks for at most (``SimulatedRig.pace``): up to the limits, not into the limiter
(at 1.25 the limiter bent the strokes to TR through TM's sphere again: 74 % of TR
presentations were wrong-target hits in a six-subject demo)."""
PACE_SAMPLES = 48
"""Points along a stroke at which its joint commands are evaluated for the pace."""
INVERT_TOL_M = 1e-9
"""Newton stops when every mapped point is this close to its goal (``SimulatedRig.invert``)."""
STEER_TOL_M = 1e-6
"""A fist point whose mapped robot end-effector stays farther than this from its goal is out
of the mapping's reach (the robot's workspace clamp): the subject moves its fist straight."""


class FistPlan:
    """The fist's planned path: movements in time order, each with its reference time."""

    def __init__(self, start: np.ndarray) -> None:
        self.pieces: list[tuple[float, Movement]] = []
        self.start = np.asarray(start, dtype=float)

    @property
    def end_time(self) -> float:
        if not self.pieces:
            return -math.inf
        t_ref, mv = self.pieces[-1]
        return t_ref + mv.end_s

    @property
    def rest(self) -> np.ndarray:
        return self.pieces[-1][1].end if self.pieces else self.start

    def add(self, t_ref: float, movement: Movement, not_before: float) -> tuple[float, Movement]:
        """Append a movement (reference-relative times), delayed if needed so that it starts
        after ``not_before`` and after the last one ends (a fist finishes one stroke first)."""
        onset = t_ref + movement.onset_s
        earliest = max(not_before, self.end_time)
        if onset < earliest:
            shift = earliest - onset
            movement = Movement(tuple(Segment(s.onset_s + shift, s.path)
                                      for s in movement.segments))
        self.pieces.append((t_ref, movement))
        return t_ref, movement

    def positions(self, times: np.ndarray) -> np.ndarray:
        """Fist positions at ascending ``times``: each movement from its onset to the next
        one's, and once it has ended (every stroke's s past 1, where u(s) is clamped), its
        resting point repeated from one evaluation (the same bits as evaluating each)."""
        out = np.empty((len(times), 3))
        first = 0
        if len(times):  # pieces are in time order: start from the last one begun by times[0]
            for j in range(len(self.pieces) - 1, -1, -1):
                t_ref, mv = self.pieces[j]
                if t_ref + mv.onset_s <= times[0]:
                    first = j
                    break
        out[:] = self.start
        pieces = self.pieces
        for j in range(first, len(pieces)):
            t_ref, mv = pieces[j]
            lo = int(np.searchsorted(times, t_ref + mv.onset_s, "left"))
            hi = len(times) if j + 1 == len(pieces) else \
                int(np.searchsorted(times, pieces[j + 1][0] + pieces[j + 1][1].onset_s, "left"))
            if lo >= hi:
                continue
            rest = max(lo, min(hi, int(np.searchsorted(times, t_ref + mv.end_s + REST_AFTER_S,
                                                        "left"))))
            if rest > lo:
                out[lo:rest] = mv.position_at(times[lo:rest] - t_ref)
            if rest < hi:
                out[rest:hi] = mv.position_at(times[rest:rest + 1] - t_ref)
        return out

    def position(self, t: float) -> np.ndarray:
        for t_ref, mv in reversed(self.pieces):
            if t >= t_ref + mv.onset_s:
                return np.asarray(mv.position_at(np.array([t - t_ref]))[0])
        return self.start


@dataclasses.dataclass
class Watch:
    """What the subject waits to see: the striker entering ``target`` after ``k_start``."""

    target: int
    k_start: int
    k_check: int
    on_hit: Callable[[int], None]
    on_miss: Callable[[int], None]


class SimulatedRig:
    """One session of one simulated subject: the person, the chain and the board's switches."""

    def __init__(self, subject: SimulatedSubject, board, clock, protocol, section: str, *,
                 rig: Rig | None = None, mode: str = "fast", engine=None,
                 session_start_s: float | None = None) -> None:
        if mode not in ("fast", "step"):
            raise ValueError(f"mode must be 'fast' or 'step', got {mode!r}")
        if section not in ("human", "robot"):
            raise ValueError(f"section must be 'human' or 'robot', got {section!r}")
        self.subject = subject
        self.board = board
        self.clock = clock
        self.protocol = protocol
        self.section = section
        self.rig = rig or load_rig()
        self.engine = engine
        a = subject.params.anthropometrics
        self.human = arm.ArmGeometry(a.l1_m, a.upper_arm_m, a.forearm_m, math.radians(150.0))
        self.striker_length = self.human.length if section == "human" else self.rig.robot.length
        names = m.TARGETS
        self.target_names = names
        self.board_targets = np.array([np.array(protocol.targets_ndl[n]) * self.striker_length
                                       for n in names])
        self.board_home = np.array(protocol.home_ndl) * self.striker_length
        self.t_start = clock.now() if session_start_s is None else session_start_s
        self.mapping = None
        self.teleop = self if section == "robot" else None
        if section == "robot":
            self.mapping = make_mapping(CALIBRATION_MAPPING, self.human, self.rig.robot)
        self._fist_points()
        self.plan = FistPlan(self.fist_home)
        k0 = tick_at_or_before(self.t_start)
        if k0 / RATE_HZ < self.t_start:
            k0 += 1
        self.k0 = k0
        chain_cls = TraceChain if mode == "fast" else StepChain
        self.chain = chain_cls(self)
        self.mode = mode
        self.watch: Watch | None = None
        self._leds = 0
        self._trial_key = None
        self._seq: dict | None = None
        self._pending_seen = None
        self._prepared: tuple | None = None
        self._last_rows_k = self.k0 - 1
        board.listeners.append(self._on_leds)

    # ------------------------------------------------------------------ geometry
    def _fist_points(self) -> None:
        """Where the fist must be for the striker to be at each target centre and at home."""
        radius_board = self.protocol.timing.proximity_mm / 1000.0
        if self.section == "human":
            self.fist_targets = {n: self.board_targets[i] for i, n in enumerate(self.target_names)}
            self.fist_home = self.board_home.copy()
            self.fist_radius = radius_board
            return
        scale = self.human.length / self.rig.robot.length
        goals = np.vstack([self.board_targets, self.board_home])
        fist, _ = self.invert(goals * scale, goals)
        self.fist_targets = {n: fist[i] for i, n in enumerate(self.target_names)}
        self.fist_home = fist[-1]
        self.fist_radius = radius_board * scale

    def robot_points(self, fist) -> np.ndarray:
        """Static map: fist positions (N, 3) -> robot end-effectors with the active mapping,
        at rest (the chain's fist -> human IK with the natural swivel -> mapping -> FK)."""
        fist = np.asarray(fist, float)
        th = arm.ik_position_batch(self.human, fist, np.full(len(fist), NATURAL_SWIVEL), 1.0,
                                   0.0)
        return arm.end_effector_batch(self.rig.robot, self.mapping.command_batch(th))

    def pace(self, path: MinJerkPath) -> float:
        """The shortest duration of the fist's ``path`` (given at 1 s) that the robot follows
        along it: the mapped joint commands of the minimum-jerk stroke stay within PACE_SHARE
        of the safety layer's velocity and acceleration limits (``Teleop.pace``).

        Faster, the limiter holds back the slow joints (the differential shoulder, 3 rad/s)
        while the others run on, and the end-effector leaves the straight path: towards TR
        and BR it swept through TM's and BM's detection spheres, so about half of those
        presentations ended as wrong-target hits no subject decided on. A teleoperator sees
        the robot and moves at a pace it can follow (the paper's subjects named the robot's
        speed as what kept them from moving faster)."""
        tau = np.linspace(0.0, 1.0, PACE_SAMPLES + 1)
        fist = path.position(tau * path.duration_s)
        th = arm.ik_position_batch(self.human, fist, np.full(len(tau), NATURAL_SWIVEL), 1.0, 0.0)
        cmd = self.mapping.command_batch(th)
        rate = np.gradient(cmd, tau, axis=0)  # d theta / d tau for a stroke of 1 s
        accel = np.gradient(rate, tau, axis=0)
        lim = self.rig.safety
        t_v = np.max(np.abs(rate), axis=0) / (PACE_SHARE * np.asarray(lim.velocity))
        t_a = np.sqrt(np.max(np.abs(accel), axis=0) / (PACE_SHARE * np.asarray(lim.acceleration)))
        return float(max(t_v.max(), t_a.max()))

    def fist_for_robot_line(self, start, end, u) -> np.ndarray | None:
        """``Teleop.fist_for_robot_line``: the fist points (len(u), 3) whose mapped robot
        end-effector is at fractions ``u`` of the straight line between where ``start`` and
        ``end`` put it; None if any is out of the mapping's reach."""
        u = np.asarray(u, dtype=float)
        r0, r1 = self.robot_points(np.array([start, end]))
        guess = start + np.multiply.outer(u, np.asarray(end) - start)
        fist, miss = self.invert(guess, r0 + np.multiply.outer(u, r1 - r0))
        return fist if miss <= STEER_TOL_M else None

    def invert(self, guess, goal) -> tuple[np.ndarray, float]:
        """Fist positions (N, 3) whose mapped robot end-effectors are ``goal`` (N, 3), by
        Newton's method from ``guess`` with a central-difference Jacobian; and the largest
        distance left (m), above INVERT_TOL_M where a goal is out of reach."""
        p = np.array(guess, dtype=float)
        goal = np.asarray(goal, dtype=float)
        n, h = len(p), 1e-6
        steps = np.concatenate([np.eye(3) * h, -np.eye(3) * h])  # (6, 3)
        miss = math.inf
        for _ in range(30):
            r = self.robot_points(p) - goal
            miss = float(np.sqrt(np.max(np.sum(r * r, axis=1))))
            if miss < INVERT_TOL_M:
                break
            probe = self.robot_points((p[:, None, :] + steps[None]).reshape(-1, 3))
            probe = probe.reshape(n, 6, 3)
            jac = np.transpose(probe[:, :3] - probe[:, 3:], (0, 2, 1)) / (2 * h)
            p = p - np.einsum("nij,nj->ni", np.linalg.pinv(jac), r)
        return p, miss

    # ------------------------------------------------------------- runner interface
    def position(self, now: float):
        """EffectorSource: where the striker is at ``now`` (the engine's home check)."""
        self._peek_pending(now)
        k = tick_at_or_before(now)
        if k < self.k0:
            return None
        return tuple(float(v) for v in self.chain.striker(k))

    def samples(self, now: float):
        """EffectorSource: the 200 Hz rows published since the last call (SAMPLE_COLUMNS)."""
        self._peek_pending(now)
        k = tick_at_or_before(now)
        if k <= self._last_rows_k:
            return None
        rows = self.chain.rows(self._last_rows_k, k)
        self._last_rows_k = k
        return rows

    def switch_mapping(self, sealed) -> None:
        """The runner's blinded switch: unseal for the chain only, never show the name."""
        self.mapping = make_mapping(sealed.unseal(), self.human, self.rig.robot)
        now = self.clock.now()
        self.chain.set_mapping(self.mapping, tick_after(now))
        self._fist_points()
        self.watch = None
        self._go_to(self.fist_home, now, delay_s=0.5)

    # ------------------------------------------------------------------ the person
    def _now_trial(self, test: str, now: float) -> None:
        s = self.engine.state
        key = (s.part, s.test_number, s.trial)
        if key != self._trial_key:
            self._trial_key = key
            code = None if self.section == "human" else self.mapping.name
            self.subject.start_trial(test, self.section, code,
                                     session_time_s=max(0.0, now - self.t_start))

    def _commit(self, t_ref: float, movement: Movement, not_before: float, target: str,
                on_hit, on_miss=None) -> tuple[float, Movement]:
        t_ref, movement = self.plan.add(t_ref, movement, not_before)
        k_on = tick_at_or_before(t_ref + movement.onset_s)
        # ticks up to the onset are unchanged (the fist rests there in both plans)
        self.chain.invalidate_from(k_on + 1)
        if target is not None:
            k_end = tick_after(t_ref + movement.end_s + CHECK_AFTER_S)
            self.watch = Watch(self.target_names.index(target), k_on, k_end, on_hit,
                               on_miss or (lambda k: None))
            self.chain.watch_changed()
        return t_ref, movement

    def _go_to(self, point, now: float, delay_s: float = 0.3) -> None:
        start = self.plan.rest
        dist = float(np.linalg.norm(np.asarray(point) - start))
        if dist < SETTLE_POINT_M:
            return
        mv = self.subject.params.movement
        dur = 2.0 * fitts_duration(dist, 0.05, mv.fitts_a_s, mv.fitts_b_s_per_bit)
        move = Movement((Segment(delay_s, self.subject.path(start, point, dur, self.teleop)),))
        self._commit(now, move, now, None, None)

    def _on_leds(self, host_t: float, board_us: int, leds: int) -> None:
        new = leds & ~self._leds
        self._leds = leds
        s = None if self.engine is None else self.engine.state
        if s is None or s.done:
            return
        if not new:
            if leds == 0 and self.watch is None and s.phase is not Phase.CALIBRATE:
                self._go_to(self.fist_home, host_t)
            return
        target = m.TARGETS[(new & -new).bit_length() - 1]
        if s.phase is Phase.CALIBRATE:
            self.watch = None
            self._go_to(self.fist_targets[target], host_t, delay_s=0.4)
            return
        test = s.test
        if test == "Seq" and s.phase is Phase.SEQ and s.seq_pos == 0:
            self._now_trial("Seq", host_t)
            self._seq = {"pos": 0, "corrections": 0}
            r = self.subject.seq_movement(target, self.fist_targets, self.plan.rest,
                                          self.fist_radius, teleop=self.teleop)
            self._seq_commit(host_t, r, host_t)
        elif test in ("RxnS", "RxnM") and self._prepared is not None:
            _, prep_target, response, committed = self._prepared
            if prep_target == target and not committed:
                self._prepared = None
                self._reaction_commit(host_t, response, host_t)

    # --- Seq -------------------------------------------------------------------------
    def _seq_commit(self, t_ref: float, r: Response, not_before: float) -> None:
        order = self.engine.state.targets
        pos = self._seq["pos"]
        t_ref, mv = self._commit(t_ref, r.movement, not_before, order[pos],
                                 self._seq_hit, self._seq_miss)
        self._seq["last"] = (t_ref, dataclasses.replace(r, movement=mv))

    def _seq_hit(self, k: int) -> None:
        t_hit = k / RATE_HZ
        self.watch = None
        order = self.engine.state.targets
        t_ref, r = self._seq["last"]
        prev = dataclasses.replace(r, hit_s=t_hit - t_ref)
        self._seq["pos"] += 1
        self._seq["corrections"] = 0
        if self._seq["pos"] >= len(order):
            back = self.subject.return_home(prev, self.fist_home, self.teleop)
            self._commit(t_ref, back, t_hit, None, None)
            self._seq = None
            return
        nxt = self.subject.seq_movement(order[self._seq["pos"]], self.fist_targets,
                                        self.plan.rest, self.fist_radius, previous=prev,
                                        teleop=self.teleop)
        # the next stroke is timed from this hit; the subject needs to see it first
        self._seq_commit(t_hit, nxt, t_hit)

    def _seq_miss(self, k: int) -> None:
        self.watch = None
        if self._seq is None or self._seq["corrections"] >= MAX_CORRECTIONS:
            self._seq = None
            return
        self._seq["corrections"] += 1
        t = k / RATE_HZ
        target = self.engine.state.targets[self._seq["pos"]]
        r = self._correction(target, t)
        self._seq_commit(t, r, t)

    def _correction(self, target: str, t: float) -> Response:
        """A slower corrective stroke to the exact centre, after seeing no hit."""
        start = self.plan.rest
        goal = self.fist_targets[target]
        mv = self.subject.params.movement
        dist = float(np.linalg.norm(goal - start))
        dur = 1.5 * fitts_duration(dist, 2 * self.fist_radius, mv.fitts_a_s, mv.fitts_b_s_per_bit)
        move = Movement((Segment(0.15, self.subject.path(start, goal, max(dur, 0.05),
                                                         self.teleop)),))
        return Response("hit", target, target, target, 0.15, None, move)

    # --- RxnS / RxnM -----------------------------------------------------------------
    def _peek_pending(self, now: float) -> None:
        """The subject's expectation of the coming onset (the board's scheduled one): lets a
        response be drawn now, and an anticipation start before the light."""
        s = None if self.engine is None else self.engine.state
        if s is None or s.phase is not Phase.SCHEDULED or s.test == "Seq":
            return
        pending = self.board.core.pending
        if pending is None or pending == self._pending_seen:
            return
        self._pending_seen = pending
        target_i, due_us = pending
        t_on = self.board.host_t(due_us)
        target = m.TARGETS[target_i]
        test = s.test
        self._now_trial(test, now)
        n_alt = 1 if test == "RxnS" else len(s.targets)
        start = self.plan.position(t_on) if self.plan.end_time <= t_on else self.plan.rest
        r = self.subject.respond(target, {t: self.fist_targets[t] for t in self._choices()},
                                 start, n_alt, self.fist_radius,
                                 timeout_s=self.protocol.timing.miss_timeout_s, teleop=self.teleop)
        if r.kind == "anticipation":
            self._prepared = (due_us, target, r, True)
            self._reaction_commit(t_on, r, now)
        else:
            self._prepared = (due_us, target, r, False)

    def _choices(self):
        s = self.engine.state
        return s.targets if s.test == "RxnM" else self.target_names

    def _reaction_commit(self, t_ref: float, r: Response, not_before: float) -> None:
        self._rx = {"corrections": 0}
        t_ref, mv = self._commit(t_ref, r.movement, not_before, r.aimed_target,
                                 self._reaction_done, self._reaction_miss)
        self._rx["last"] = (t_ref, dataclasses.replace(r, movement=mv))

    def _reaction_done(self, k: int) -> None:
        self.watch = None
        t = k / RATE_HZ
        t_ref, r = self._rx["last"]
        back = self.subject.return_home(dataclasses.replace(r, hit_s=t - t_ref), self.fist_home,
                                        self.teleop)
        self._commit(t_ref, back, t, None, None)

    def _reaction_miss(self, k: int) -> None:
        self.watch = None
        t = k / RATE_HZ
        _, r = self._rx["last"]
        if self._rx["corrections"] >= MAX_CORRECTIONS or r.kind == "miss":
            self._reaction_done(k)
            return
        self._rx["corrections"] += 1
        c = self._correction(r.aimed_target, t)
        t_c, mv = self._commit(t, c.movement, t, r.aimed_target,
                               self._reaction_done, self._reaction_miss)
        self._rx["last"] = (t_c, dataclasses.replace(c, movement=mv))


__all__ = ["FistPlan", "SimulatedRig", "Watch"]
