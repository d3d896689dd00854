"""``batak board check``: what a lab wants to know about a board before a session, and
whether each figure is good enough (pass), worth a look (warn) or unfit (fail).

Reaction times come from the board's clock, so the link's latency never enters them;
it delays what the host commands (the next Seq light, a cancel) and the clock sync.
The thresholds say so: USB serial answers in well under 1 ms, and the tests run at
1 kHz, so a median round trip over 1 ms is worth a look and one over 5 ms is unfit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from rich.console import Console
from rich.table import Table

from batak.board import messages as m
from batak.board.client import BoardClient
from batak.clock import WallClock


@dataclass(frozen=True, slots=True)
class Threshold:
    """``value <= pass_max``: pass; ``<= warn_max``: warn; above: fail."""

    pass_max: float
    warn_max: float
    why: str
    resolve: str = ""
    """For a figure measured with an error: what measures it better."""

    def verdict(self, value: float | None) -> str:
        if value is None or not np.isfinite(value):
            return "fail"
        return "pass" if value <= self.pass_max else "warn" if value <= self.warn_max \
            else "fail"

    def text(self, unit: str) -> str:
        return f"pass <= {self.pass_max:g}{unit}, warn <= {self.warn_max:g}{unit}"

    def judge(self, value: float | None, unit: str, se: float | None = None) -> dict:
        """The verdict's fields for a figure; with its standard error ``se``, judged by what
        the measurement resolved: the verdict of the smallest value within two standard
        errors (a sync of half a second on a busy host measures a good crystal's drift to
        +-1000 ppm or worse, which is no sign of a missing crystal), and a pass it cannot
        tell from more than the pass limit is a warn that says so."""
        out = {"threshold": self.text(unit), "verdict": self.verdict(value), "why": self.why}
        if value is None or not np.isfinite(value) or se is None or not np.isfinite(se):
            return out
        low, high = max(0.0, value - 2 * se), value + 2 * se
        out.update(uncertainty=2 * se, verdict=self.verdict(low),
                   threshold=out["threshold"] + ", judged on the value less two standard "
                                                "errors")
        if out["verdict"] == "pass" and high > self.pass_max:
            out.update(verdict="warn", why=f"the measurement was too short or jittery to tell "
                                           f"(+-{2 * se:.0f}{unit}): {self.resolve}")
        return out


THRESHOLDS: dict[str, tuple[Threshold, str]] = {
    # A good USB serial link: under 1 ms each way, plus a frame's 0.87 ms on the wire each way
    # at 115200 baud, so 2-3 ms there and back. Reaction times never depend on it (board
    # clock); commands (the next Seq light) wait on it.
    "rtt_us_median": (Threshold(3000, 10000, "commands (the next Seq light) wait on it"), " us"),
    "rtt_us_p99": (Threshold(5000, 20000, "the slowest commands"), " us"),
    "pongs_lost_pct": (Threshold(0, 1, "a lossy link: resends, later lights"), " %"),
    "abs_drift_ppm": (Threshold(100, 1000, "a crystal is within 50 ppm; the host corrects "
                                           "drift, but over 0.1 % the board has no crystal",
                                "a longer --sync-s resolves it"),
                      " ppm"),
    "sync_residual_us": (Threshold(500, 2000, "how well board and host times align"), " us"),
    "frame_errors_pct": (Threshold(0, 1, "corrupted frames: cable, ground, baud rate"), " %"),
    "frames_lost": (Threshold(0, 0, "a lost frame may be a lost hit"), ""),
    "command_retries": (Threshold(0, 5, "commands that had to be sent again"), ""),
    "resend_requests": (Threshold(0, 5, "frames the host had to ask for again"), ""),
}


def board_client(port: str, clock) -> tuple[BoardClient, object | None]:
    """The client for a port name, and the virtual board when the name is 'virtual' (the
    in-process virtual board on ``clock``); any other name is a serial port or URL."""
    if port != "virtual":
        return BoardClient.for_url(port, clock), None
    from batak.board.virtual import BoardWorld, VirtualBoard, VirtualPort

    vboard = VirtualBoard(clock, BoardWorld())
    return BoardClient(lambda: VirtualPort(vboard, clock), clock), vboard


def check_board(port: str, pings: int = 200, sync_s: float = 5.0) -> dict:
    """Handshake, round trips, drift, counters and a light test of every target, each
    figure with its threshold and verdict (``report["verdicts"]``, ``report["verdict"]``)."""
    clock = WallClock()
    client, _ = board_client(port, clock)
    with client:
        hello = client.hello
        rtts = [s.rtt_s * 1e6 for _ in range(pings) if (s := client.ping()) is not None]
        est = client.sync(n=40, spacing_s=sync_s / 40)
        lights = []
        for i, name in enumerate(m.TARGETS[: hello.n_targets]):
            client.command(m.SetLeds(1 << i))
            lights.append({"target": name, "led_on": client.status().leds == 1 << i})
        client.command(m.SetLeds(0))
        st = client.stats
        report = {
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
            "drift_se_ppm": est.drift_se_ppm,
            "sync_residual_us": est.residual_us,
            "frames": st.frames,
            "frame_errors": st.frame_errors,
            "resend_requests": st.resend_requests,
            "command_retries": st.command_retries,
            "frames_lost": st.frames_lost,
            "lights": lights,
            "light_test_ok": all(x["led_on"] for x in lights),
        }
    report["verdicts"] = verdicts(report, pings)
    report["verdict"] = worst(v["verdict"] for v in report["verdicts"])
    return report


def verdicts(report: dict, pings: int) -> list[dict]:
    """Each judged figure: its value, its threshold and pass / warn / fail."""
    figures = {
        "rtt_us_median": report["rtt_us_median"],
        "rtt_us_p99": report["rtt_us_p99"],
        "pongs_lost_pct": 100 * report["pongs_lost"] / pings,
        "abs_drift_ppm": abs(report["drift_ppm"]),
        "sync_residual_us": report["sync_residual_us"],
        "frame_errors_pct": 100 * report["frame_errors"] / max(report["frames"], 1),
        "frames_lost": report["frames_lost"],
        "command_retries": report["command_retries"],
        "resend_requests": report["resend_requests"],
    }
    errors = {"abs_drift_ppm": report.get("drift_se_ppm")}  # what the sync resolved
    out = []
    for item, value in figures.items():
        rule, unit = THRESHOLDS[item]
        out.append({"item": item, "value": value, **rule.judge(value, unit, errors.get(item))})
    out.append({"item": "n_targets", "value": report["n_targets"], "threshold": "6",
                "verdict": "pass" if report["n_targets"] == m.N_TARGETS else "fail",
                "why": "the protocol's six targets"})
    for light in report["lights"]:
        out.append({"item": f"light {light['target']}", "value": light["led_on"],
                    "threshold": "on when told", "why": "the LED answers",
                    "verdict": "pass" if light["led_on"] else "fail"})
    return out


def worst(verdicts) -> str:
    order = ("pass", "warn", "fail")
    return max(verdicts, key=order.index, default="pass")


def render_check(report: dict) -> None:
    table = Table(title=f"board check {report['port']}: {report['verdict']}")
    for column, justify in (("item", "left"), ("value", "right"), ("threshold", "left"),
                            ("verdict", "left")):
        table.add_column(column, justify=justify)
    for key in ("protocol", "firmware", "board_id", "boot_count", "rtt_us_min", "frames"):
        value = report[key]
        table.add_row(key, f"{value:,.1f}" if isinstance(value, float) else str(value), "", "")
    for v in report["verdicts"]:
        value = v["value"]
        text = ("on" if value else "NOT ON") if isinstance(value, bool) else \
            f"{value:,.1f}" if isinstance(value, float) else str(value)
        style = {"pass": "green", "warn": "yellow", "fail": "bold red"}[v["verdict"]]
        table.add_row(v["item"], text, v["threshold"], v["verdict"], style=style)
    Console(markup=False, emoji=False).print(table)  # the port is the user's text
