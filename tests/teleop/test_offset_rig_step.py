import math

import numpy as np
import pytest

from batak.errors import ConfigError
from batak.teleop.offset import format_offsets, orientation_offsets
from batak.teleop.rig import DEFAULT_RIG, load_rig
from batak.teleop.step_response import compare_with_human, robot_step_responses, step_metrics


def test_orientation_offset_table(rig):
    rows = orientation_offsets(rig.human, rig.robot, rig.linkage, gimbals=("yaw_roll",))
    table = {(r["theta_h2_deg"], r["mapping"]): r for r in rows}
    assert len(rows) == 6
    for roll in (45.0, 0.0):
        assert table[(roll, "task3d")]["offset_3d_deg"] < 0.05  # the 3-D mapping removes it
        assert table[(roll, "task3d")]["max_gap_nd"] < 2e-3  # encoder counts
        assert table[(roll, "joint")]["offset_3d_deg"] > 1.0
        assert table[(roll, "task")]["offset_3d_deg"] > 1.0
    # the joint mapping's offset is larger with the arm abducted, as in the paper
    assert table[(45.0, "joint")]["offset_3d_deg"] > table[(0.0, "joint")]["offset_3d_deg"]
    assert "task3d" in format_offsets(rows)


def test_default_rig_loads_and_robot_is_smaller_with_shorter_forearm():
    rig = load_rig(DEFAULT_RIG)
    assert 0.5 <= rig.robot.length / rig.human.length <= 0.6
    assert rig.robot.forearm < rig.robot.upper and rig.human.forearm > rig.human.upper
    assert rig.loop.publish_every == 5


def test_rig_errors_name_file_key_and_allowed(tmp_path):
    text = DEFAULT_RIG.read_text().replace('kind = ["xm540_w270", "xm540_w270"',
                                           'kind = ["xm430", "xm540_w270"')
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ConfigError) as e:
        load_rig(p)
    msg = str(e.value)
    assert str(p) in msg and "robot.actuators.kind" in msg and "mini_cheetah" in msg
    p.write_text(DEFAULT_RIG.read_text().replace("rate_hz = 1000", "rate_hz = 5"))
    with pytest.raises(ConfigError, match=r"loop\.rate_hz"):
        load_rig(p)
    p.write_text("not = [toml")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_rig(p)
    with pytest.raises(ConfigError, match=r"missing\.toml: rig file not found"):
        load_rig(tmp_path / "missing.toml")


def test_step_metrics_of_a_known_second_order_response():
    wn, zeta = 40.0, 0.5
    t = np.linspace(0, 1, 20001)
    wd = wn * math.sqrt(1 - zeta**2)
    y = 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t)
                                      + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t))
    m = step_metrics(t, y, 0.0, 1.0)
    assert math.isclose(m.overshoot, math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2)),
                        rel_tol=1e-3)
    assert math.isclose(m.rise_time, 1.8 / wn * 0.91, rel_tol=0.15)  # textbook approximation
    assert 3.0 / (zeta * wn) * 0.6 < m.settling_time < 4.6 / (zeta * wn) * 1.2


def test_robot_step_responses_and_human_comparison(rig):
    robot = robot_step_responses(rig)
    assert set(robot) == {"yaw", "roll", "pitch", "elbow"}
    for m in robot.values():
        assert 0 < m.rise_time < 0.2 and m.overshoot < 0.2
    slow = {k: [type(v)(v.rise_time * 2, 0.0, v.settling_time * 2, v.amplitude)]
            for k, v in robot.items()}
    cmp = compare_with_human(robot, slow)
    assert all(v["matches_or_beats"] for v in cmp.values())
