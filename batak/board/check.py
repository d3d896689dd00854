"""``batak board check``: what a lab wants to know about a board before a session."""

from __future__ import annotations

import numpy as np
from rich.console import Console
from rich.table import Table

from batak.board import messages as m
from batak.board.client import BoardClient
from batak.clock import WallClock


def check_board(port: str, pings: int = 200, sync_s: float = 5.0) -> dict:
    """Handshake, round trips, drift, counters and a light test of every target."""
    clock = WallClock()
    with BoardClient.for_url(port, clock) as client:
        hello = client.hello
        rtts = [s.rtt_s * 1e6 for _ in range(pings) if (s := client.ping()) is not None]
        est = client.sync(n=40, spacing_s=sync_s / 40)
        lights = []
        for i, name in enumerate(m.TARGETS[: hello.n_targets]):
            client.command(m.SetLeds(1 << i))
            lights.append({"target": name, "led_on": client.status().leds == 1 << i})
        client.command(m.SetLeds(0))
        st = client.stats
        return {
            "port": port,
            "protocol": hello.protocol,
            "firmware": f"{hello.fw_major}.{hello.fw_minor}.{hello.fw_patch}",
            "board_id": f"{hello.board_id:08x}",
            "n_targets": hello.n_targets,
            "boot_count": hello.boot_count,
            "rtt_us_min": float(np.min(rtts)) if rtts else None,
            "rtt_us_median": float(np.median(rtts)) if rtts else None,
            "rtt_us_p99": float(np.percentile(rtts, 99)) if rtts else None,
            "pongs_lost": pings - len(rtts),
            "drift_ppm": est.drift_ppm,
            "sync_residual_us": est.residual_us,
            "frames": st.frames,
            "frame_errors": st.frame_errors,
            "resend_requests": st.resend_requests,
            "command_retries": st.command_retries,
            "frames_lost": st.frames_lost,
            "lights": lights,
            "light_test_ok": all(x["led_on"] for x in lights),
        }


def render_check(report: dict) -> None:
    table = Table(title=f"board check {report['port']}")
    table.add_column("item")
    table.add_column("value", justify="right")
    for key, value in report.items():
        if key in ("port", "lights"):
            continue
        table.add_row(key, f"{value:,.1f}" if isinstance(value, float) else str(value))
    for light in report["lights"]:
        table.add_row(f"light {light['target']}", "on" if light["led_on"] else "NOT ON")
    Console(markup=False, emoji=False).print(table)  # the port is the user's text
