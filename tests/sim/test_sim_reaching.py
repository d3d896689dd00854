"""Minimum-jerk paths, Fitts' law and proximity-sphere entry times."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from batak.sim.reaching import MinJerkPath, fitts_duration, inside_sphere, min_jerk_shape


def random_path(rng):
    start = rng.uniform(-0.5, 0.5, 3)
    end = start + rng.uniform(-0.5, 0.5, 3)
    return MinJerkPath(start, end, float(rng.uniform(0.15, 0.8)))


def stepwise_first_inside(path, center, r, rate_hz, t0):
    """The reference: what a per-tick loop does, one position at a time."""
    k = math.ceil(t0 * rate_hz - 1e-9)
    while k / rate_hz <= t0 + path.duration_s + 1.0 / rate_hz:
        if inside_sphere(path.position(k / rate_hz - t0), center, r):
            return k / rate_hz
        k += 1
    return None


def test_endpoints_and_zero_velocity_at_ends():
    p = MinJerkPath((0.1, 0.2, -0.3), (0.5, -0.1, 0.2), 0.4)
    np.testing.assert_allclose(p.position(0.0), p.start)
    np.testing.assert_allclose(p.position(0.4), p.end)
    np.testing.assert_allclose(p.position(-1.0), p.start)
    np.testing.assert_allclose(p.position(9.0), p.end)
    np.testing.assert_allclose(p.velocity(0.0), 0.0, atol=1e-12)
    np.testing.assert_allclose(p.velocity(0.4), 0.0, atol=1e-12)


def test_peak_speed_is_1_875_D_over_T_at_midpoint():
    p = MinJerkPath((0, 0, 0), (0.3, 0.4, 0.0), 0.5)  # D = 0.5 m
    t = np.linspace(0, 0.5, 10_001)
    speed = np.linalg.norm(p.velocity(t), axis=1)
    assert speed.max() == pytest.approx(1.875 * 0.5 / 0.5, rel=1e-6)
    assert t[speed.argmax()] == pytest.approx(0.25, abs=1e-4)
    assert p.peak_speed == pytest.approx(1.875)


def test_velocity_is_the_derivative_of_position():
    p = random_path(np.random.default_rng(4))
    t = np.linspace(0.01, p.duration_s - 0.01, 50)
    h = 1e-6
    numeric = (p.position(t + h) - p.position(t - h)) / (2 * h)
    np.testing.assert_allclose(p.velocity(t), numeric, atol=1e-6)


def test_path_is_straight_and_monotone():
    p = MinJerkPath((0, 0, 0), (1.0, 0, 0), 1.0)
    x = p.position(np.linspace(0, 1, 1001))
    assert np.all(np.diff(x[:, 0]) >= 0)
    np.testing.assert_allclose(x[:, 1:], 0.0)
    assert min_jerk_shape(0.5) == pytest.approx(0.5)


def test_fitts_monotonic_in_distance_and_width():
    d = np.linspace(0.0, 1.0, 50)
    mt = [fitts_duration(x, 0.06, 0.05, 0.1) for x in d]
    assert mt[0] == pytest.approx(0.05)
    assert np.all(np.diff(mt) > 0)
    assert fitts_duration(0.4, 0.03, 0.05, 0.1) > fitts_duration(0.4, 0.06, 0.05, 0.1)
    assert fitts_duration(0.3, 0.1, 0.05, 0.1) == pytest.approx(0.05 + 0.1 * 2.0)


def test_sample_covers_whole_movement_at_loop_rate():
    p = MinJerkPath((0, 0, 0), (0.3, 0, 0), 0.3)
    times, pos = p.sample(1000.0, t0=1.2345)
    assert times[0] == pytest.approx(1.235)
    assert times[-1] >= 1.2345 + 0.3
    assert np.all(np.diff(times) == pytest.approx(1e-3))
    np.testing.assert_allclose(pos, p.position(times - 1.2345))


@given(seed=st.integers(0, 2**32 - 1))
@settings(max_examples=60, deadline=None)
def test_entry_time_matches_dense_stepwise_check(seed):
    rng = np.random.default_rng(seed)
    p = random_path(rng)
    center = p.end + rng.normal(0, 0.02, 3)
    r = float(rng.uniform(0.01, 0.06))
    te = p.entry_time(center, r)
    # 1 MHz scan of every tick (vectorised): the first inside tick is within 1 us of te.
    ticks = np.arange(0, math.ceil(p.duration_s * 1e6) + 1) / 1e6
    inside = np.flatnonzero(inside_sphere(p.position(ticks), center, r))
    tk = float(ticks[inside[0]]) if inside.size else None
    if te is None:
        assert tk is None
    else:
        assert tk is not None
        assert te - 1e-9 <= tk <= te + 1e-6 + 1e-9


@given(seed=st.integers(0, 2**32 - 1))
@settings(max_examples=60, deadline=None)
def test_fast_path_and_1khz_loop_report_the_same_tick(seed):
    rng = np.random.default_rng(seed)
    p = random_path(rng)
    center = p.start + rng.uniform(0, 1) * p.displacement + rng.normal(0, 0.03, 3)
    r = float(rng.uniform(0.005, 0.05))
    t0 = float(rng.uniform(0, 5))
    assert p.first_sample_inside(center, r, 1000.0, t0) == stepwise_first_inside(
        p, center, r, 1000.0, t0
    )


def test_entry_time_cases():
    p = MinJerkPath((0, 0, 0), (1, 0, 0), 1.0)
    assert p.entry_time((0.01, 0, 0), 0.05) == 0.0  # starts inside
    assert p.entry_time((0.5, 1.0, 0), 0.05) is None  # passes far away
    te = p.entry_time((1.0, 0, 0), 0.5)  # enters at the half-way point
    assert te == pytest.approx(0.5, abs=1e-12)
    assert p.entry_time((0.5, 0.05, 0.0), 0.05) == pytest.approx(0.5, abs=1e-6)  # tangent


def test_bad_inputs_raise():
    with pytest.raises(ValueError):
        MinJerkPath((0, 0), (1, 0, 0), 1.0)
    with pytest.raises(ValueError):
        MinJerkPath((0, 0, 0), (1, 0, 0), 0.0)
    with pytest.raises(ValueError):
        fitts_duration(0.3, 0.0, 0.05, 0.1)
