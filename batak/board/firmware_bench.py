"""The firmware's timing on the stepped emulator: onset-to-hit error against known cycles.

``firmware_timing_bench`` runs ``BoardClient`` against ``EmulatedBoard(step=True)`` and
compares the reaction times the board's own timestamps give with the cycles the harness
injected the edges at (``batak bench board --firmware``;
``python -m batak.board.firmware_bench [n [seed]]``).
"""

from __future__ import annotations

import random
import statistics

from batak.board.emulated import (
    CYCLES_PER_US,
    SOURCES,
    EmulatedBoard,
    EmulatedClock,
    EmulatedPort,
)
from batak.errors import BoardError

RT_MIN_US = 100_000
RT_MAX_US = 600_000
SHORT_RT_CYCLES = (800, 24_000)  # 50 us .. 1.5 ms: the hit lands while the ONSET frame is sent
HOLD_CYCLES = 5_000 * CYCLES_PER_US  # how long each press is held
REARM_CYCLES = 40_000 * CYCLES_PER_US  # after the release: the board's 20 ms debounce, and margin


def _stats(prefix: str, errors: list[float]) -> dict:
    mags = sorted(abs(e) for e in errors)
    return {
        f"{prefix}_max": max(mags),
        f"{prefix}_p50": statistics.median(mags),
        f"{prefix}_p99": mags[min(len(mags) - 1, int(0.99 * len(mags)))],
        f"{prefix}_mean": statistics.fmean(errors),
        f"{prefix}_min_signed": min(errors),
        f"{prefix}_max_signed": max(errors),
    }


def firmware_timing_bench(n: int = 1000, seed: int = 0, samples: list | None = None) -> dict:
    """Onsets and hits at random cycles on the stepped emulator: deterministic (the same
    seed gives the same numbers whatever the machine's load).

    Each trial schedules an onset on a free target (AFTER_NOW, a random delay: mostly
    1-20 ms, which spans the hand-over to the compare unit at 16.4 ms, some under 40 us)
    and has the harness press its button or proximity switch a known number of cycles
    after the LED-on edge: uniform over RT_MIN_US..RT_MAX_US, or (15 % of trials) 50 us to
    1.5 ms, so the hit lands while the board is sending the ONSET frame. Trials overlap
    (up to six targets in flight, a new onset as soon as the last one is reported), so
    hits also land while other frames are sent and received. The host's reaction time is
    ``Hit.time_us - Onset.time_us`` as ``BoardClient`` decodes them; the truth is
    (press cycle - LED edge cycle) / 16 from the harness log.

    Also reported: every onset's and hit's board time against the cycle log (the board's
    time origin taken from the first onset), and LED edges that were not onsets.
    """
    from batak.board import messages as m
    from batak.board.client import BoardClient
    from batak.board.host import Received

    rng = random.Random(seed)
    rt_errors: list[float] = []
    onset_abs: list[tuple[int, int]] = []  # (LED edge cycle, Onset.time_us)
    hit_abs: list[tuple[int, int]] = []  # (press cycle, Hit.time_us)
    glitches = 0
    with EmulatedBoard(step=True) as board:
        clock = EmulatedClock(board)
        client = BoardClient(lambda: EmulatedPort(board, clock), clock)
        client.connect()
        client.command(m.Arm(0x3F))
        trials: dict[int, dict] = {}  # target -> the trial in flight on it
        ready_at = [0] * 6  # cycle from which a target may be used again
        lit = 0  # LEDs on (onsets reported, not yet switched off)
        pending: int | None = None  # target whose onset is scheduled, not yet reported
        started = 0

        def finish(t: int) -> None:
            nonlocal glitches
            tr = trials.pop(t)
            ons = [e.cycle for e in board.led_edges
                   if e.target == t and e.value == 1 and e.cycle >= tr["sched"]]
            led = ons[0]
            press = next(e.cycle for e in board.input_edges if e.target == t and e.value == 1
                         and e.source == tr["source"] and e.cycle > led)
            glitches += len(ons) - 1
            ready_at[t] = press + HOLD_CYCLES + REARM_CYCLES
            board_rt = (tr["hit"] - tr["onset"]) & 0xFFFFFFFF
            rt_errors.append(board_rt - (press - led) / CYCLES_PER_US)
            onset_abs.append((led, tr["onset"]))
            hit_abs.append((press, tr["hit"]))
            if samples is not None:
                samples.append({"target": t, "source": tr["source"], "delay_us": tr["delay"],
                                "rt_cycles": tr["rt"], "led_cycle": led, "press_cycle": press,
                                "onset_us": tr["onset"], "hit_us": tr["hit"],
                                "error_us": rt_errors[-1]})

        while len(rt_errors) < n:
            if pending is None:
                done = [t for t, tr in trials.items() if "hit" in tr and "onset" in tr]
                for t in done:
                    finish(t)
                off = sum(1 << t for t in done) & lit
                if off:
                    lit &= ~off
                    client.command(m.SetLeds(lit))
                free = [t for t in range(6) if t not in trials and not lit >> t & 1
                        and board.at_cycle >= ready_at[t]]
                if started < n and free:
                    t = free[rng.randrange(len(free))]
                    source = SOURCES[rng.randrange(2)]
                    if rng.random() < 0.15:
                        rt = rng.randrange(*SHORT_RT_CYCLES)
                    else:
                        rt = rng.randrange(RT_MIN_US * CYCLES_PER_US, RT_MAX_US * CYCLES_PER_US)
                    delay = (rng.randrange(0, 40) if rng.random() < 0.1
                             else rng.randrange(1_000, 20_000))
                    board.press(t, source, after_led_cycles=rt)
                    board.release(t, source, after_led_cycles=rt + HOLD_CYCLES)
                    trials[t] = {"sched": board.at_cycle, "source": source, "rt": rt,
                                 "delay": delay}
                    client.command(m.ScheduleOnset(t, m.OnsetMode.AFTER_NOW, delay))
                    pending = t
                    started += 1
                    continue
            for ev in client.poll(clock.now() + 0.05):
                if not isinstance(ev, Received):
                    raise BoardError(f"the emulated board link: {ev}")
                if isinstance(ev.msg, m.Onset):
                    if ev.msg.target != pending:
                        raise BoardError(f"unexpected {ev.msg} (pending {pending})")
                    trials[pending]["onset"] = ev.msg.time_us
                    lit |= 1 << pending
                    pending = None
                elif isinstance(ev.msg, m.Hit):
                    tr = trials.get(ev.msg.target)
                    if tr is None or "hit" in tr:
                        raise BoardError(f"unexpected {ev.msg}")
                    tr["hit"] = ev.msg.time_us
                elif isinstance(ev.msg, m.Fault):
                    raise BoardError(f"the emulated board reported {ev.msg}")
        emulated_s = clock.now()
        frames_lost = client.stats.frames_lost
        client.close()
    # the board's time origin (cycle of board time 0), from the first onset
    c0 = onset_abs[0][0] - onset_abs[0][1] * CYCLES_PER_US
    onset_err = [(c - c0) / CYCLES_PER_US - us for c, us in onset_abs]
    hit_err = [us - (c - c0) / CYCLES_PER_US for c, us in hit_abs]
    out = {"n": n, "seed": seed}
    out.update(_stats("firmware_rt_error_us", rt_errors))
    out["firmware_onset_vs_led_us_max"] = max(map(abs, onset_err))
    out["firmware_hit_vs_press_us_max"] = max(map(abs, hit_err))
    out["firmware_led_glitches"] = glitches
    out["frames_lost"] = frames_lost
    out["emulated_s"] = round(emulated_s, 3)
    return out


if __name__ == "__main__":  # pragma: no cover
    import json
    import sys

    # python -m batak.board.firmware_bench [n [seed]]
    print(json.dumps(firmware_timing_bench(int(sys.argv[1]) if len(sys.argv) > 1 else 1000,
                                           int(sys.argv[2]) if len(sys.argv) > 2 else 0),
                     indent=2))
