"""The sample row: its column groups in order, the one row builder, the logging decimation.

A sample row is what the study logs of the teleoperation chain at 200 Hz: the time, the
human's joint angles and fist, the command, the actuators and the robot's end-effector,
and the safety flags. The store keeps rows in this order (``batak.store.samples``, whose
``SAMPLE_COLUMNS`` is ``SAMPLE_ROW.columns``); the teleop loop's records name the same
groups (``SAMPLE_ROW.record_dtype``); every producer of rows (the loop's effector, the
simulation's step and trace chains) builds them with ``SAMPLE_ROW.rows``, so the order is
written here once and nowhere by position.

Which ticks are logged is ``Decimation``: one row every ``every`` ticks of the loop
(``rig.loop.publish_every``, from its ``rate_hz`` and ``publish_hz``), counted from the
first tick, with the flags OR-ed over the ticks since the previous row so that no safety
intervention is lost to decimation.

Kept out of ``batak.store`` (which imports SQLAlchemy and pandas) so that the 1 kHz loop's
process needs numpy only.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class ColumnGroup:
    """Consecutive columns of one quantity, e.g. ``theta_h`` = theta_h1 .. theta_h4."""

    name: str
    columns: tuple[str, ...]
    start: int

    @property
    def width(self) -> int:
        return len(self.columns)

    @property
    def stop(self) -> int:
        return self.start + self.width

    @property
    def slice(self) -> slice:
        return slice(self.start, self.stop)


class RowLayout:
    """Named column groups in order; ``rows`` builds rows from groups given by name."""

    def __init__(self, groups: Sequence[tuple[str, Sequence[str]]], fill: dict[str, float]):
        at, built = 0, []
        for name, columns in groups:
            built.append(ColumnGroup(name, tuple(columns), at))
            at += len(columns)
        self.groups: tuple[ColumnGroup, ...] = tuple(built)
        self.columns: tuple[str, ...] = tuple(c for g in built for c in g.columns)
        self._by_name = {g.name: g for g in built}
        self.fill = dict(fill)
        if len(self._by_name) != len(built) or len(set(self.columns)) != len(self.columns):
            raise ValueError("column group and column names must be unique")
        unknown = set(self.fill) - set(self._by_name)
        if unknown:
            raise ValueError(f"fill values for unknown groups {sorted(unknown)}")

    @property
    def width(self) -> int:
        return len(self.columns)

    def __getitem__(self, name: str) -> ColumnGroup:
        return self._by_name[name]

    def slice(self, name: str) -> slice:
        return self._by_name[name].slice

    def rows(self, n: int | None = None, *, out: np.ndarray | None = None,
             **values) -> np.ndarray:
        """(n, width) float64 rows from each group's values, by group name: an (n, w)
        array, or one w-vector (a scalar for a one-column group) for every row; a
        one-column group also takes an n-vector. A group not given holds its ``fill``
        (NaN, "not measured", unless stated). ``n`` defaults to the arrays' rows, else 1;
        ``out`` (n, width), e.g. a view of a larger array, is filled instead of a new one."""
        unknown = set(values) - set(self._by_name)
        if unknown:
            raise KeyError(f"no sample column group {', '.join(sorted(unknown))}; "
                           f"known: {', '.join(self._by_name)}")
        arrays = {}
        for name, v in values.items():
            a = np.asarray(v, dtype=np.float64)
            arrays[name] = a[:, None] if a.ndim == 1 and self[name].width == 1 else a
        if out is None:
            if n is None:
                n = max((a.shape[0] for a in arrays.values() if a.ndim == 2), default=1)
            out = np.empty((n, self.width), dtype=np.float64)
        for g in self.groups:
            out[:, g.slice] = arrays.get(g.name, self.fill.get(g.name, np.nan))
        return out

    def record_dtype(self, *extra: tuple) -> np.dtype:
        """A numpy record dtype with one field per group (float64; ``flags`` uint32), in
        column order, then ``extra`` fields: the loop's samples (``SAMPLE_DTYPE``)."""
        fields = [(g.name, "u4") if g.name == "flags" else
                  (g.name, "f8") if g.width == 1 else (g.name, "f8", g.width)
                  for g in self.groups]
        return np.dtype(fields + list(extra))

    def row_of(self, sample) -> np.ndarray:
        """The row of one object with an attribute per group (the loop's ``Sample``)."""
        return self.rows(1, **{g.name: getattr(sample, g.name) for g in self.groups})[0]

    def rows_from_records(self, records: np.ndarray) -> np.ndarray:
        """Rows from a record array with a field per group (``record_dtype``)."""
        return self.rows(len(records), **{g.name: records[g.name] for g in self.groups})


def _numbered(name: str, count: int) -> tuple[str, tuple[str, ...]]:
    return name, tuple(f"{name}{i}" for i in range(1, count + 1))


def _xyz(name: str) -> tuple[str, tuple[str, ...]]:
    return name, tuple(f"{name}_{axis}" for axis in "xyz")


SAMPLE_ROW = RowLayout(
    (
        ("t", ("t_s",)),
        _numbered("theta_h", 4),  # the human's joint angles (rad)
        _xyz("human_ee"),  # the human end-effector, the fist (m)
        _numbered("theta_cmd", 4),  # the commanded joint angles after safety (rad)
        _numbered("theta_dot_cmd", 4),  # their rates (rad/s)
        _numbered("phi", 4),  # the actuator angles (rad)
        _xyz("robot_ee"),  # the robot's end-effector (m)
        ("flags", ("flags",)),  # the safety flags OR-ed since the previous row
    ),
    fill={"flags": 0.0},
)
"""The layout of every sample row (the store's ``SAMPLE_COLUMNS``)."""


@dataclass(frozen=True, slots=True)
class Decimation:
    """One logged row every ``every`` ticks, the first at tick ``k0 + every - 1`` (a loop
    publishes after its ``every``-th tick); a row's flags are its tick's OR-ed with the
    ``every - 1`` ticks before it."""

    every: int
    k0: int = 0

    def __post_init__(self) -> None:
        if self.every < 1:
            raise ValueError(f"a decimation keeps one tick in every >= 1, not {self.every}")

    def logs(self, k: int) -> bool:
        """Tick k is one whose row is logged."""
        return (k - self.k0 + 1) % self.every == 0

    def first_from(self, k: int) -> int:
        """The first logged tick at or after tick k."""
        return k + (self.k0 + self.every - 1 - k) % self.every

    def logged_in(self, ka: int) -> slice:
        """The logged ticks of an array of ticks starting at tick ka, as a slice of it."""
        return slice(self.first_from(ka) - ka, None, self.every)

    def flags(self, per_tick: np.ndarray, i0: int, count: int) -> np.ndarray:
        """The flags of ``count`` logged rows, the first at index ``i0`` of ``per_tick``:
        each the OR of its tick and the ``every - 1`` before (indices below 0, ticks before
        the session, count as no flags)."""
        e = self.every
        lo, hi = i0 - (e - 1), i0 + e * (count - 1) + 1
        seg = per_tick[max(lo, 0):hi]
        if lo < 0:
            seg = np.concatenate([np.zeros(-lo, per_tick.dtype), seg])
        return np.bitwise_or.reduce(seg.reshape(count, e), axis=1)


__all__ = ["SAMPLE_ROW", "ColumnGroup", "Decimation", "RowLayout"]
