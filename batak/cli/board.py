"""``batak board``: serve a virtual board on a pty, check a real (or virtual) board."""

from __future__ import annotations

import json

import typer

app = typer.Typer(help="Target board: a virtual board on a pty, and a rig check.",
                  no_args_is_help=True)


@app.command("virtual")
def virtual(
    latency_ms: float = typer.Option(0.5, help="Link latency each way, in ms."),
    jitter_ms: float = typer.Option(0.0, help="Extra delay uniform in [0, jitter], in ms."),
    corrupt: float = typer.Option(0.0, min=0.0, max=1.0, help="Probability a frame is corrupted."),
    drop: float = typer.Option(0.0, min=0.0, max=1.0, help="Probability a frame is dropped."),
    seed: int = typer.Option(0, help="Seed of the link's randomness."),
    start_us: int = typer.Option(
        0, min=0, help="Board clock at start, in us (near 2**32 tests the wrap)."),
    boot_count: int = typer.Option(1, min=0, max=65535, help="Boot counter reported in HELLO."),
) -> None:
    """Serve a virtual board behind a pseudo-terminal until stopped.

    Prints 'pty PATH' first; reads control commands (press, prox, reflex, stick,
    reset, quit) on standard input and reports onsets and hits on standard output.
    It serves until 'quit' or a signal (Ctrl-C, SIGTERM): a closed standard input
    only ends the commands.
    """
    from batak.board.pty import PtyBoard
    from batak.board.virtual import BoardWorld, LinkModel

    link = LinkModel(latency_ms / 1000, jitter_ms / 1000, corrupt, drop)
    world = BoardWorld(boot_count=boot_count, start_us=start_us, down=link, up=link, seed=seed)
    try:
        PtyBoard(world).serve()
    except KeyboardInterrupt:
        pass


@app.command("check")
def check(
    port: str = typer.Option(..., help="Serial device or pyserial URL of the board, or "
                             "'virtual' for the virtual board."),
    pings: int = typer.Option(200, min=10, help="Round trips to measure."),
    sync_s: float = typer.Option(5.0, min=0.5, help="Seconds over which clock drift is measured."),
    as_json: bool = typer.Option(False, "--json", help="Print the figures as JSON."),
) -> None:
    """Rig check: handshake and versions, latency, clock drift, link counters, light test.

    Each figure is shown with its threshold and pass / warn / fail; the exit code is 1
    when any fails."""
    from batak.board.check import check_board, render_check

    report = check_board(port, pings=pings, sync_s=sync_s)
    if as_json:
        typer.echo(json.dumps(report, indent=2))
    else:
        render_check(report)
    if report["verdict"] == "fail":
        raise typer.Exit(1)
