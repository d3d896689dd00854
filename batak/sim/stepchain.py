"""The stepwise evaluator: the real 1 kHz ``TeleopLoop`` ticked on the board's agenda.

Every millisecond of virtual time: the fist's planned position -> human IK (natural swivel)
-> ``TeleopLoop.tick`` (mapping, blend, velocity approximator, safety, ``SimulatedRobot``)
-> robot end-effector -> the board's proximity switches (each edge stamped where the
striker crossed the sphere since the last tick, ``batchstages.switch_edges``). Slow on
purpose: it is the reference the fast path is tested against, and what a
hardware-in-the-loop run looks like.
"""

from __future__ import annotations

import numpy as np

from batak.board import messages as m
from batak.clock import VirtualClock
from batak.samplerow import SAMPLE_ROW, Decimation
from batak.sim import batchstages as bs
from batak.sim.ticks import rate_of
from batak.teleop import arm
from batak.teleop.chain import build_robot
from batak.teleop.loop import TeleopLoop
from batak.teleop.sources import NATURAL_SWIVEL


class StepChain:
    def __init__(self, ctx) -> None:
        self.ctx = ctx
        self.rate = rate_of(ctx.rig)  # refuses a rig at another rate
        self.k = ctx.k0
        self.rows_buf: list[tuple[int, np.ndarray]] = []
        self.logging = Decimation(ctx.rig.loop.publish_every, ctx.k0)  # the loop logs alike
        self._pos = None
        self._inside = np.zeros(6, bool)
        self.loop = None
        if ctx.board.positions is None:
            raise ValueError("the virtual board needs target positions (BoardWorld.positions)")
        if ctx.section == "robot":
            self.clock = VirtualClock()  # the tick being run (the board may be ahead of it)
            theta0 = ctx.mapping.command(self._theta_h(ctx.plan.start))
            robot = build_robot(ctx.rig, theta0)
            self.loop = TeleopLoop(ctx.rig, ctx.mapping, self, robot, self.clock,
                                   sink=self._sink, human=ctx.human)
        ctx.board.at(self.k / self.rate, self._tick)

    # --- the loop's source: the simulated arm -------------------------------------------
    def _theta_h(self, fist):
        return arm.ik_position(self.ctx.human, tuple(float(v) for v in fist), NATURAL_SWIVEL,
                               1.0, 0.0)

    def read(self, t: float):
        return self._theta_h(self.ctx.plan.position(t))

    def _sink(self, s) -> None:
        self.rows_buf.append((self.k, SAMPLE_ROW.row_of(s)))

    # --- one millisecond ------------------------------------------------------------------
    def _tick(self) -> None:
        ctx = self.ctx
        k = self.k
        t = k / self.rate
        if self.loop is None:
            pos = ctx.plan.position(t)
            if self.logging.logs(k):
                th = self._theta_h(pos)
                row = SAMPLE_ROW.rows(t=t, theta_h=th, human_ee=arm.end_effector(ctx.human, th))
                self.rows_buf.append((k, row[0]))
        else:
            self.clock.sleep_until(t)
            self.loop.tick(t)
            phi, _ = self.loop.robot.read(t)
            th_r = ctx.rig.transmission.theta_from_phi(phi)
            pos = np.array(arm.end_effector(ctx.rig.robot, th_r))
        board = ctx.board
        radii = np.array([tg.proximity_mm for tg in board.core.targets], float)
        inside = bs.inside_targets(board.positions, radii, np.asarray(pos, float)[None])[0]
        for c, closed, b in bs.switch_edges(board, k, self.rate, self._inside, inside,
                                            self._pos, pos):
            board.hold(c, m.Source.PROXIMITY, closed, b)
        self._inside = inside
        self._pos = pos
        w = ctx.watch
        if w is not None and k >= w.k_start:
            if inside[w.target]:
                w.on_hit(k)
            elif k >= w.k_check:
                w.on_miss(k)
        self.k = k + 1
        ctx.board.at(self.k / self.rate, self._tick)

    # --- the driver's interface -------------------------------------------------------------
    def striker(self, k: int):
        return self._pos if self._pos is not None else self.ctx.plan.start

    def rows(self, k_lo: int, k_hi: int):
        out = [r for kk, r in self.rows_buf if k_lo < kk <= k_hi]
        self.rows_buf = [(kk, r) for kk, r in self.rows_buf if kk > k_hi]
        return np.vstack(out) if out else None

    def set_mapping(self, mapping, k_from: int) -> None:
        self.loop.set_mapping(mapping)

    def invalidate_from(self, k: int) -> None:
        """Nothing is computed ahead of time here."""

    def watch_changed(self) -> None:
        """The watch is checked every tick."""


__all__ = ["StepChain", "m"]
