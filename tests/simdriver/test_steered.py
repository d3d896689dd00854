"""A teleoperating subject steers the robot's end-effector (batak/sim/ASSUMPTIONS.md): its fist
follows the curve whose mapped robot end-effector moves straight; curved minimum-jerk paths."""

import dataclasses
import math

import numpy as np
import pytest

from batak.analysis.trajectories import straightness
from batak.sim.behaviour import SimulatedSubject
from batak.sim.driver import SimulatedRig
from batak.sim.reaching import MinJerkPath, inside_sphere
from tests.simdriver.tracking import rig_for

STROKES = (("TL", "BR"), ("TL", "TR"), ("BL", "TM"), ("TR", "BR"))


def _rig(mapping: str) -> SimulatedRig:
    return rig_for("S01", mapping)


def _with_share(subject: SimulatedSubject, share: float) -> SimulatedSubject:
    mv = dataclasses.replace(subject.params.movement, robot_path_share=share)
    return SimulatedSubject(dataclasses.replace(subject.params, movement=mv),
                            np.random.default_rng(0))


def _off_line(points: np.ndarray) -> float:
    """Largest distance of the points from the line through the first and the last."""
    d = points[-1] - points[0]
    d = d / np.linalg.norm(d)
    r = points - points[0]
    return float(np.max(np.linalg.norm(r - np.outer(r @ d, d), axis=1)))


@pytest.fixture(scope="module")
def rigs():
    return {m: _rig(m) for m in ("joint", "task")}


def _stroke(sim, subject, a, b):
    path = subject.path(sim.fist_targets[a], sim.fist_targets[b], 0.3, sim)
    fist = path.position(np.linspace(0.0, path.duration_s, 400))
    return path, fist, sim.robot_points(fist)


def test_steering_the_robot_straight_curves_the_fist_under_the_joint_mapping(rigs):
    sim = rigs["joint"]
    for a, b in STROKES:
        _, fist, robot = _stroke(sim, sim.subject, a, b)
        assert _off_line(robot) < 5e-6  # metres: the spline between 17 planned points
        assert _off_line(fist) > 2e-3
        assert straightness(fist) > straightness(robot)
        # planning the fist straight instead bends the robot's path, as before
        _, fist0, robot0 = _stroke(sim, _with_share(sim.subject, 0.0), a, b)
        assert _off_line(fist0) < 1e-12 and _off_line(robot0) > 1e-3


def test_under_the_task_mapping_fist_and_robot_move_alike(rigs):
    for a, b in STROKES:
        _, fj, _ = _stroke(rigs["joint"], rigs["joint"].subject, a, b)
        _, ft, rt = _stroke(rigs["task"], rigs["task"].subject, a, b)
        assert _off_line(rt) < 5e-6
        assert _off_line(ft) < 0.25 * _off_line(fj)


def test_a_steered_stroke_still_keeps_the_robots_pace(rigs):
    sim = rigs["joint"]
    path, _, _ = _stroke(sim, sim.subject, "TL", "BR")
    assert path.duration_s == pytest.approx(max(0.3, sim.pace(path.timed(1.0))), rel=1e-12)


def _curved(rng) -> MinJerkPath:
    start = rng.uniform(-0.3, 0.3, 3)
    end = start + rng.uniform(-0.3, 0.3, 3)
    u = np.linspace(0.0, 1.0, 9)
    via = start + np.multiply.outer(u, end - start) + np.outer(np.sin(math.pi * u),
                                                               rng.uniform(-0.05, 0.05, 3))
    via[0], via[-1] = start, end
    return MinJerkPath(start, end, float(rng.uniform(0.2, 0.7)), via)


def test_a_curved_path_rests_exactly_at_its_ends_and_its_velocity_is_the_derivative():
    rng = np.random.default_rng(3)
    for _ in range(20):
        p = _curved(rng)
        np.testing.assert_array_equal(p.position(-1.0), p.start)
        np.testing.assert_array_equal(p.position(p.duration_s), p.end)
        np.testing.assert_array_equal(p.position(p.duration_s + 5.0), p.end)
        t = np.linspace(0.01, p.duration_s - 0.01, 40)
        h = 1e-6
        numeric = (p.position(t + h) - p.position(t - h)) / (2 * h)
        np.testing.assert_allclose(p.velocity(t), numeric, atol=1e-6)
        np.testing.assert_allclose(p.velocity(np.array([0.0, p.duration_s])), 0.0, atol=1e-12)


def test_a_curved_paths_entry_time_is_the_first_time_it_is_inside():
    rng = np.random.default_rng(4)
    entered = 0
    for _ in range(40):
        p = _curved(rng)
        centre = p.position(rng.uniform(0.3, 1.0) * p.duration_s) + rng.normal(0, 0.01, 3)
        radius = float(rng.uniform(0.01, 0.04))
        te = p.entry_time(centre, radius)
        t = np.arange(0.0, p.duration_s, 1e-5)
        inside = inside_sphere(p.position(t), centre, radius)
        if te is None:
            assert not inside.any()
            continue
        entered += 1
        assert abs(te - t[np.argmax(inside)]) <= 1e-5
        # what a 1 kHz loop sees, tick for tick
        t0 = float(rng.uniform(0, 1))
        k = math.ceil(t0 * 1000 - 1e-9)
        while not inside_sphere(p.position(k / 1000 - t0), centre, radius):
            k += 1
        assert p.first_sample_inside(centre, radius, 1000.0, t0) == k / 1000
    assert entered > 20
