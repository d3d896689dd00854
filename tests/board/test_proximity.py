"""The proximity rule (``board.proximity``): a target's switch is closed while the striker is
within its detection distance, the boundary included."""

import numpy as np

from batak.board.proximity import inside, inside_rows


def test_inside_within_the_detection_distance_boundary_included():
    centres = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.5, 0.25]])
    radii = np.array([250.0, 125.0, 40.0])  # mm
    out = [None] * 3
    inside(centres, radii, 0.25, 0.0, 0.0, out)  # exactly 250 mm from the first centre
    assert out == [True, False, False]
    inside(centres, radii, np.nextafter(0.25, 1.0), 0.0, 0.0, out)  # just beyond it
    assert out == [False, False, False]
    inside(centres, radii, 0.9, 0.05, 0.0, out)  # 112 mm from the second
    assert out == [False, True, False]
    inside(centres, radii, 0.0, 0.5, 0.25, out)  # at the centre
    assert out == [False, False, True]


def test_inside_rows_is_the_rule_per_position():
    rng = np.random.default_rng(7)
    centres = rng.normal(0, 0.3, (6, 3))
    radii = rng.uniform(10, 60, 6)
    pts = np.concatenate([centres + rng.normal(0, 0.03, (6, 3)) for _ in range(200)])
    got = inside_rows(centres, radii, pts)
    dist_mm = np.sqrt(((pts[:, None, :] - centres[None]) ** 2).sum(axis=2)) * 1000.0
    far = np.abs(dist_mm - radii) > 1e-6  # away from the boundary's last bit
    assert np.array_equal(got[far], (dist_mm <= radii)[far])
    assert 0 < got.sum() < got.size
    for k in (0, 17, 500):
        row = [None] * 6
        inside(centres, radii, *pts[k], row)
        assert row == got[k].tolist()
