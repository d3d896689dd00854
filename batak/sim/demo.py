"""``run_demo``: a whole simulated study on virtual time, through the code the hardware uses.

For each simulated subject S01..S0n: both sections of the protocol, each a real session
(``open_or_resume`` + ``SessionRunner``) against a ``VirtualBoard`` behind ``VirtualPort`` +
``BoardClient`` (the wire codec included), a ``ScriptedOperator`` for the prompts and the
blinded mapping switch, samples through ``SampleWriter``; the subject is a
``SimulatedRig`` driving the real teleop chain. Seeded: the same seed gives the same hits.

The database is opened with ``durable=False``: every commit is atomic and survives a crash
or a kill of the program, but is not flushed to disk one by one (a simulation is re-run,
not recovered; a real session flushes every commit).
"""

from __future__ import annotations

import gc
import hashlib
import multiprocessing
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import FIRST_EXCEPTION, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import numpy as np

from batak.board.client import BoardClient
from batak.board.virtual import BoardWorld, VirtualBoard, VirtualPort
from batak.builtin import SUBJECTS_DIR
from batak.clock import VirtualClock
from batak.engine.protocol import load_protocol
from batak.engine.runner import ScriptedOperator, SessionRunner
from batak.engine.study import create_study, open_or_resume, study_protocol
from batak.errors import StoreError
from batak.sim.behaviour import SimulatedSubject
from batak.sim.driver import SimulatedRig
from batak.sim.population import draw_subjects, load_population
from batak.sim.subject_file import SubjectParams, load_subjects
from batak.store import db as store_db
from batak.store import open_store
from batak.store.sample_writer import SampleWriter
from batak.teleop.rig import load_rig

STABLE_WINDOW = 10
"""Stable mean: mean of the last ten complete trials' means (the paper's definition)."""

Progress = Callable[[int, int, str], None]
SIM_POLL_S = 0.25
"""The scripted operator answers at once, so the runner need not wake often for it."""
SIM_POSITION_S = 0.05
"""The home check looks every 50 ms (a real session: 5 ms, for a person watching the
console); the random delay that follows is 0.5-1 s either way."""
SIM_HEARTBEAT_MS = 1000
SIM_WATCHDOG_MS = 3000
"""Link keep-alives on the virtual board: a heartbeat a second and a 3 s host watchdog (a
real rig: 100 ms and 1 s, the protocol's defaults). The virtual link in the demo is not
lossy, the wrap of the 32-bit clock is still seen, and 13 frames a simulated second less
is a third of the board traffic."""
SIM_SAMPLES_S = 1.0
"""Samples are collected once per simulated second ..."""
SIM_FLUSH_S = 5.0
"""... and committed in blocks of five (1,000 rows at 200 Hz): a simulation is re-run, not
recovered, so it spares itself a commit per second (a real session keeps one)."""


@dataclass(frozen=True)
class SessionStats:
    subject: str
    section: str
    status: str
    sim_s: float
    trials: int
    cpu_s: float = 0.0
    """CPU time the session's process spent on it (a figure for the bench)."""


@dataclass
class DemoResult:
    db: str
    seed: int
    protocol: str
    summary: list[dict] = field(default_factory=list)
    """One row per subject x section x mapping code x test: trials, stable_mean_ms."""
    sessions: list[SessionStats] = field(default_factory=list)
    workers: int = 1

    @property
    def sim_s(self) -> float:
        return sum(s.sim_s for s in self.sessions)


def estimate_trials(protocol, n_parts_robot: int) -> int:
    """Trials a subject is expected to run (stable rules: midway between min and max)."""
    total = 0
    for sec in protocol.sections:
        parts = n_parts_robot if sec.name == "robot" else 1
        for test in sec.tests:
            r = test.stop
            n = r.trials if r.rule == "fixed" else (r.min_trials + r.max_trials) // 2
            total += n * parts
    return total


def run_session(store, subject: SimulatedSubject, section: str, *, seed: int, rig=None,
                mode: str = "fast", on_trial: Callable[[], None] | None = None,
                world: BoardWorld | None = None) -> tuple[str, SessionStats]:
    """One section of one subject on its own virtual clock (sections are on different days)."""
    cpu0 = time.process_time()
    rig = rig or load_rig()
    protocol, _ = study_protocol(store)
    a = subject.params.anthropometrics
    length = a.arm_length_m if section == "human" else rig.robot.length
    targets = tuple(tuple(float(v) * length for v in protocol.targets_ndl[n])
                    for n in ("TL", "TM", "TR", "BL", "BM", "BR"))
    clock = VirtualClock()
    world = world or BoardWorld(seed=seed)
    world = BoardWorld(firmware=world.firmware, boot_count=world.boot_count,
                       start_us=world.start_us, drift_ppm=world.drift_ppm, down=world.down,
                       up=world.up, seed=world.seed, positions=targets)
    board = VirtualBoard(clock, world)
    client = BoardClient(lambda: VirtualPort(board, clock), clock, watchdog_ms=SIM_WATCHDOG_MS,
                         heartbeat_ms=SIM_HEARTBEAT_MS)
    hello = client.connect()
    rig_config = hashlib.sha256(Path(rig.source).read_bytes()).hexdigest()[:16]
    sid, engine = open_or_resume(
        store, subject.code, section, "simulator", f"virtual rig {rig_config}", length,
        firmware=".".join(map(str, (hello.fw_major, hello.fw_minor, hello.fw_patch))),
        board_id=f"{hello.board_id:08x}", boot_count=hello.boot_count, track_home=True)
    sim = SimulatedRig(subject, board, clock, protocol, section, rig=rig, mode=mode,
                       engine=engine)
    writer = SampleWriter(store, sid, threaded=False, clock=clock, flush_interval_s=SIM_FLUSH_S)
    count = [0]

    def on_action(action) -> None:
        if type(action).__name__ == "EndTrial":
            count[0] += 1
            if on_trial is not None:
                on_trial()

    runner = SessionRunner(engine, client, store, sid, ScriptedOperator(), effector=sim,
                           switch_mapping=sim.switch_mapping, sample_writer=writer,
                           on_action=on_action, poll_s=SIM_POLL_S,
                           samples_s=SIM_SAMPLES_S, position_s=SIM_POSITION_S)
    status = runner.run()
    writer.close()
    client.close()
    return sid, SessionStats(subject.code, section, status, clock.now(), count[0],
                             time.process_time() - cpu0)


def stable_means(store) -> list[dict]:
    """Per subject x section x mapping code x test: trials and the stable mean (ms)."""
    hits = store.hits()
    trials = store.trials()
    out = []
    if not len(trials):
        return out
    valid = hits[hits["flag"].isna() & hits["rt_us"].notna() & ~hits["excluded"].astype(bool)]
    means = valid.groupby("trial_id")["rt_us"].mean() / 1000.0
    done = trials[trials["complete"].fillna(False).astype(bool)].copy()
    done["mean_ms"] = done["trial_id"].map(means)
    done["mapping_code"] = done["mapping_code"].fillna("-")
    for (subj, sec, code, test), g in done.groupby(["subject", "section", "mapping_code", "test"],
                                                   sort=True):
        g = g.sort_values("trial_number")
        last = g["mean_ms"].dropna().tail(STABLE_WINDOW)
        out.append({"subject": subj, "section": sec, "mapping_code": code, "test": test,
                    "trials": len(g),
                    "stable_mean_ms": round(float(last.mean()), 1) if len(last) else None})
    return out


def study_subjects(subjects_dir: str | Path, population: str | Path | None, n: int,
                   seed: int) -> tuple[SubjectParams, ...]:
    """The simulated subjects: the first ``n`` subject files (S01..), or with a population
    file ``n`` subjects drawn from it with the study's seed (P001..; a pure function, so
    every worker draws the same ones)."""
    if population:
        if n < 1:
            raise ValueError(f"n_subjects must be >= 1, got {n}")
        return draw_subjects(load_population(population), n, seed)
    params = load_subjects(subjects_dir)
    if not 1 <= n <= len(params):
        raise ValueError(f"n_subjects must be 1..{len(params)}, got {n}")
    return params[:n]


def run_demo(db: str, protocol: str = "wang2021", n_subjects: int = 6, seed: int = 0,
             progress: Progress | None = None, *, mode: str = "fast",
             subjects_dir: str | Path = SUBJECTS_DIR, workers: int = 1,
             population: str | Path | None = None) -> DemoResult:
    """Create the study in ``db``, run every subject's two sections, summarise.

    Subjects are independent (each has its own seeded generator and its own sessions), so
    with ``workers > 1`` they run in that many processes at once (at most one per
    subject), each writing to the same database; the hits do not depend on ``workers``
    (allocation slots are claimed in subject order first). Workers may start as with
    ``spawn`` (``worker_context``), so a script that calls this with ``workers > 1``
    needs the ``if __name__ == "__main__":`` guard, as for any ``multiprocessing``
    program; ``batak demo`` and ``batak bench sim`` use one per core. ``population``: the
    subjects are drawn from this population file (``study_subjects``)."""
    population = str(population) if population else ""
    params = study_subjects(subjects_dir, population, n_subjects, seed)
    proto = load_protocol(protocol)
    workers = max(1, min(int(workers), n_subjects))
    store = open_store(db, create=True, durable=False)
    try:
        url = store_db.resolve_url(db)
        if workers > 1 and url.get_backend_name() == "sqlite" and store_db.sqlite_file(url) is None:
            raise StoreError("a demo in several processes needs a database file or a server "
                             f"URL, not {db!r} (or use workers=1)")
        create_study(store, proto, seed=seed, n_slots=n_subjects)
        for p in params:
            a = p.anthropometrics
            sha = hashlib.sha256(Path(p.source).read_bytes()).hexdigest() if p.source else None
            store.add_subject(p.code, a.l1_m, a.upper_arm_m, a.forearm_m, sha)
        for p in params:  # slots in subject order, before any session races for one
            store.claim_allocation(p.code)
        total = estimate_trials(proto, len(proto.mappings)) * n_subjects
        result = DemoResult(db=db, seed=seed, protocol=proto.name, workers=workers)
        done = [0]

        def tick(label: str) -> None:
            done[0] += 1
            if progress is not None:
                progress(done[0], max(total, done[0]), label)

        if workers == 1:  # in this process, on this store
            for i in range(n_subjects):
                result.sessions.extend(_subject_sessions(store, i, seed, mode,
                                                         str(subjects_dir), tick,
                                                         population, n_subjects))
        else:
            jobs = [(db, i, seed, mode, str(subjects_dir), population, n_subjects)
                    for i in range(n_subjects)]
            store.close()  # no open connection goes into a forked worker
            result.sessions.extend(_run_parallel(jobs, workers, tick))
            store = open_store(db, durable=False)
        result.summary = stable_means(store)
        return result
    finally:
        store.close()


def _subject_sessions(store, i: int, seed: int, mode: str, subjects_dir: str,
                      on_trial: Callable[[str], None] | None = None, population: str = "",
                      n_subjects: int = 0) -> list[SessionStats]:
    """Both sections of subject i (human first, as in the paper)."""
    p = study_subjects(subjects_dir, population, max(n_subjects, i + 1), seed)[i]
    subject = SimulatedSubject(p, np.random.default_rng([seed, i]))
    rig = load_rig()
    out = []
    for section in ("human", "robot"):
        tick = None if on_trial is None else partial(on_trial, f"{p.code} {section}")
        _, stats = run_session(store, subject, section, seed=seed * 1000 + i, rig=rig,
                               mode=mode, on_trial=tick)
        out.append(stats)
    return out


def _run_subject(db: str, i: int, seed: int, mode: str, subjects_dir: str,
                 population: str = "", n_subjects: int = 0,
                 on_trial: Callable[[str], None] | None = None) -> list[SessionStats]:
    """``_subject_sessions`` on a store of its own (a worker process)."""
    store = open_store(db, durable=False)
    try:
        return _subject_sessions(store, i, seed, mode, subjects_dir, on_trial, population,
                                 n_subjects)
    finally:
        store.close()


_WORKER: dict = {}
"""A worker process's end of the progress queue (``trials``, set by ``_worker_init``)."""


def _worker_init(queue) -> None:
    _WORKER["trials"] = queue


def _queue_trials(db: str, i: int, seed: int, mode: str, subjects_dir: str,
                  population: str = "", n_subjects: int = 0) -> list[SessionStats]:
    return _run_subject(db, i, seed, mode, subjects_dir, population, n_subjects,
                        on_trial=_WORKER["trials"].put)


def worker_context() -> multiprocessing.context.BaseContext:
    """How workers start: forked from this process where that is safe (Linux, and this
    process runs one thread: nothing else can hold a lock at the fork; it holds no
    database connection then, and batak is imported already, so a worker starts at once);
    else forked from a fresh single-threaded server that imports batak first (about a
    second), or spawned where there is no fork."""
    methods = multiprocessing.get_all_start_methods()
    if sys.platform.startswith("linux") and threading.active_count() == 1:
        return multiprocessing.get_context("fork")
    if "forkserver" in methods:
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(["batak.sim.demo"])
        return ctx
    return multiprocessing.get_context("spawn")


def _run_parallel(jobs: list[tuple], workers: int, tick: Callable[[str], None]
                  ) -> list[SessionStats]:
    """Subjects in worker processes (see ``worker_context``); trial ends come back on a
    pipe for the progress bar (a ``SimpleQueue``: a put is written before it returns, so
    once a subject's future is done its trial ends can all be read). A failing subject
    stops the demo."""
    ctx = worker_context()
    queue = ctx.SimpleQueue()
    try:
        with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_worker_init,
                                 initargs=(queue,)) as pool:
            try:
                # the objects this process has now are never collected in a fork
                # (gc.freeze): a collection there would touch, and so copy, every page it
                # shares with this one
                gc.freeze()
                try:
                    futures = [pool.submit(_queue_trials, *job) for job in jobs]
                finally:
                    gc.unfreeze()
                pending = set(futures)
                while pending:
                    finished, pending = wait(pending, timeout=0.1, return_when=FIRST_EXCEPTION)
                    while not queue.empty():
                        tick(queue.get())
                    for f in finished:
                        f.result()  # re-raises a worker's error here
            except BaseException:
                # stop at once: queued subjects are dropped, running ones stopped (their
                # sessions stay open, as after any crash; the demo is re-run, not resumed)
                workers_now = list(getattr(pool, "_processes", {}).values())
                manager = getattr(pool, "_executor_manager_thread", None)
                pool.shutdown(wait=False, cancel_futures=True)
                for proc in workers_now:
                    proc.terminate()
                # its manager thread finished here, not racing the interpreter's exit hook
                # (which would write to the wake-up pipe the thread closes as it ends)
                if manager is not None:
                    manager.join(timeout=10)
                raise
            while not queue.empty():
                tick(queue.get())
            out: list[SessionStats] = []
            for f in futures:
                out.extend(f.result())
            return out
    finally:
        queue.close()


__all__ = ["DemoResult", "SessionStats", "estimate_trials", "run_demo", "run_session",
           "stable_means", "study_subjects"]
