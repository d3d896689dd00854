"""The sample row's layout: named groups in order, the row builder, the logging decimation."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from batak.samplerow import SAMPLE_ROW, Decimation, RowLayout
from batak.store import samples
from batak.teleop.loop import SAMPLE_DTYPE, Sample


def test_names_are_unique_and_the_groups_cover_the_columns_in_order():
    names = [g.name for g in SAMPLE_ROW.groups]
    assert len(set(names)) == len(names)
    assert len(set(SAMPLE_ROW.columns)) == len(SAMPLE_ROW.columns)
    at = 0
    for g in SAMPLE_ROW.groups:
        assert g.start == at and g.width >= 1
        assert SAMPLE_ROW.columns[g.slice] == g.columns
        at = g.stop
    assert at == SAMPLE_ROW.width == len(SAMPLE_ROW.columns)
    assert tuple(c for g in SAMPLE_ROW.groups for c in g.columns) == SAMPLE_ROW.columns


def test_the_store_keeps_rows_in_the_layout_and_its_block_sections_in_row_order():
    assert samples.SAMPLE_COLUMNS is SAMPLE_ROW.columns
    # a block is t_s, the values, flags: the row's first group, its middle, its last
    assert SAMPLE_ROW.groups[0].columns == ("t_s",) == (samples.SAMPLE_COLUMNS[samples.T_COLUMN],)
    assert SAMPLE_ROW.groups[-1].columns == ("flags",)
    assert samples.FLAGS_COLUMN == SAMPLE_ROW.width - 1
    assert samples.VALUE_COLUMNS == SAMPLE_ROW.columns[1:-1]


def test_a_layout_refuses_names_twice():
    with pytest.raises(ValueError):
        RowLayout((("a", ("x",)), ("a", ("y",))), fill={})
    with pytest.raises(ValueError):
        RowLayout((("a", ("x",)), ("b", ("x",))), fill={})
    with pytest.raises(ValueError):
        RowLayout((("a", ("x",)),), fill={"b": 0.0})


@given(st.integers(0, 6), st.randoms(use_true_random=False))
def test_the_row_builder_puts_each_group_under_its_own_names(n, rnd):
    rng = np.random.default_rng(rnd.randrange(2**32))
    given_groups = [g for g in SAMPLE_ROW.groups if rnd.random() < 0.6]
    values = {g.name: rng.normal(size=(n, g.width)) if g.width > 1 else rng.normal(size=n)
              for g in given_groups}
    rows = SAMPLE_ROW.rows(n, **values)
    assert rows.shape == (n, SAMPLE_ROW.width) and rows.dtype == np.float64
    col = dict(zip(SAMPLE_ROW.columns, rows.T, strict=True))
    for g in SAMPLE_ROW.groups:
        for j, name in enumerate(g.columns):
            if g.name in values:
                v = values[g.name]
                expected = v[:, j] if v.ndim == 2 else v
                np.testing.assert_array_equal(col[name], expected)
            elif g.name == "flags":
                assert (col[name] == 0).all()  # no flag raised: not "not measured"
            else:
                assert np.isnan(col[name]).all()  # not measured


def test_one_row_from_vectors_and_scalars_and_unknown_groups_refused():
    row = SAMPLE_ROW.rows(t=2.5, theta_h=[1, 2, 3, 4], flags=9)
    assert row.shape == (1, SAMPLE_ROW.width)
    col = dict(zip(SAMPLE_ROW.columns, row[0], strict=True))
    assert col["t_s"] == 2.5 and col["theta_h4"] == 4 and col["flags"] == 9
    assert np.isnan(col["robot_ee_z"])
    with pytest.raises(KeyError, match="theta"):
        SAMPLE_ROW.rows(theta=[1, 2, 3, 4])


def test_rows_fill_a_view_of_a_larger_array_in_place():
    big = np.full((10, SAMPLE_ROW.width), -1.0)
    every_third = big[2::3]
    got = SAMPLE_ROW.rows(out=every_third, t=np.arange(3.0), phi=np.ones((3, 4)))
    assert got is every_third
    np.testing.assert_array_equal(big[2::3], SAMPLE_ROW.rows(t=np.arange(3.0), phi=np.ones((3, 4))))
    assert (np.delete(big, [2, 5, 8], axis=0) == -1).all()  # the other rows untouched


def test_loop_records_and_samples_name_the_groups():
    assert SAMPLE_DTYPE.names == (*(g.name for g in SAMPLE_ROW.groups), "mapping")
    rec = np.zeros(2, SAMPLE_DTYPE)
    for i, g in enumerate(SAMPLE_ROW.groups):
        rec[g.name] = np.arange(2 * g.width).reshape(rec[g.name].shape) + 10 * i
    rows = SAMPLE_ROW.rows_from_records(rec)
    for g in SAMPLE_ROW.groups:
        np.testing.assert_array_equal(rows[:, g.slice], rec[g.name].reshape(2, g.width))
    s = Sample(0.0, (1, 2, 3, 4), (5, 6, 7), (8, 9, 10, 11), (12, 13, 14, 15), (16, 17, 18, 19),
               (20, 21, 22), 23, "joint")
    np.testing.assert_array_equal(SAMPLE_ROW.row_of(s), np.arange(24.0))


def _counted(every: int, ticks: int) -> list[int]:
    """Which ticks a loop that publishes after every ``every``-th tick publishes on."""
    out, since = [], 0
    for k in range(ticks):
        since += 1
        if since >= every:
            since = 0
            out.append(k)
    return out


@given(st.integers(1, 12), st.integers(-50, 50), st.integers(-60, 60))
def test_decimation_logs_every_nth_tick_from_the_first(every, k0, ka):
    d = Decimation(every, k0)
    logged = [k0 + i for i in _counted(every, 100)]
    assert [k for k in range(k0, k0 + 100) if d.logs(k)] == logged
    first = d.first_from(ka)
    assert first >= ka and d.logs(first) and not any(d.logs(k) for k in range(ka, first))
    ticks = np.arange(ka, ka + 40)
    assert [int(k) for k in ticks[d.logged_in(ka)]] == [int(k) for k in ticks if d.logs(k)]


@given(st.integers(1, 8), st.integers(0, 20), st.integers(1, 6), st.integers(0, 2**31))
def test_a_rows_flags_are_the_or_of_its_ticks_since_the_previous_row(every, i0, count, seed):
    per_tick = np.random.default_rng(seed).integers(0, 16, i0 + every * count, dtype=np.uint32)
    got = Decimation(every).flags(per_tick, i0, count)
    for r in range(count):
        i = i0 + every * r
        window = per_tick[max(0, i - every + 1):i + 1]
        assert got[r] == np.bitwise_or.reduce(window)


def test_decimation_needs_a_positive_step():
    with pytest.raises(ValueError):
        Decimation(0)
