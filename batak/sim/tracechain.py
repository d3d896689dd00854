"""The fast evaluator: the chain computed ahead in batch, cut and recomputed on plan changes.

It keeps a sliding window of per-tick results and states (so a cut at any future tick is
exact), schedules the striker's proximity edges on the board at their exact ticks
(``board.hold``), and tells the subject when it sees a hit (or a miss) at the tick a
stepwise loop would. A wake-up item on the board's agenda at the end of the computed
horizon makes sure nothing is ever late: virtual time cannot pass the horizon unseen.
"""

from __future__ import annotations

import numpy as np

from batak.board import messages as m
from batak.samplerow import SAMPLE_ROW, Decimation
from batak.sim import batchstages as bs
from batak.sim.ticks import rate_of
from batak.teleop import arm
from batak.teleop.blend import Blend, blend_terms
from batak.teleop.chain import build_robot
from batak.teleop.filters import filter_terms
from batak.teleop.safety import SafetyLayer
from batak.teleop.sources import NATURAL_SWIVEL

CHUNK_TICKS = 2000
"""How far ahead the trace is computed at a time when nothing else asks for more ..."""
SETTLE_TICKS = 300
"""... unless the fist's plan ends sooner: then to its end plus this, since a new stroke
(planned after the last one) cuts the trace there and the rest would be thrown away."""
MIN_TICKS = 1000
WATCH_TICKS = 500
"""Look-ahead while a stroke's hit is being looked for (see ``TraceChain._plan_may_change``)."""
HUMAN_FIELDS = {"striker": 3, "row": SAMPLE_ROW.width}
ROBOT_FIELDS = {**HUMAN_FIELDS, "cmd": 4, "phi": 4, "v": 4, "z": 4, "vprev": 4, "alpha": 0}
"""Per-tick window fields (with ``inside`` and ``flags``): what is read back, the striker,
the state a cut restores (robot section) and ``row``, the sample row (``SAMPLE_ROW``),
filled on the logged ticks only (``TraceChain.logging``, which ``rows`` reads with one
strided slice, OR-ing the flags in then)."""
TRIM_TICKS = 4096
"""The window's consumed head is dropped once it is this long (not on every read)."""


class Window:
    """Per-tick arrays with room to grow: appending a chunk copies the chunk only (not the
    whole window, as ``np.concatenate`` would), ``truncate`` is free, and dropping the
    consumed head moves the live part once. ``win[key]`` is a view of the valid ticks."""

    def __init__(self, spec: dict) -> None:
        self.spec = spec
        self.n = 0
        self.cap = 0
        self.buf = {}
        self._grow(8192)

    def _grow(self, cap: int) -> None:
        new = {k: np.empty((cap, w) if w else cap, dt) for k, (w, dt) in self.spec.items()}
        for k, a in self.buf.items():
            new[k][:self.n] = a[:self.n]
        self.buf, self.cap = new, cap

    def __getitem__(self, key: str) -> np.ndarray:
        return self.buf[key][:self.n]

    def __iter__(self):
        return iter(self.buf)

    def append(self, arrays: dict) -> None:
        m = len(arrays["flags"])
        if self.n + m > self.cap:
            self._grow(max(2 * self.cap, self.n + m))
        for k, a in arrays.items():
            self.buf[k][self.n:self.n + m] = a
        self.n += m

    def truncate(self, n: int) -> None:
        self.n = min(self.n, n)

    def drop_head(self, cut: int) -> None:
        for a in self.buf.values():
            a[:self.n - cut] = a[cut:self.n]
        self.n -= cut


class TraceChain:
    def __init__(self, ctx) -> None:
        self.ctx = ctx
        self.rate = rate_of(ctx.rig)  # refuses a rig at another rate
        self.kw = self.H = ctx.k0
        self.logging = Decimation(ctx.rig.loop.publish_every, ctx.k0)  # as the loop logs
        self.robot = ctx.section == "robot"
        fields = ROBOT_FIELDS if self.robot else HUMAN_FIELDS
        self.win = Window({**{k: (n, float) for k, n in fields.items()},
                           "inside": (6, bool), "flags": (0, np.uint32)})
        self.inside = np.zeros(6, bool)
        self.last_striker = None  # the striker at the tick before the window's end
        self.live: dict[int, int] = {}  # scheduled item id -> tick
        self._ids = 0
        self._wake_at = None
        self._decision = None
        if self.robot:
            rig = ctx.rig
            th0 = ctx.mapping.command(arm.ik_position(ctx.human, tuple(ctx.plan.start),
                                                     NATURAL_SWIVEL, 1.0, 0.0))
            sim = build_robot(rig, th0)
            self.layer = SafetyLayer(rig.safety, rig.robot, rig.loop.period_s)
            theta_r = rig.transmission.theta_from_phi(sim.phi)
            self.layer.reset(theta_r, ctx.k0 / self.rate)
            self.side = bs.RobotSide(
                rig, self.layer, sim.terms,
                filter_terms(rig.loop.velocity_cutoff_hz, rig.loop.period_s), theta_r, sim.phi,
                np.zeros(4))
            self.blend_terms = blend_terms(rig.loop)
            self.blend = None
            self.mapping = ctx.mapping
            self.started = False
        ctx.board.setting_listeners.append(self._settings_changed)
        self._schedule_wake()

    # ------------------------------------------------------------------ computing
    def _compute(self, ka: int, kb: int) -> None:
        ctx = self.ctx
        t = np.arange(ka, kb) / self.rate
        n = len(t)
        fist = ctx.plan.positions(t)
        logged = self.logging.logged_in(ka)  # the ticks ``rows`` reads
        row = np.empty((n, SAMPLE_ROW.width))
        radii = np.array([tg.proximity_mm for tg in ctx.board.core.targets], float)
        if not self.robot:  # no loop runs on the arm angles: only the logged ones are needed
            th, hee = self._human_ik(fist[logged])
            SAMPLE_ROW.rows(out=row[logged], t=t[logged], theta_h=th, human_ee=hee)
            inside = bs.inside_targets(ctx.board.positions, radii, fist)
            out = {"striker": fist, "flags": np.zeros(n, np.uint32), "inside": inside}
        else:
            th, hee = self._human_ik(fist)
            if self.blend is not None:
                cmd, alpha, end = self.blend.commands(th)
                if end < n:
                    self.blend = None
            else:
                cmd, alpha = self.mapping.command_batch(th), np.ones(n)
            r = self.side.run(t, cmd, ctx.board.positions, radii)
            inside = r["inside"]
            out = {"cmd": r["cmd"], "phi": r["phi"], "v": r["v"], "z": r["z"],
                   "vprev": r["vprev"], "striker": r["robot_ee"], "flags": r["flags"],
                   "alpha": alpha, "inside": inside}
            SAMPLE_ROW.rows(
                out=row[logged], t=t[logged], theta_h=th[logged], human_ee=hee[logged],
                theta_cmd=r["cmd"][logged], theta_dot_cmd=r["theta_dot"][logged],
                phi=r["phi"][logged], robot_ee=r["robot_ee"][logged])
        out["row"] = row
        self._edges(ka, inside, out["striker"])
        self.win.append(out)
        self.H = kb
        self._schedule_wake()
        self._scan()

    def _human_ik(self, fist: np.ndarray):
        """Human IK (natural swivel) and end-effector per tick (a resting fist's repeated
        rows cost a copy: the compiled loops reuse the previous row's result)."""
        human = self.ctx.human
        th = arm.ik_position_batch(human, fist, NATURAL_SWIVEL, 1.0, 0.0)
        return th, arm.end_effector_batch(human, th)

    def _edges(self, ka: int, inside: np.ndarray, striker: np.ndarray) -> None:
        prev = np.vstack([self.inside[None], inside[:-1]])
        board = self.ctx.board
        for r in np.flatnonzero(np.any(prev != inside, axis=1)).tolist():
            k = ka + r
            before = striker[r - 1] if r else self.last_striker
            for c, closed, b in bs.switch_edges(board, k, self.rate, prev[r], inside[r],
                                                before, striker[r]):
                self._at(k, lambda c=c, closed=closed, b=b: board.hold(
                    c, m.Source.PROXIMITY, closed, b))
        self.inside = inside[-1].copy()
        self.last_striker = striker[-1].copy()

    def _at(self, k: int, action) -> int:
        self._ids += 1
        i = self._ids
        self.live[i] = k

        def run() -> None:
            if self.live.pop(i, None) is not None:
                action()

        self.ctx.board.at(k / self.rate, run)
        return i

    def _schedule_wake(self) -> None:
        if self._wake_at == self.H:
            return
        self._wake_at = self.H
        h = self.H

        def wake() -> None:
            if self.H == h:
                self._wake_at = None
                self.ensure(h)

        self.ctx.board.at(h / self.rate, wake)

    def _settings_changed(self, host_t: float) -> None:
        """The board took a new detection distance at ``host_t``: ticks after it were
        computed with the old one, so they are recomputed (as the stepwise loop sees them)."""
        k = int(np.floor(host_t * self.rate + 1e-9)) + 1
        if k < self.H:
            self.invalidate_from(k)

    def ensure(self, k: int) -> None:
        """Compute at least up to tick k, and ahead of it as far as the plan is likely to
        hold: ticks past a point where the subject may change the plan are recomputed when
        it does, so the horizon stops there (the wake-up at the horizon goes on if not)."""
        while self.H <= k:
            end = self.ctx.plan.end_time
            plan_end = int(end * self.rate) + SETTLE_TICKS if end > 0 else 0
            ahead = min(CHUNK_TICKS, max(MIN_TICKS, plan_end - self.H))
            kb = self.H + ahead
            for cap in self._plan_may_change():
                if self.H < cap < kb:
                    kb = cap
            self._compute(self.H, max(k + 1, kb))

    def _plan_may_change(self):
        """Ticks after which the subject may change the plan: the board's pending onset (a
        light: a new movement), the decision on the watched stroke (a hit or a miss: the next
        stroke or the way home), and, while a stroke is watched and undecided, a short
        look-ahead so the hit is found soon after it happens."""
        pending = self.ctx.board.core.pending
        if pending is not None:
            yield int(np.ceil(self.ctx.board.host_t(pending[1]) * self.rate)) + 1
        if self._decision is not None and self._decision[1] in self.live:
            yield self.live[self._decision[1]] + 1
        elif self.ctx.watch is not None:
            yield self.H + WATCH_TICKS
    # ------------------------------------------------------------------ perception
    def _scan(self) -> None:
        w = self.ctx.watch
        if w is None or (self._decision is not None and self._decision[0] is w
                         and self._decision[1] in self.live):
            return
        lo = max(w.k_start, self.kw)
        hits = np.flatnonzero(self.win["inside"][lo - self.kw:, w.target])
        if len(hits) and lo + int(hits[0]) <= w.k_check:
            k = lo + int(hits[0])
            self._decision = (w, self._at(k, lambda: self._decide(w, k, True)))
        elif self.H > w.k_check:
            k = w.k_check
            self._decision = (w, self._at(k, lambda: self._decide(w, k, False)))

    def _decide(self, w, k: int, hit: bool) -> None:
        if self.ctx.watch is not w:
            return
        self._decision = None
        (w.on_hit if hit else w.on_miss)(k)

    def watch_changed(self) -> None:
        if self.ctx.watch is not None:
            self._scan()  # in what is computed; the wake-up at the horizon scans the rest

    # ------------------------------------------------------------------ cutting
    def invalidate_from(self, k: int) -> None:
        """Forget ticks >= k (the plan changed there) and restore the state at tick k."""
        if k >= self.H:
            return
        k = max(k, self.kw + 2)
        i = k - self.kw
        w = self.win
        if self.robot:
            self.side.z = w["z"][i].copy()
            self.side.phi, self.side.v = w["phi"][i].copy(), w["v"][i].copy()
            self.layer.prev = w["cmd"][i - 1].tolist()
            self.layer.v_prev = w["vprev"][i - 1].tolist()
            self.layer._active = int(w["flags"][i - 1])
            self.layer.last_fresh_t = (k - 1) / self.rate
            alpha = float(w["alpha"][i])
            if alpha < 1.0 or self.blend is not None:
                pair = self._pair
                self.blend = Blend(pair[0], pair[1], self.blend_terms, alpha) \
                    if alpha < 1.0 else None
        self.inside = w["inside"][i - 1].copy()
        self.last_striker = w["striker"][i - 1].copy()
        self.win.truncate(i)
        for item, kk in list(self.live.items()):
            if kk >= k:
                del self.live[item]
        self.H = k
        self._schedule_wake()

    def set_mapping(self, mapping, k_from: int) -> None:
        self.ensure(k_from)
        self.invalidate_from(k_from)
        self._pair = (self.mapping, mapping)
        self.blend = Blend(self.mapping, mapping, self.blend_terms, 0.0)
        self.mapping = mapping

    # ------------------------------------------------------------------ reading
    def striker(self, k: int):
        self.ensure(k)
        return self.win["striker"][k - self.kw]

    def rows(self, k_lo: int, k_hi: int):
        self.ensure(k_hi)
        kw, w = self.kw, self.win
        every = self.logging.every
        first = self.logging.first_from(k_lo + 1)
        out = None
        if first <= k_hi:
            cnt = (k_hi - first) // every + 1
            i0 = first - kw
            out = w["row"][i0:i0 + every * (cnt - 1) + 1:every].copy()
            out[:, SAMPLE_ROW["flags"].start] = self.logging.flags(w["flags"], i0, cnt)
        # the window keeps the ticks the next row's flags OR over (and a cut's margin)
        cut = max(k_hi - max(8, every), self.kw) - self.kw
        if cut >= TRIM_TICKS:
            self.win.drop_head(cut)
            self.kw += cut
        return out


__all__ = ["TraceChain"]
