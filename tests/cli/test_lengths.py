"""One rule for arm lengths: a subject file and ``batak subject add`` accept the same ones,
and refuse the others in the same words (``tomlread``'s, the option where the key stands)."""

import pytest
from typer.testing import CliRunner

from batak.builtin import SUBJECTS_DIR
from batak.cli import app
from batak.errors import ConfigError
from batak.sim.subject_file import LENGTHS_M, load_subject

OPTION = {"l1_m": "--l1", "upper_arm_m": "--upper-arm", "forearm_m": "--forearm"}
S01 = (SUBJECTS_DIR / "S01.toml").read_text()
VALID = {"l1_m": 0.06, "upper_arm_m": 0.27, "forearm_m": 0.33}


def _add(tmp_path, lengths):
    db = str(tmp_path / "s.sqlite")
    runner = CliRunner()
    assert runner.invoke(app, ["init", "--protocol", "short", "--db", db]).exit_code == 0
    args = [a for key, v in lengths.items() for a in (OPTION[key], str(v))]
    return runner.invoke(app, ["subject", "add", "P01", *args, "--db", db])


def _file(tmp_path, key, value):
    text = "\n".join(f"{key} = {value}" if line.startswith(f"{key} =") else line
                     for line in S01.splitlines())
    path = tmp_path / "S01.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("key", sorted(LENGTHS_M))
@pytest.mark.parametrize("side", ["below", "above"])
def test_file_and_options_refuse_the_same_lengths(tmp_path, key, side):
    lo, hi = LENGTHS_M[key]
    value = round(lo - 0.01 if side == "below" else hi + 0.01, 3)
    with pytest.raises(ConfigError) as err:
        load_subject(_file(tmp_path, key, value))
    result = _add(tmp_path, {**VALID, key: value})
    assert result.exit_code != 0
    in_file = str(err.value).split(f"key 'anthropometrics.{key}': ")[1]
    assert in_file == f"expected a number in [{lo:g}, {hi:g}] m, got {value!r}"
    # the same words for the option, with the option where the file's key stands
    assert str(result.exception) == f"batak subject add: option '{OPTION[key]}': {in_file}"


@pytest.mark.parametrize("key", sorted(LENGTHS_M))
def test_file_and_options_accept_the_bounds(tmp_path, key):
    hi = LENGTHS_M[key][1]
    assert getattr(load_subject(_file(tmp_path, key, hi)).anthropometrics, key) == hi
    result = _add(tmp_path, {**VALID, key: hi})
    assert result.exit_code == 0, result.output
