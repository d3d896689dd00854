"""The bumpless mapping switch (``teleop.blend``): from the old mapping's command to the new
one's in ``blend_time_s``, never faster than ``blend_rate_rad_s``, ending on the new one."""

import numpy as np
import pytest

from batak.teleop.blend import Blend, BlendTerms, blend_tick
from batak.teleop.mappings import make_mapping
from batak.teleop.rig import load_rig

Q = BlendTerms(step=0.01, max_step=0.002)  # 100 ticks; at most 2 mrad a tick


def _run(old, new, alpha=0.0):
    out = []
    while True:
        alpha, cmd = blend_tick(Q, alpha, old, new)
        out.append(cmd)
        if alpha >= 1.0:
            return out


def test_a_near_switch_takes_the_blend_time_and_ends_on_the_new_command():
    old, new = (0.0, 0.0, 0.0, 0.0), (0.1, -0.05, 0.0, 0.02)  # 0.1 rad * 0.01 <= 2 mrad
    out = _run(old, new)
    assert len(out) == 100 and out[-1] is new
    assert out[0] == pytest.approx((0.001, -0.0005, 0.0, 0.0002))
    steps = np.abs(np.diff(np.array([old, *out]), axis=0)).max(axis=1)
    assert np.allclose(steps, 0.001)


def test_a_far_switch_is_rate_limited():
    old, new = (0.0, 0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0)
    out = _run(old, new)
    assert len(out) == 500  # 1 rad at 2 mrad a tick
    steps = np.abs(np.diff(np.array([old, *out]), axis=0)).max(axis=1)
    assert steps.max() <= Q.max_step + 1e-15


def test_blend_over_arrays_is_the_tick_by_tick_blend():
    rig = load_rig()
    joint = make_mapping("joint", rig.human, rig.robot)
    task = make_mapping("task", rig.human, rig.robot)
    th = np.tile([0.1, 0.4, 0.9, 1.0], (400, 1)) + np.linspace(0, 0.2, 400)[:, None]
    b = Blend(joint, task, Q, 0.25)
    cmd, alpha_before, end = b.commands(th)
    alpha = 0.25
    for k, row in enumerate(th):
        assert alpha_before[k] == (alpha if k < end else 1.0)
        alpha, want = blend_tick(Q, alpha, joint.command(row), task.command(row))
        np.testing.assert_allclose(cmd[k], want, rtol=0, atol=1e-15)
        if alpha >= 1.0:
            assert k == end
            break
    assert end < len(th) and np.array_equal(cmd[end:], task.command_batch(th)[end:])
