"""Board-to-host clock estimation from ping round trips (pure arithmetic).

Each ping gives a host send time, a host receive time and the board time at which
the board saw it. The samples with the smallest round trips carry the least queueing
delay; a straight line through them maps board time to host time (offset + drift).
Reaction times never use this: they are board-time differences. It exists so host
data (teleop samples) and board events share one time axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class SyncSample:
    host_send: float
    host_recv: float
    board_us: int

    @property
    def rtt_s(self) -> float:
        return self.host_recv - self.host_send


@dataclass(frozen=True, slots=True)
class SyncEstimate:
    """board_us = offset_us + (1 + drift_ppm * 1e-6) * 1e6 * (host_s - host_ref)."""

    host_ref: float
    offset_us: float
    drift_ppm: float
    residual_us: float
    rtt_us_min: float
    rtt_us_median: float
    rtt_us_p99: float
    n_samples: int
    drift_se_ppm: float = float("nan")
    """The drift's standard error: a short or jittery sync cannot resolve a small drift."""

    def host_from_board(self, board_us: float) -> float:
        return self.host_ref + (board_us - self.offset_us) / (1e6 * (1 + self.drift_ppm * 1e-6))

    def board_from_host(self, host_s: float) -> float:
        return self.offset_us + (1 + self.drift_ppm * 1e-6) * 1e6 * (host_s - self.host_ref)


def estimate(samples: list[SyncSample], per_window: int = 8) -> SyncEstimate:
    """Fit the fastest sample of each window of ``per_window`` consecutive samples.

    One minimum-round-trip sample per window spreads the fit over the whole span
    (good for drift) while discarding the samples that queued on the way.
    """
    if len(samples) < 2:
        raise ValueError(f"clock sync needs at least 2 ping samples, got {len(samples)}")
    rtt = np.array([s.rtt_s for s in samples]) * 1e6
    size = max(1, min(per_window, len(samples) // 2))
    best = [samples[i + int(np.argmin(rtt[i:i + size]))] for i in range(0, len(samples), size)]
    host_ref = samples[0].host_send
    x = np.array([(s.host_send + s.host_recv) / 2 - host_ref for s in best])
    y = np.array([float(s.board_us) for s in best])
    if np.ptp(x) > 0:
        slope, intercept = np.polyfit(x, y, 1)
    else:
        slope, intercept = 1e6, float(np.mean(y - 1e6 * x))
    resid = y - (intercept + slope * x)
    spread = float(np.sum((x - x.mean()) ** 2))
    # the slope's standard error, in us of board time per s of host time, i.e. ppm
    slope_se = (float(np.sqrt(np.sum(resid**2) / (len(x) - 2) / spread))
                if len(x) > 2 and spread > 0 else float("nan"))
    return SyncEstimate(
        host_ref=host_ref,
        offset_us=float(intercept),
        drift_ppm=float((slope / 1e6 - 1) * 1e6),
        residual_us=float(np.sqrt(np.mean(resid**2))),
        rtt_us_min=float(rtt.min()),
        rtt_us_median=float(np.median(rtt)),
        rtt_us_p99=float(np.percentile(rtt, 99)),
        n_samples=len(samples),
        drift_se_ppm=slope_se,
    )
