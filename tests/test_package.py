"""The package carries its data: the built-in protocols and subjects, from any folder and in
the wheel."""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from importlib.resources import files
from pathlib import Path

from typer.testing import CliRunner

from batak.cli import app
from batak.engine.protocol import known_protocols, load_protocol
from batak.sim.subject_file import load_subjects

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ("protocols", "subjects")
"""The checkout's folders that go into the wheel as ``batak.protocols`` and ``batak.subjects``."""


def _checkout_files(folder: str) -> set[str]:
    return {p.name for p in (ROOT / folder).iterdir()
            if p.is_file() and p.suffix in (".toml", ".py")}


def test_builtin_files_are_package_resources_found_from_any_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # no protocols/ or subjects/ here
    for folder in SHIPPED:
        assert {p.name for p in files(f"batak.{folder}").iterdir()} >= _checkout_files(folder)
    assert known_protocols() == ("short", "wang2021")
    assert load_protocol("wang2021").name
    assert [s.code for s in load_subjects(files("batak.subjects"))] == [
        f"S0{i}" for i in range(1, 7)]


def test_protocol_list_names_the_builtin_protocols_and_their_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = CliRunner().invoke(app, ["protocol", "list"])
    assert result.exit_code == 0, result.output
    assert str(files("batak.protocols")) in result.output
    for name in ("wang2021", "short"):
        assert f"  {name} " in result.output
    assert "rig_default" not in result.output


def test_an_unknown_protocol_lists_the_builtin_ones_and_where_they_are(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = CliRunner().invoke(app, ["init", "--protocol", "wang2022",
                                      "--db", str(tmp_path / "s.sqlite")])
    assert result.exit_code != 0
    message = str(result.exception) + result.output
    assert "short, wang2021" in message and str(files("batak.protocols")) in message


def test_the_wheel_carries_every_builtin_protocol_subject_and_module(tmp_path):
    """Built from a copy of the sources (the checkout gets no build/ folder)."""
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    for folder in ("batak", *SHIPPED, "firmware"):
        shutil.copytree(ROOT / folder, src / folder,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "build"))
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w",
                    str(tmp_path / "dist"), str(src)], check=True, timeout=600)
    (wheel,) = (tmp_path / "dist").glob("batak-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for folder in SHIPPED:
        for name in _checkout_files(folder):
            assert f"batak/{folder}/{name}" in names
    firmware = ROOT / "firmware"  # its sources, so that the emulated board builds anywhere
    for path in firmware.rglob("*"):
        if (path.is_file() and not path.name.startswith(".")
                and not {"build", "__pycache__"} & set(path.parts)):
            assert f"batak/firmware/{path.relative_to(firmware).as_posix()}" in names
    package = ROOT / "batak"
    for path in package.rglob("*"):
        if path.is_file() and "__pycache__" not in path.parts and path.suffix != ".pyc":
            assert f"batak/{path.relative_to(package).as_posix()}" in names
