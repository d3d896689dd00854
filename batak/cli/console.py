"""The live operator console: what the operator sees and the keys they press.

It is an ``OperatorIO`` for the runner (prompts in, decisions out) and an action
observer (the display follows the engine's actions). It shows mapping codes only.
Keys: Enter = instructions read, c = mapping switched, p = pause, r = resume,
e = e-stop, a = safe abort (the trial in progress is kept, marked incomplete),
1-6 = press a target's button (rehearsal on the virtual board only).
"""

from __future__ import annotations

import os
import select
import sys
import termios
import tty
from collections import deque
from collections.abc import Callable

from rich.console import Console, Group
from rich.live import Live
from rich.panel import Panel
from rich.progress_bar import ProgressBar
from rich.table import Table
from rich.text import Text

from batak.engine import events as ev
from batak.engine.machine import SessionPlan

KEYS = {"\r": "ack", "\n": "ack", "c": "confirm", "p": "pause", "r": "resume", "e": "estop",
        "a": "abort"}


class LiveConsole:
    """Renders the session and turns keystrokes into operator decisions."""

    def __init__(self, plan: SessionPlan, client, console: Console | None = None,
                 press: Callable[[int], None] | None = None,
                 health: Callable[[], dict] | None = None, keyboard: bool = True) -> None:
        self.plan = plan
        self.client = client
        self.console = console or Console()
        self.press = press
        self.health = health
        self.part = self.test = "-"
        self.trial = 0
        self.limit = 0
        self.rts: deque[float] = deque(maxlen=8)
        self.all_rts: list[float] = []
        self.done_trials = 0
        self.total = sum(t.stop.limit for t in plan.section.tests) * len(plan.mapping_codes)
        self.prompt_text = ""
        self.wait: str | None = None
        self.code: str | None = None
        self.status = "running"
        self._fd = sys.stdin.fileno() if keyboard and sys.stdin.isatty() else None
        self._saved = None
        self._live: Live | None = None

    # ------------------------------------------------------------- lifecycle
    def __enter__(self) -> LiveConsole:
        if self._fd is not None:
            self._saved = termios.tcgetattr(self._fd)
            tty.setcbreak(self._fd)
        self._live = Live(self.render(), console=self.console, refresh_per_second=8,
                          transient=False)
        self._live.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        if self._live is not None:
            self._live.update(self.render())
            self._live.__exit__(*exc)
        if self._saved is not None:
            termios.tcsetattr(self._fd, termios.TCSADRAIN, self._saved)

    # -------------------------------------------------------- OperatorIO
    def prompt(self, text: str, wait: str | None, code: str | None) -> None:
        self.prompt_text, self.wait, self.code = text, wait, code
        self._refresh()

    def decisions(self) -> list[ev.Operator]:
        out: list[ev.Operator] = []
        for key in self._keys():
            if key in "123456" and self.press is not None:
                self.press(int(key) - 1)
                continue
            kind = KEYS.get(key.lower())
            if kind is None or (kind in ("ack", "confirm") and self.wait != kind):
                continue
            out.append(ev.Operator(kind, self.code if kind == "confirm" else None))
            if kind in ("ack", "confirm", "resume"):
                self.prompt_text, self.wait = "", None
        if out or self._live is not None:
            self._refresh()
        return out

    def _keys(self) -> str:
        if self._fd is None:
            return ""
        keys = ""
        while select.select([self._fd], [], [], 0)[0]:
            data = os.read(self._fd, 64)
            if not data:
                break
            keys += data.decode(errors="ignore")
        return keys

    # ------------------------------------------------------- engine actions
    def observe(self, a: ev.Action) -> None:
        if isinstance(a, (ev.StartPart, ev.StartTest, ev.StartTrial)) and self.wait is None:
            self.prompt_text = ""  # a notice that waits for nothing ends when the engine moves on
        if isinstance(a, ev.StartPart):
            self.part = a.mapping_code or "(human)"
        elif isinstance(a, ev.StartTest):
            self.test = a.name
            spec = next(t for t in self.plan.section.tests if t.name == a.name)
            self.limit = spec.stop.limit
        elif isinstance(a, ev.StartTrial):
            self.trial = a.number
        elif isinstance(a, ev.RecordHit) and a.rt_us is not None and a.flag is None:
            self.rts.append(a.rt_us / 1000)
            self.all_rts.append(a.rt_us / 1000)
        elif isinstance(a, ev.EndTrial):
            self.done_trials += 1
        elif isinstance(a, ev.Finished):
            self.status = a.status
        self._refresh()

    def _refresh(self) -> None:
        if self._live is not None:
            self._live.update(self.render())

    # ------------------------------------------------------------- display
    def render(self) -> Panel:
        """The whole screen. Everything on it is plain text, never markup: codes, subject
        ids and instructions come from files, and "[c]" as markup would hide a key."""
        grid = Table.grid(padding=(0, 2))
        grid.add_column(style="bold")
        grid.add_column()

        def row(label: str, value: str) -> None:
            grid.add_row(Text(label), Text(value))

        row("section", f"{self.plan.section.name}  subject {self.plan.subject}")
        row("part", f"mapping {self.part}")
        row("test", f"{self.test}  trial {self.trial} of {self.limit or '-'}")
        last = "  ".join(f"{x:.0f}" for x in self.rts) or "-"
        mean = f"{sum(self.all_rts) / len(self.all_rts):.0f} ms" if self.all_rts else "-"
        row("last times (ms)", last)
        row("running mean", mean)
        st = self.client.stats
        hello = self.client.hello
        link = (f"frames {st.frames}  errors {st.frame_errors}  resends {st.resend_requests}"
                f"  retries {st.command_retries}  lost {st.frames_lost}")
        if self.client.sync_samples:
            link += f"  rtt {self.client.sync_samples[-1].rtt_s * 1e3:.2f} ms"
        row("board", f"fw {hello.fw_major}.{hello.fw_minor}.{hello.fw_patch}  {link}"
            if hello else link)
        if self.health is not None:
            h = self.health() or {}
            row("teleop", f"{h.get('rate_hz', 0):.0f} Hz  safety interventions "
                          f"{h.get('interventions', 0)}")
        bar = ProgressBar(total=max(self.total, 1), completed=min(self.done_trials, self.total),
                          width=40)
        keys = "[Enter] instructions read  [c] mapping switched  [p] pause  [r] resume  " \
               "[e] E-STOP  [a] abort"
        if self.press is not None:
            keys += "  [1-6] press TL TM TR BL BM BR"
        progress = Text(f"{self.done_trials} of ~{self.total} trials  status {self.status}")
        parts = [grid, bar, progress]
        if self.prompt_text:
            parts.append(Panel(Text(self.prompt_text), title="operator", border_style="yellow"))
        parts.append(Text(keys))
        return Panel(Group(*parts), title="batak session")
