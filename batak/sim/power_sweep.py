"""A power curve's sweep: fixed work units of simulated studies, run by any executor.

The studies at each N are cut into units of ``CHUNK`` studies; unit k at N is seeded by
(seed, n, k) alone, so the answer is the same whatever runs the units and in whatever order
they finish: in this process (``executor=None``), a local process pool (``batak power``'s
default, ``--workers``) or a Dask cluster (``--cluster``: the optional extra
``batak[cluster]``), each through the same ``run_unit`` by the ``concurrent.futures``
interface. A unit returns counts and sums only; they are added in unit order.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
from scipy import stats

from batak.engine.protocol import Protocol
from batak.errors import BatakError
from batak.sim import surrogate as sg
from batak.sim.population import Population
from batak.sim.power import Question, simulate_outcomes
from batak.sim.power_tests import TEST_NAMES, p_values

CHUNK = 100
"""Studies per work unit: large enough that the surrogate's arrays amortise its per-trial
steps (about 1,000 studies per second at N = 4, 450 at N = 24), small enough for two cores."""
CONNECT_TIMEOUT_S = 5


@dataclass(frozen=True)
class Unit:
    """One work unit: ``studies`` studies of ``n`` subjects, the ``chunk``-th at that N."""

    design: sg.Design
    pop: Population
    q: Question
    n: int
    chunk: int
    studies: int
    seed: int


@dataclass(frozen=True)
class UnitResult:
    n: int
    studies: int
    rejections: int
    sum_difference: float  # over the unit's studies: mean outcome of a - mean outcome of b
    sum_a: float  # over the unit's studies: the mean outcome of a (joint, or joint-first)
    sum_b: float


def units(design: sg.Design, pop: Population, q: Question, ns: Sequence[int], studies: int,
          seed: int) -> list[Unit]:
    """The sweep's work units, N by N, ``CHUNK`` studies each (the last at an N fewer)."""
    return [Unit(design, pop, q, n, k, min(CHUNK, studies - start), seed)
            for n in ns for k, start in enumerate(range(0, studies, CHUNK))]


def run_unit(u: Unit) -> UnitResult:
    """Simulate a unit's studies and test each: a pure function of the unit."""
    sim_rng, test_rng = (np.random.default_rng(s) for s in
                         np.random.SeedSequence([u.seed, u.n, u.chunk]).spawn(2))
    a, b = simulate_outcomes(u.design, u.pop, u.q, u.n, u.studies, sim_rng)
    p = p_values(a, b, u.q.stat, test_rng, paired=u.q.paired)
    ma, mb = a.mean(axis=1), b.mean(axis=1)
    return UnitResult(u.n, u.studies, int(np.sum(p <= u.q.alpha)), float(np.sum(ma - mb)),
                      float(np.sum(ma)), float(np.sum(mb)))


def sweep(work: Sequence[Unit], executor: Executor | None = None) -> list[UnitResult]:
    """Every unit's result, in the units' order (``executor.map`` or, without one, here)."""
    return list((executor.map if executor is not None else map)(run_unit, work))


@dataclass(frozen=True)
class PowerPoint:
    n: int
    studies: int
    rejections: int
    power: float
    low: float
    high: float
    mean_difference: float  # mean over studies of the mean a - b outcome (joint - task;
    #                         order: joint-first group - task-first group)
    relative_difference: float | None  # stable: mean joint / mean task - 1


def points(results: Sequence[UnitResult], q: Question) -> list[PowerPoint]:
    """Power per N from its units' counts, with its exact 95 % Monte-Carlo interval."""
    out = []
    for n in dict.fromkeys(r.n for r in results):
        mine = [r for r in results if r.n == n]
        studies, k = sum(r.studies for r in mine), sum(r.rejections for r in mine)
        sum_a, sum_b = sum(r.sum_a for r in mine), sum(r.sum_b for r in mine)
        ci = stats.binomtest(k, studies).proportion_ci(method="exact")
        out.append(PowerPoint(n, studies, k, k / studies, float(ci.low), float(ci.high),
                              sum(r.sum_difference for r in mine) / studies,
                              sum_a / sum_b - 1.0 if q.effect == "stable" else None))
    return out


def power_at(design: sg.Design, pop: Population, q: Question, n: int, studies: int,
             seed: int = 0, executor: Executor | None = None) -> PowerPoint:
    """Power at one N (its units as in a curve: the same N and seed give the same point)."""
    if n < 2:
        raise ValueError(f"need at least 2 subjects, got {n}")
    return points(sweep(units(design, pop, q, [n], studies, seed), executor), q)[0]


def power_curve(protocol: Protocol, pop: Population, q: Question, ns: Sequence[int],
                studies: int, seed: int = 0, executor: Executor | None = None) -> dict:
    """Power per N and the smallest N whose power reaches ``q.target`` (None if none)."""
    if min(ns) < 2:
        raise ValueError(f"need at least 2 subjects, got {min(ns)}")
    design = sg.design(protocol)
    pts = points(sweep(units(design, pop, q, ns, studies, seed), executor), q)
    reached = [pt.n for pt in pts if pt.power >= q.target]
    return {
        "protocol": protocol.name, "population": pop.name, "effect": q.effect,
        "size": q.size, "test": q.test, "stat": q.stat,
        "stat_name": TEST_NAMES[q.paired][q.stat], "alpha": q.alpha,
        "target_power": q.target, "studies_per_n": studies, "seed": seed,
        "smallest_n": min(reached) if reached else None,
        "points": [vars(pt) for pt in pts],
    }


@contextmanager
def executor(cluster: str | None = None, workers: int | None = None) -> Iterator[Executor | None]:
    """What runs the units: None (this process) for one worker and no cluster; a local
    process pool of ``workers`` (default: one per core); with ``cluster``, Dask's executor on
    the scheduler at that address, or on a local Dask cluster of ``workers`` for 'local'."""
    workers = workers or os.cpu_count() or 1
    if cluster is None:
        if workers == 1:
            yield None
            return
        from batak.sim.demo import worker_context

        with ProcessPoolExecutor(workers, mp_context=worker_context()) as pool:
            yield pool
        return
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise BatakError("--cluster needs Dask: pip install 'batak[cluster]'") from None
    if cluster == "local":
        with LocalCluster(n_workers=workers, threads_per_worker=1, dashboard_address=None) as lc, \
                Client(lc) as client:
            yield client.get_executor()
        return
    try:
        client = Client(cluster, timeout=CONNECT_TIMEOUT_S)
    except (OSError, ValueError, TypeError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise BatakError(f"--cluster {cluster}: no Dask scheduler reached there ({first})"
                         ) from None
    with client:
        yield client.get_executor()


def run_bench(ns: Sequence[int], studies: int, seed: int = 0, workers: int | None = None,
               cluster: str | None = None) -> dict:
    """``batak bench power``: the wall time of one power curve (wang2021, the shipped
    population, adaptation in Seq, paired t) through the sweep's executor, and simulated
    studies per wall second; ``cpu_s`` is this process's CPU time and its finished children's
    (the pool's workers; a remote cluster's are not counted)."""
    import resource
    import time

    from batak.engine.protocol import load_protocol
    from batak.sim.population import load_population

    def cpu() -> float:
        kids = resource.getrusage(resource.RUSAGE_CHILDREN)
        return time.process_time() + kids.ru_utime + kids.ru_stime

    proto, pop = load_protocol("wang2021"), load_population()
    workers = workers or os.cpu_count() or 1
    t0, c0 = time.perf_counter(), cpu()
    with executor(cluster, workers) as ex:
        result = power_curve(proto, pop, Question(), ns, studies, seed, ex)
    wall, used = time.perf_counter() - t0, cpu() - c0
    total = studies * len(ns)
    return {"studies_per_s": round(total / wall, 1), "studies": total, "wall_s": round(wall, 2),
            "cpu_s": round(used, 2), "studies_per_cpu_s": round(total / used, 1),
            "ns": f"{min(ns)}..{max(ns)}", "subjects": studies * sum(ns),
            "smallest_n": result["smallest_n"], "workers": workers, "cluster": cluster,
            "cores": os.cpu_count()}
