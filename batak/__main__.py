"""``python -m batak`` runs the CLI."""

from batak.cli import main

main()
