"""``batak board check`` judges each figure; ``batak board virtual`` outlives its input."""

import json
import signal
import subprocess
import sys

from batak.board.client import BoardClient
from batak.clock import WallClock
from tests.cli.test_commands import ok


def test_board_check_gives_each_figure_a_threshold_and_a_verdict():
    report = json.loads(ok("board", "check", "--port", "virtual", "--pings", "20",
                           "--sync-s", "0.5", "--json"))
    judged = {v["item"]: v for v in report["verdicts"]}
    for item in ("rtt_us_median", "rtt_us_p99", "pongs_lost_pct", "abs_drift_ppm",
                 "sync_residual_us", "frame_errors_pct", "frames_lost", "command_retries",
                 "resend_requests", "n_targets", "light TL", "light BR"):
        assert judged[item]["verdict"] in ("pass", "warn", "fail"), item
        assert judged[item]["threshold"]
    assert judged["frames_lost"]["verdict"] == "pass" and judged["light BM"]["value"] is True
    assert report["verdict"] in ("pass", "warn")  # a virtual board has nothing to fail
    text = ok("board", "check", "--port", "virtual", "--pings", "20", "--sync-s", "0.5")
    assert "pass <= 3000 us, warn <= 10000 us" in text and "verdict" in text


def test_board_virtual_keeps_serving_when_its_input_closes():
    proc = subprocess.Popen([sys.executable, "-m", "batak", "board", "virtual"],
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, text=True)
    try:
        word, path = proc.stdout.readline().split()
        assert word == "pty"
        # its input was closed from the start; it still answers a host
        with BoardClient.for_url(path, WallClock()) as client:
            assert client.hello.n_targets == 6
            assert client.ping() is not None
        assert proc.poll() is None
        proc.send_signal(signal.SIGTERM)  # a signal ends it
        assert proc.wait(timeout=20) != 0
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait()


def test_a_drift_the_sync_cannot_resolve_is_not_judged_a_missing_crystal():
    """A half-second sync on a busy host measured a good board's drift at 1,031-2,063 ppm
    (CI, load average 6): judged on the estimate alone, that failed the rig check. The
    verdict is the smallest drift within two standard errors; a pass the sync cannot tell
    apart from the limit is a warn that says how to resolve it."""
    from batak.board.check import THRESHOLDS

    rule, unit = THRESHOLDS["abs_drift_ppm"]

    def drift_verdict(drift_ppm, se_ppm):
        return rule.judge(abs(drift_ppm), unit, se_ppm)

    assert drift_verdict(1500.0, 1000.0)["verdict"] == "warn"  # -500..3500 ppm: can't tell
    assert drift_verdict(1500.0, 100.0)["verdict"] == "fail"  # 1300..1700 ppm: no crystal
    assert drift_verdict(20.0, 5.0)["verdict"] == "pass"
    unsure = drift_verdict(20.0, 200.0)
    assert unsure["verdict"] == "warn" and "--sync-s" in unsure["why"]
    assert drift_verdict(1500.0, float("nan"))["verdict"] == "fail"  # no error bar: as is


def test_the_sync_reports_the_drift_it_can_resolve():
    """The slope's standard error shrinks with the sync's span: the same jitter over ten
    times the span resolves the drift ten times better."""
    import numpy as np

    from batak.board.timesync import SyncSample, estimate

    rng = np.random.default_rng(0)

    def sync(span_s: float):
        t = np.linspace(0.0, span_s, 80)
        board = (t + 0.001) * 1e6 * (1 + 30e-6) + rng.normal(0, 200, t.size)
        return estimate([SyncSample(a, a + 0.002, int(b)) for a, b in zip(t, board,
                                                                         strict=True)])

    short, long = sync(0.5), sync(5.0)
    assert 5 < short.drift_se_ppm / long.drift_se_ppm < 20
    assert abs(long.drift_ppm - 30) < 4 * long.drift_se_ppm
