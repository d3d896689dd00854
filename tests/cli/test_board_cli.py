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
