"""The teleop loop seen from a session: where the striker is, what to log, what happened.

``LoopEffector`` adapts a running ``TeleopProcess`` to the session runner's
``EffectorSource``: the latest end-effector position (the fist in the human
section, the robot in the robot section), the loop's samples as sample rows
(``SAMPLE_ROW``), and its safety interventions as events. The loop's samples and
health name the active mapping; this adapter drops that name, so nothing it hands on
can unblind a study.
"""

from __future__ import annotations

import numpy as np

from batak.samplerow import SAMPLE_ROW


class LoopEffector:
    """An ``EffectorSource`` over a ``TeleopProcess`` (which must be started)."""

    def __init__(self, process, section: str) -> None:
        self.process = process
        self.key = "robot_ee" if section == "robot" else "human_ee"
        self._latest: tuple[float, float, float] | None = None
        self._rows: list[np.ndarray] = []
        self.interventions = 0
        self._ticks = (0, 0.0)
        self.rate_hz = 0.0

    def _pull(self) -> None:
        s = self.process.samples()
        if s is not None and len(s):
            self._latest = tuple(float(v) for v in s[self.key][-1])
            self._rows.append(SAMPLE_ROW.rows_from_records(s))

    def position(self, now: float) -> tuple[float, float, float] | None:
        self._pull()
        return self._latest

    def samples(self, now: float) -> np.ndarray | None:
        self._pull()
        if not self._rows:
            return None
        out = np.concatenate(self._rows)
        self._rows = []
        return out

    def events(self, now: float) -> list[dict]:
        """Safety interventions since the last call, as study-log details (no mapping)."""
        out = []
        for e in self.process.events():
            self.interventions += 1
            out.append({k: v for k, v in e.items() if k != "mapping"})
        return out

    def health(self) -> dict:
        """Loop rate and interventions for the operator console (no mapping)."""
        h = self.process.health()
        ticks, t = h.get("ticks", 0), h.get("t", 0.0)
        if t > self._ticks[1]:
            self.rate_hz = (ticks - self._ticks[0]) / (t - self._ticks[1])
        self._ticks = (ticks, t)
        return {"rate_hz": self.rate_hz, "interventions": self.interventions,
                "overruns": h.get("overruns", 0), "estopped": h.get("estopped", False)}
