"""``batak bench board``: codec throughput and reaction-time accuracy, measured.

Accuracy runs reaction trials through an impaired virtual link (1-10 ms latency and
jitter, 1 % of frames corrupted or dropped each way) on virtual time, and compares
the reaction time computed from board timestamps, and from host receive times (the
baseline most lab software uses), with the ground truth the board stamped.
"""

from __future__ import annotations

import time

import numpy as np

from batak.board import messages as m
from batak.board.client import BoardClient
from batak.board.codec import FrameDecoder, encode
from batak.board.host import Received
from batak.board.virtual import BoardWorld, LinkModel, VirtualBoard, VirtualPort
from batak.clock import VirtualClock

IMPAIRED = LinkModel(latency_s=0.001, jitter_s=0.009, corrupt=0.005, drop=0.005)


def codec_frames_per_s(seconds: float = 1.0) -> float:
    """Encode + decode throughput over a realistic mix of messages, one core."""
    mix = [m.Hit(1, 1, 4_000_000_000), m.Onset(3, 123_456), m.Heartbeat(99),
           m.Ack(17), m.SetLeds(5), m.ScheduleOnset(1, 1, 750_000)]
    batch = [(i & 0xFFFF, mix[i % len(mix)]) for i in range(10_000)]
    dec = FrameDecoder()
    done = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        done += len(dec.feed(b"".join([encode(seq, msg) for seq, msg in batch])))
    elapsed = time.perf_counter() - t0
    if dec.errors or done % len(batch):
        raise AssertionError(f"codec bench lost frames: {dict(dec.rejects)}")
    return done / elapsed


def reaction_errors(trials: int, link: LinkModel = IMPAIRED, seed: int = 1,
                    start_us: int = 2**32 - 30_000_000) -> dict[str, np.ndarray]:
    """Reaction-time errors (us) of board-clock and host-clock timing over ``trials``."""
    clock = VirtualClock()
    board = VirtualBoard(clock, BoardWorld(down=link, up=link, seed=seed, start_us=start_us))
    rng = np.random.default_rng(seed)
    truth: dict[str, int] = {}

    def subject(host_t: float, board_us: int, leds: int) -> None:
        if leds:
            target = (leds & -leds).bit_length() - 1
            board.press(target, board_us + int(rng.integers(150_000, 450_000)))

    def tracer(msg: m.Message, board_us: int) -> None:
        truth["onset" if isinstance(msg, m.Onset) else "hit"] = board_us

    board.listeners.append(subject)
    board.tracers.append(tracer)
    client = BoardClient(lambda: VirtualPort(board, clock), clock)
    client.connect()
    client.command(m.Arm(0x3F))
    ours, host = [], []
    for _ in range(trials):
        client.command(m.SetLeds(0))
        target = int(rng.integers(0, m.N_TARGETS))
        delay = int(rng.integers(500_000, 1_000_001))
        client.command(m.ScheduleOnset(target, m.OnsetMode.AFTER_NOW, delay))
        onset = hit = None
        while hit is None:
            for ev in client.poll(clock.now() + 2.0):
                if isinstance(ev, Received) and isinstance(ev.msg, m.Onset):
                    onset = (ev.board_us, clock.now())
                elif isinstance(ev, Received) and isinstance(ev.msg, m.Hit) and onset:
                    hit = (ev.board_us, clock.now())
        true_rt = truth["hit"] - truth["onset"]
        ours.append(abs((hit[0] - onset[0]) - true_rt))
        host.append(abs(round((hit[1] - onset[1]) * 1e6) - true_rt))
    stats = client.stats
    return {"ours": np.array(ours), "host": np.array(host), "stats": stats,
            "link": board.link_stats}


def run_bench(trials: int = 300) -> dict:
    fps = codec_frames_per_s()
    err = reaction_errors(trials)
    st = err["stats"]
    return {
        "codec_frames_per_s": round(fps),
        "rt_error_us_max": int(err["ours"].max()),
        "rt_error_us_max_host_baseline": int(err["host"].max()),
        "rt_error_us_median_host_baseline": float(np.median(err["host"])),
        "trials": trials,
        "frames_corrupted_or_dropped": sum(err["link"].values()),
        "resend_requests": st.resend_requests,
        "command_retries": st.command_retries,
        "frames_lost": st.frames_lost,
    }
