import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from batak.teleop.filters import VelocityApproximator
from batak.teleop.transmission import Transmission


def measured_gain(freq_hz, period=0.001, cutoff=3.0, seconds=6.0):
    """Amplitude of the steady-state velocity estimate for a unit sine, over the ideal |j w|."""
    f = VelocityApproximator(cutoff, period, n=1)
    t = np.arange(int(seconds / period)) * period
    x = np.sin(2 * math.pi * freq_hz * t)
    v = np.array([f.update((xi,))[0] for xi in x])
    tail = slice(len(t) // 2, None)  # after the transient
    # least-squares fit of a sinusoid at freq_hz
    A = np.column_stack([np.sin(2 * math.pi * freq_hz * t[tail]),
                         np.cos(2 * math.pi * freq_hz * t[tail])])
    coef, *_ = np.linalg.lstsq(A, v[tail], rcond=None)
    return np.hypot(*coef) / (2 * math.pi * freq_hz)


def test_velocity_approximator_is_minus_3db_at_3hz():
    g = measured_gain(3.0)
    assert abs(20 * math.log10(g) - (-3.0103)) < 0.05
    assert abs(20 * math.log10(measured_gain(0.3))) < 0.1  # a differentiator well below cutoff
    assert measured_gain(30.0) < 0.15  # and a low-pass well above it


def test_velocity_approximator_exact_for_ramp_and_batch_equals_scalar():
    f = VelocityApproximator(3.0, 0.001)
    x = np.outer(np.arange(5000) * 0.001, [1.0, -2.0, 0.5, 3.0])
    v = f.filter_batch(x)
    assert np.allclose(v[-1], [1.0, -2.0, 0.5, 3.0], rtol=1e-6)  # a ramp's slope, once settled
    g = VelocityApproximator(3.0, 0.001)
    assert np.allclose([g.update(r) for r in x], v, atol=1e-9)


angles = st.floats(-3.0, 3.0)


@given(st.tuples(angles, angles, angles, angles), st.floats(0.3, 3), st.floats(-1.5, 1.5),
       st.sampled_from([1.0, -1.0]))
def test_transmission_round_trips(th, ratio, coupling, sign):
    tr = Transmission(ratio, 1.2, 0.8, coupling, (sign, 1.0, -1.0, sign), (0.1, -0.2, 0.3, 0.05))
    back = tr.theta_from_phi(tr.phi_from_theta(th))
    assert np.allclose(back, th, atol=1e-9)
    # eq. 8: velocities map with the linear part alone
    zero = tr.phi_from_theta((0.0, 0.0, 0.0, 0.0))
    lin = np.subtract(tr.phi_from_theta(th), zero)
    assert np.allclose(tr.phi_dot_from_theta_dot(th), lin, atol=1e-9)
    # and back: what real actuators report as velocities, in joint space (offsets play no part)
    assert np.allclose(tr.theta_dot_from_phi_dot(tr.phi_dot_from_theta_dot(th)), th, atol=1e-9)
    arr = np.array([th])
    assert np.allclose(tr.phi_from_theta_batch(arr)[0], tr.phi_from_theta(th))
    assert np.allclose(tr.theta_from_phi_batch(tr.phi_from_theta_batch(arr)), arr)


def test_differential_and_parallelogram_structure():
    tr = Transmission()
    assert tr.phi_from_theta((0.2, 0.0, 0, 0))[:2] == (0.2, 0.2)  # yaw: both motors together
    assert tr.phi_from_theta((0.0, 0.2, 0, 0))[:2] == (0.2, -0.2)  # roll: in opposition
    assert tr.phi_from_theta((0, 0, 0.3, 0.0))[3] == 0.3  # parallelogram carries the pitch
