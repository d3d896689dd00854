"""The live operator console: what the operator sees and the keys they press.

It is an ``OperatorIO`` for the runner (prompts in, decisions out) and an action
observer (the display follows the engine's actions). It shows mapping codes only.
Keys: Enter = instructions read, c = mapping switched, p = pause, r = resume,
e = e-stop, a = safe abort (asked for confirmation: y aborts, any other key goes on;
the trial in progress is kept, marked incomplete), Ctrl-C = pause and ask the same,
1-6 = press a target's button (rehearsal on the virtual board only).

The board shows the six targets as they are (lit, armed, last hit) and the misses and
flagged hits as they happen: the operator sees what the subject sees, which is not
the mapping (only its code is ever shown).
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

from batak.board import messages as m
from batak.engine import events as ev
from batak.engine.machine import SessionPlan

KEYS = {"\r": "ack", "\n": "ack", "c": "confirm", "p": "pause", "r": "resume", "e": "estop",
        "a": "abort"}
ASK_ABORT = ("Abort the session? [y] abort (the trial in progress is kept, incomplete)   "
             "any other key: go on")
NOT_INTERVENTIONS = frozenset({"estop", "estop_reset"})
"""Safety events that are the e-stop's own state (held until a mapping is chosen, the
operator's e-stop and its release), not the safety layer stepping in."""
FLAG_WORDS = {"miss": "MISS", "anticipation": "anticipation", "wrong_target": "wrong target",
              "stray": "stray"}


class LiveConsole:
    """Renders the session and turns keystrokes into operator decisions."""

    def __init__(self, plan: SessionPlan, client, console: Console | None = None,
                 press: Callable[[int], None] | None = None,
                 health: Callable[[], dict] | None = None, keyboard: bool = True,
                 engine=None) -> None:
        self.plan = plan
        self.engine = engine  # its state (engine.state) says which keys mean something now
        self.client = client
        self.console = console or Console()
        self.press = press
        self.health = health
        self.part = self.test = "-"
        self.trial = 0
        self.limit = 0
        self.rts: deque[float] = deque(maxlen=8)
        self.all_rts: list[float] = []
        self.part_index = 0
        self.trial_no = 0
        # Complete trials per (part, test), from the database on a resume: counts go on
        # from what is committed and never pass what the protocol asks for.
        self.complete = dict(engine.state.complete) if engine is not None else {}
        self.limits = {t.name: t.stop.limit for t in plan.section.tests}
        self.total = sum(self.limits.values()) * len(plan.mapping_codes)
        self.approx = any(t.stop.rule != "fixed" for t in plan.section.tests)
        self.leds = self.armed = 0
        self.last_hit: tuple[str, str | None] | None = None
        self.happenings: deque[str] = deque(maxlen=4)
        self.safety: dict[str, int] = {}
        self.asking = False
        self._paused_to_ask = False
        self._interrupts = 0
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
            self._tty = self._fd
            self._saved = termios.tcgetattr(self._fd)
            tty.setcbreak(self._fd)
        self._live = Live(self.render(), console=self.console, refresh_per_second=8,
                          transient=False)
        self._live.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        try:
            if self._live is not None:
                self._live.update(self.render())
                self._live.__exit__(*exc)
            if self._saved is not None:
                termios.tcsetattr(self._tty, termios.TCSADRAIN, self._saved)
        except (OSError, termios.error):  # the terminal is gone (a hang-up): nothing to show
            pass

    # -------------------------------------------------------- OperatorIO
    def prompt(self, text: str, wait: str | None, code: str | None) -> None:
        self.prompt_text, self.wait, self.code = text, wait, code
        self._refresh()

    def ctrl_c(self) -> None:
        """Ctrl-C (from the SIGINT handler: it only counts, decisions() acts)."""
        self._interrupts += 1

    def _accepts(self) -> frozenset[str]:
        return self.engine.state.accepts if self.engine is not None else frozenset(KEYS.values())

    def _ask(self, out: list[ev.Operator], pause: bool) -> None:
        """Ask whether to abort; Ctrl-C also pauses (the subject is not timed meanwhile),
        'a' lets the trial go on (nothing is lost if the answer is no)."""
        self.asking = True
        self._paused_to_ask = pause and "pause" in self._accepts()
        if self._paused_to_ask:
            out.append(ev.Operator("pause"))

    def _answer(self, key: str, out: list[ev.Operator]) -> None:
        self.asking = False
        if key == "y":
            out.append(ev.Operator("abort"))
        elif self._paused_to_ask:
            out.append(ev.Operator("resume"))
            self.prompt_text, self.wait = "", None

    def decisions(self) -> list[ev.Operator]:
        out: list[ev.Operator] = []
        keys = self._keys()
        while self._interrupts:  # Ctrl-C asks; a second one while asking confirms
            self._interrupts -= 1
            if self.asking:
                self._answer("y", out)
            else:
                self._ask(out, pause=True)
        for key in keys:
            if self.asking and key.lower() == "e":
                self.asking = False  # the e-stop is never an answer: it stops the robot
            elif self.asking:
                self._answer(key.lower(), out)
                continue
            if key in "123456" and self.press is not None:
                self.press(int(key) - 1)
                continue
            if key.lower() == "a":
                self._ask(out, pause=False)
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
        try:
            while select.select([self._fd], [], [], 0)[0]:
                data = os.read(self._fd, 64)
                if not data:
                    break
                keys += data.decode(errors="ignore")
        except OSError:  # the terminal went away (a hang-up): no more keys
            self._fd = None
        return keys

    # ------------------------------------------------------- engine actions
    def observe(self, a: ev.Action) -> None:
        if isinstance(a, (ev.StartPart, ev.StartTest, ev.StartTrial)) and self.wait is None:
            self.prompt_text = ""  # a notice that waits for nothing ends when the engine moves on
        if isinstance(a, ev.Board):
            self._board(a.msg)
        elif isinstance(a, ev.StartPart):
            self.part = a.mapping_code or "(human)"
            self.part_index = a.index
        elif isinstance(a, ev.StartTest):
            self.test = a.name
            self.limit = self.limits[a.name]
        elif isinstance(a, ev.StartTrial):
            self.trial_no = a.number
            self.trial = min(self._complete_here() + 1, self.limit)
        elif isinstance(a, ev.RecordStimulus) and a.onset_board_us is not None:
            self.leds |= 1 << m.target_index(a.target)
        elif isinstance(a, ev.RecordHit):
            self._hit(a)
        elif isinstance(a, ev.EndTrial):
            if a.complete:
                key = (self.part_index, self.test)
                self.complete[key] = self.complete.get(key, 0) + 1
            else:
                self.happenings.appendleft(f"trial {self.trial_no} ended incomplete "
                                           f"({a.reason})")
        elif isinstance(a, ev.RecordEvent):
            self._event(a)
        elif isinstance(a, ev.Finished):
            self.status = a.status
        self._refresh()

    def _complete_here(self) -> int:
        return self.complete.get((self.part_index, self.test), 0)

    @property
    def done_trials(self) -> int:
        """Complete trials of the section, each test counted up to its limit."""
        return sum(min(n, self.limits.get(test, n)) for (_, test), n in self.complete.items())

    def _board(self, msg) -> None:
        if isinstance(msg, m.SetLeds):
            self.leds = msg.mask
        elif isinstance(msg, m.Arm):
            self.armed = msg.mask
        elif isinstance(msg, (m.CancelOnset, m.ScheduleOnset)):
            self.leds = 0

    def _hit(self, a: ev.RecordHit) -> None:
        if a.flag != "miss":
            self.last_hit = (a.target, a.flag)
        if a.rt_us is not None and a.flag is None:
            self.rts.append(a.rt_us / 1000)
            self.all_rts.append(a.rt_us / 1000)
        if a.flag is not None:
            word = FLAG_WORDS.get(a.flag, a.flag)
            rt = f" {a.rt_us / 1000:.0f} ms" if a.rt_us is not None else ""
            self.happenings.appendleft(f"{word} {a.target}{rt}  ({self.test} trial "
                                       f"{self.trial_no})")

    def _event(self, a: ev.RecordEvent) -> None:
        if a.kind == "safety":
            kind = str(a.detail.get("kind", "?"))
            if kind not in NOT_INTERVENTIONS:
                self.safety[kind] = self.safety.get(kind, 0) + 1
                self.happenings.appendleft(f"safety: {kind}")
        elif a.kind in ("stray_hit", "board_fault", "late_onset"):
            what = a.detail.get("code") or a.detail.get("target") or ""
            self.happenings.appendleft(f"{a.kind.replace('_', ' ')} {what}".strip())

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
        number = f"  (no. {self.trial_no})" if self.trial_no != self.trial else ""
        row("test", f"{self.test}  trial {self.trial} of {self.limit or '-'}{number}")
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
            kinds = ", ".join(f"{k} {n}" for k, n in sorted(self.safety.items())) or "none"
            held = "  E-STOP held" if h.get("estopped") else ""
            row("teleop", f"{h.get('rate_hz', 0):.0f} Hz  safety interventions "
                          f"{sum(self.safety.values())} ({kinds}){held}")
        done = min(self.done_trials, self.total)
        bar = ProgressBar(total=max(self.total, 1), completed=done, width=40)
        keys = "[Enter] instructions read  [c] mapping switched  [p] pause  [r] resume  " \
               "[e] E-STOP  [a] abort"
        if self.press is not None:
            keys += "  [1-6] press TL TM TR BL BM BR"
        approx = "~" if self.approx else ""
        progress = Text(f"{done} of {approx}{self.total} complete trials  status {self.status}")
        parts = [grid, self._board_view(), bar, progress]
        if self.happenings:
            parts.append(Text("\n".join(self.happenings)))
        if self.prompt_text:
            parts.append(Panel(Text(self.prompt_text), title="operator", border_style="yellow"))
        if self.asking:
            parts.append(Panel(Text(ASK_ABORT), title="abort?", border_style="red"))
        parts.append(Text(keys))
        return Panel(Group(*parts), title="batak session")

    def _board_view(self) -> Table:
        """The six targets as they hang: lit, armed or off, and the last one hit."""
        board = Table.grid(padding=(0, 3))
        for _ in range(3):
            board.add_column()
        cells = []
        for i, name in enumerate(m.TARGETS):
            lit, armed = self.leds >> i & 1, self.armed >> i & 1
            state = "LIT" if lit else ("armed" if armed else "off")
            text = Text(f"{i + 1} {name} {state:<5}", style="bold black on yellow" if lit
                        else ("" if armed else "dim"))
            if self.last_hit is not None and self.last_hit[0] == name:
                flag = self.last_hit[1]
                text.append(" <hit" + (f" ({FLAG_WORDS.get(flag, flag)})" if flag else ""))
            cells.append(text)
        board.add_row(*cells[:3])
        board.add_row(*cells[3:])
        return board
