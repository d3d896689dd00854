"""``batak protocol list``: the built-in protocols, and where they come from."""

from __future__ import annotations

import typer

from batak.cli.common import console

app = typer.Typer(help="The protocols batak ships with.", no_args_is_help=True)


@app.command("list")
def protocol_list() -> None:
    """List the built-in protocols (found by name) and the folder they are read from."""
    from batak.engine.protocol import PROJECT_PROTOCOLS, known_protocols, load_protocol

    console.print(f"built-in protocols, in {PROJECT_PROTOCOLS}:")
    for name in known_protocols():
        console.print(f"  {name:10} {load_protocol(name).description}", soft_wrap=True)
    console.print("A protocol of your own is given by its path (--protocol mine.toml).")
