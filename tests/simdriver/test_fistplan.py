"""The fist plan's batch positions against its one-time-at-a-time evaluation, with straight
and curved (steered) strokes."""

import numpy as np

from batak.sim.behaviour import Movement, Segment
from batak.sim.driver import FistPlan
from batak.sim.reaching import MinJerkPath


def _plan(rng) -> FistPlan:
    pos = rng.normal(size=3) * 0.3
    plan = FistPlan(pos)
    t = rng.uniform(0, 2)
    for _ in range(rng.integers(1, 6)):
        segments, onset, p0 = [], rng.uniform(0.1, 0.8), pos
        for _ in range(rng.integers(1, 3)):  # a stroke and maybe a correction
            p1 = p0 + rng.normal(size=3) * 0.2
            duration = rng.uniform(0.05, 0.6)
            via = None
            if rng.random() < 0.5:  # a curved stroke, as a teleoperator's fist makes
                u = np.linspace(0.0, 1.0, 17)
                via = p0 + np.multiply.outer(u, p1 - p0) + np.outer(u * (1 - u),
                                                                    rng.normal(size=3) * 0.1)
                via[0], via[-1] = p0, p1
            segments.append(Segment(onset, MinJerkPath(p0, p1, duration, via)))
            onset += duration + rng.uniform(0, 0.2)
            p0 = p1
        plan.add(t, Movement(tuple(segments)), 0.0)
        pos, t = p0, plan.end_time + rng.uniform(-0.3, 1.0)
    return plan


def test_batch_positions_are_the_pointwise_positions_to_the_bit():
    rng = np.random.default_rng(1)
    for _ in range(60):
        plan = _plan(rng)
        ka = int(rng.integers(0, 3000))
        times = np.arange(ka, ka + int(rng.integers(1, 6000))) / 1000.0
        batch = plan.positions(times)
        pointwise = np.array([plan.position(t) for t in times])
        np.testing.assert_array_equal(batch, pointwise)
