"""A whole rig on virtual time for engine tests: store, virtual board, client, and a
scripted subject who presses whatever lights up (with a planted anticipation, wrong
target or miss when asked)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from batak.board import messages as m
from batak.board.client import BoardClient
from batak.board.virtual import BoardWorld, LinkModel, VirtualBoard, VirtualPort
from batak.clock import VirtualClock
from batak.engine.protocol import load_protocol
from batak.engine.runner import ScriptedOperator, SessionRunner
from batak.engine.study import create_study, open_or_resume
from batak.store import open_store

SUBJECTS = {f"S0{i}": (0.06, 0.27, 0.33) for i in range(1, 7)}


@dataclass
class ScriptedSubject:
    """Presses the lit target after a random reaction time; misbehaves on request."""

    board: VirtualBoard
    rng: np.random.Generator
    anticipate: float = 0.0  # probability of pressing before the onset
    wrong: float = 0.0  # probability of pressing a wrong target
    miss: float = 0.0  # probability of not pressing at all
    presses: int = 0
    _leds: int = field(default=0)

    def __post_init__(self) -> None:
        self.board.listeners.append(self.on_leds)

    def on_leds(self, host_t: float, board_us: int, leds: int) -> None:
        new = leds & ~self._leds
        self._leds = leds
        if not new:
            return
        target = (new & -new).bit_length() - 1
        r = self.rng.random()
        if r < self.miss:
            return
        if r < self.miss + self.wrong:
            target = (target + 1 + int(self.rng.integers(0, 5))) % 6
        self.presses += 1
        self.board.press(target, board_us + int(self.rng.integers(180_000, 420_000)))

    def anticipate_now(self) -> None:
        """Press TM (or anything) right now, before any onset."""
        self.board.press(1, self.board.board_us(self.board.clock.now()) + 1000)


def make_rig(db: str, protocol: str = "short", seed: int = 3, link: LinkModel | None = None,
             subjects=SUBJECTS, create: bool = True, **subject_kw):
    store = open_store(db, create=create)
    if create:
        create_study(store, load_protocol(protocol), seed=seed, n_slots=len(subjects))
        for code, (l1, up, fo) in subjects.items():
            store.add_subject(code, l1, up, fo)
    clock = VirtualClock()
    link = link or LinkModel()
    board = VirtualBoard(clock, BoardWorld(seed=seed, down=link, up=link))
    subject = ScriptedSubject(board, np.random.default_rng(seed), **subject_kw)
    client = BoardClient(lambda: VirtualPort(board, clock), clock)
    client.connect()
    return store, clock, board, client, subject


def run_section(store, client, subject_code: str, section: str, resume: bool = False,
                operator=None, **kw) -> tuple[str, str]:
    sid, engine = open_or_resume(store, subject_code, section, "tester", "virtual rig", 0.6,
                                 track_home=False, resume=resume)
    status = SessionRunner(engine, client, store, sid, operator or ScriptedOperator(), **kw).run()
    return sid, status


__all__ = ["SUBJECTS", "ScriptedSubject", "m", "make_rig", "run_section"]
