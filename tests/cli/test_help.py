"""Every command has help text, and --version answers."""

import typer
from typer.testing import CliRunner

from batak import __version__
from batak.cli import app

runner = CliRunner()


def _commands(group, prefix=()):
    for name, cmd in group.commands.items():
        yield (*prefix, name), cmd
        if hasattr(cmd, "commands"):
            yield from _commands(cmd, (*prefix, name))


def test_every_command_has_help_text():
    root = typer.main.get_command(app)
    found = list(_commands(root))
    assert len(found) >= 4
    for path, cmd in found:
        assert (cmd.help or "").strip(), f"'batak {' '.join(path)}' has no help text"
        result = runner.invoke(app, [*path, "--help"])
        assert result.exit_code == 0, (path, result.output)
        for param in cmd.params:
            if param.param_type_name == "option" and not param.hidden and param.name != "help":
                assert (param.help or "").strip(), f"option {param.name} of {path} has no help"


def test_version():
    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0 and result.output.strip() == f"batak {__version__}"
