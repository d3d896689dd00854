"""Reaction time: ex-Gaussian distributions and the Hick-Hyman law.

Reaction times are right-skewed; the ex-Gaussian (a normal with mean mu and sd sigma
plus an independent exponential with mean tau) is the usual descriptive model, so its
mean is mu + tau and its variance sigma^2 + tau^2. Choice among n equally likely
alternatives adds b*log2(n) (Hick-Hyman); n = 1 is simple reaction (RxnS). In Seq the
next target is known in advance, so there is no stimulus uncertainty and the
inter-hit time is dominated by movement (see ``behaviour``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ExGaussian:
    """Normal(mu, sigma) + Exponential(tau), all in seconds."""

    mu: float
    sigma: float
    tau: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.mu) and self.sigma >= 0 and self.tau >= 0):
            raise ValueError(f"ex-Gaussian needs finite mu, sigma >= 0, tau >= 0, got {self}")

    @property
    def mean(self) -> float:
        return self.mu + self.tau

    @property
    def var(self) -> float:
        return self.sigma**2 + self.tau**2

    def shifted(self, dt: float) -> ExGaussian:
        return ExGaussian(self.mu + dt, self.sigma, self.tau)

    def scaled(self, k: float) -> ExGaussian:
        """Every component times k: a slower or faster person, same shape."""
        if k <= 0:
            raise ValueError(f"scale must be positive, got {k}")
        return ExGaussian(self.mu * k, self.sigma * k, self.tau * k)

    def sample(self, rng: np.random.Generator, size: int | tuple[int, ...] | None = None):
        """One float (size=None) or an array of draws."""
        normal = (
            rng.normal(self.mu, self.sigma, size)
            if self.sigma > 0
            else np.full(size or (), self.mu)
        )
        expo = rng.exponential(self.tau, size) if self.tau > 0 else 0.0
        out = normal + expo
        return float(out) if size is None else out


def hick_hyman_increment(n_alternatives: int, b_s_per_bit: float) -> float:
    """Extra decision time b*log2(n) for n equally likely alternatives (0 for n = 1)."""
    if (
        isinstance(n_alternatives, bool)
        or int(n_alternatives) != n_alternatives
        or n_alternatives < 1
    ):
        raise ValueError(f"n_alternatives must be a whole number >= 1, got {n_alternatives!r}")
    if b_s_per_bit < 0:
        raise ValueError(f"Hick-Hyman slope must be >= 0 s/bit, got {b_s_per_bit}")
    return b_s_per_bit * math.log2(int(n_alternatives))


def choice_rt(simple: ExGaussian, n_alternatives: int, b_s_per_bit: float) -> ExGaussian:
    """Choice-RT distribution: the simple-RT one shifted by the Hick-Hyman increment.

    The increment moves the Gaussian stage (stimulus identification and response
    selection), leaving the exponential tail (attentional lapses) as in simple RT.
    """
    return simple.shifted(hick_hyman_increment(n_alternatives, b_s_per_bit))
