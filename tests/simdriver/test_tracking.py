"""The simulated robot's tracking and the two remedies measured for it (batak/sim/ASSUMPTIONS.md,
"Known differences"): why test_findings.py's path comparison with the robot is an expected
failure. Each test holds one statement of that section; tests/simdriver/tracking.py prints the
figures."""

import pytest

from tests.simdriver.tracking import STROKES, learnt, planned, rig_for, tracking, with_gains


@pytest.fixture(scope="module")
def sims():
    return {m: rig_for("S01", m) for m in ("joint", "task")}


def test_the_robot_overshoots_and_bows_a_stroke_planned_straight_for_it(sims):
    for mapping, sim in sims.items():
        for a, b in STROKES:
            m = tracking(sim, planned(sim, a, b))
            assert m["overshoot_pct"] > 3.0 and m["bow_pct"] > 1.0, (mapping, a, b, m)
            assert m["robot"] > 1.05 and m["fist"] < 1.002, (mapping, a, b, m)


def test_the_overshoot_is_the_lagged_velocity_feed_forward(sims):
    """Kd times the 3 Hz approximator's phi_dot_cmd keeps pushing after the command stops:
    without it (a cutoff far below the strokes) the robot stops short and lags instead."""
    import dataclasses

    sim = sims["joint"]
    rig = dataclasses.replace(sim.rig, loop=dataclasses.replace(sim.rig.loop,
                                                                velocity_cutoff_hz=1e-3))
    for a, b in STROKES:
        fist = planned(sim, a, b)
        with_ff, without = tracking(sim, fist), tracking(sim, fist, rig)
        assert without["overshoot_pct"] < 0.0 < with_ff["overshoot_pct"] - 3.0
        assert without["lag_ms"] > with_ff["lag_ms"] + 10


def test_route_b_stiffer_gains_leave_the_robots_path_the_less_straight(sims):
    """Even at 16 times every kp (kd for the same damping ratio, or underdamped at 0.5) the
    robot's path over chord stays above the fist's: the feed-forward's overshoot shrinks only
    as kd / kp, the safety layer's rate limits remain."""
    sim = sims["joint"]
    for a, b in STROKES:
        fist = planned(sim, a, b)
        for zeta in (None, 0.5):
            m = tracking(sim, fist, with_gains(sim.rig, 16, zeta))
            assert m["robot"] > m["fist"] + 0.01, (a, b, zeta, m)


def test_route_a_a_learnt_compensation_bends_the_fist_under_both_mappings(sims):
    """A subject who learns to lead and brake the command makes the robot's path the straighter
    one, but under the task mapping as much as under the joint mapping: the fist's bend is then
    the compensation's (0.3-2 % of the chord), not the mapping's (0.1 %)."""
    for a, b in (("TR", "BR"), ("TL", "TR")):
        m = {k: tracking(s, learnt(s, planned(s, a, b))[0]) for k, s in sims.items()}
        for mapping in ("joint", "task"):
            assert m[mapping]["robot"] < 1.001 < m[mapping]["fist"] - 0.002, (a, b, m)
        gap = {k: v["fist"] - v["robot"] for k, v in m.items()}
        assert gap["task"] > 0.7 * gap["joint"], (a, b, m)
