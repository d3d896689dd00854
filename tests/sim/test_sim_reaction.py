"""Ex-Gaussian moments and the Hick-Hyman law."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from batak.sim.reaction import ExGaussian, choice_rt, hick_hyman_increment


@pytest.mark.parametrize(
    "mu,sigma,tau", [(0.17, 0.02, 0.04), (0.25, 0.05, 0.10), (0.16, 0.0, 0.03)]
)
def test_ex_gaussian_moments_on_large_samples(mu, sigma, tau):
    dist = ExGaussian(mu, sigma, tau)
    x = dist.sample(np.random.default_rng(7), 400_000)
    assert dist.mean == pytest.approx(mu + tau)
    assert dist.var == pytest.approx(sigma**2 + tau**2)
    assert x.mean() == pytest.approx(mu + tau, abs=4 * math.sqrt(dist.var / x.size))
    assert x.var() == pytest.approx(sigma**2 + tau**2, rel=0.02)


def test_ex_gaussian_is_right_skewed():
    x = ExGaussian(0.17, 0.02, 0.04).sample(np.random.default_rng(1), 100_000)
    assert np.mean(x) > np.median(x)
    assert np.mean((x - x.mean()) ** 3) > 0


def test_scalar_draw_is_a_float():
    assert isinstance(ExGaussian(0.2, 0.02, 0.03).sample(np.random.default_rng(0)), float)


@given(n=st.integers(1, 64), b=st.floats(0.0, 0.3))
@settings(max_examples=50)
def test_hick_hyman_increment_is_b_log2_n(n, b):
    assert hick_hyman_increment(n, b) == pytest.approx(b * math.log2(n))


def test_choice_rt_slower_than_simple_and_grows_with_alternatives():
    simple = ExGaussian(0.17, 0.02, 0.04)
    rng = np.random.default_rng(3)
    means = [choice_rt(simple, n, 0.15).sample(rng, 50_000).mean() for n in (1, 2, 6)]
    assert means[0] == pytest.approx(simple.mean, abs=0.002)
    assert means[0] < means[1] < means[2]
    assert means[2] - means[0] == pytest.approx(0.15 * math.log2(6), abs=0.003)


@pytest.mark.parametrize("n", [0, -1, 2.5, True])
def test_bad_alternative_counts_raise(n):
    with pytest.raises(ValueError):
        hick_hyman_increment(n, 0.15)


def test_bad_parameters_raise():
    with pytest.raises(ValueError):
        ExGaussian(0.2, -0.01, 0.03)
