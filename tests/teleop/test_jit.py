"""batak.jit: compiled functions cached per source version, and importable without any
writable cache directory."""

import os
import subprocess
import sys

import pytest

from batak import jit


def test_cache_is_named_after_the_sources_it_compiles():
    assert jit.source_tag() == jit.source_tag()
    assert jit.source_tag(("teleop/arm.py",)) != jit.source_tag(("teleop/arm.py", "jit.py"))
    where = jit.cache_dir()
    if where:  # a writable cache here: named after the tag
        assert where.endswith(f"numba-{jit.source_tag()}") and os.access(where, os.W_OK)


@pytest.mark.slow
def test_kinematics_compile_with_no_writable_cache_anywhere():
    """A read-only install, a read-only home and temp: compiled, just not cached."""
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    code = ("import pathlib\n"
            "def refuse(self, *a, **k):\n"
            "    raise PermissionError(13, 'read-only', str(self))\n"
            "pathlib.Path.mkdir = refuse\n"
            "import batak.jit as j, math, numpy as np\n"
            "from batak.teleop import arm\n"
            "g = arm.ArmGeometry(0.05, 0.3, 0.33, math.radians(150))\n"
            "th = arm.ik_position_batch(g, np.full((2, 3), 0.2), 0.3)\n"
            "print(repr(j._CACHE_DIR), np.allclose(th[0], arm.ik_position(g, (0.2,) * 3, 0.3)))\n")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["''", "True"]


def test_the_temporary_cache_cannot_shadow_the_package():
    """Falling back to the temp dir must not create an importable folder named batak."""
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["XDG_CACHE_HOME"] = "/proc/no-cache"  # not writable: the temp dir is used
    code = "import batak.jit as j; print(j._CACHE_DIR)"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    where = out.stdout.strip()
    parent = os.path.basename(os.path.dirname(where))
    assert where and not parent.isidentifier(), where


def test_the_temporary_cache_is_per_user_where_there_is_no_uid(tmp_path, monkeypatch):
    """Windows has no os.getuid: the temp fallback is named after the login name."""
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", "/proc/no-cache")  # not writable: the temp dir
    monkeypatch.setattr(jit.tempfile, "gettempdir", lambda: str(tmp_path))
    monkeypatch.delattr(os, "getuid")
    monkeypatch.setattr(jit.getpass, "getuser", lambda: "ada")
    where = jit.cache_dir()
    assert where == str(tmp_path / "batak-cache-ada" / f"numba-{jit.source_tag()}")
