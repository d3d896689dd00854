"""``run_demo``: a whole simulated study on virtual time, through the code the hardware uses.

For each simulated subject S01..S0n: both sections of the protocol, each a real session
(``open_or_resume`` + ``SessionRunner``) against a ``VirtualBoard`` behind ``VirtualPort`` +
``BoardClient`` (the wire codec included), a ``ScriptedOperator`` for the prompts and the
blinded mapping switch, samples through ``SampleWriter``; the subject is a
``SimulatedRig`` driving the real teleop chain. Seeded: the same seed gives the same hits.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from batak.board.client import BoardClient
from batak.board.virtual import BoardWorld, VirtualBoard, VirtualPort
from batak.clock import VirtualClock
from batak.engine.protocol import load_protocol
from batak.engine.runner import ScriptedOperator, SessionRunner
from batak.engine.study import create_study, open_or_resume, study_protocol
from batak.sim.behaviour import SimulatedSubject
from batak.sim.driver import SimulatedRig
from batak.sim.subject_file import load_subjects
from batak.store import open_store
from batak.store.sample_writer import SampleWriter
from batak.teleop.rig import load_rig

SUBJECTS_DIR = Path(__file__).resolve().parents[2] / "subjects"
STABLE_WINDOW = 10
"""Stable mean: mean of the last ten complete trials' means (the paper's definition)."""

Progress = Callable[[int, int, str], None]
SIM_POLL_S = 0.25
"""The scripted operator answers at once, so the runner need not wake often for it."""


@dataclass(frozen=True)
class SessionStats:
    subject: str
    section: str
    status: str
    sim_s: float
    trials: int


@dataclass
class DemoResult:
    db: str
    seed: int
    protocol: str
    summary: list[dict] = field(default_factory=list)
    """One row per subject x section x mapping code x test: trials, stable_mean_ms."""
    sessions: list[SessionStats] = field(default_factory=list)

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
    client = BoardClient(lambda: VirtualPort(board, clock), clock)
    hello = client.connect()
    rig_config = hashlib.sha256(Path(rig.source).read_bytes()).hexdigest()[:16]
    sid, engine = open_or_resume(
        store, subject.code, section, "simulator", f"virtual rig {rig_config}", length,
        firmware=".".join(map(str, (hello.fw_major, hello.fw_minor, hello.fw_patch))),
        board_id=f"{hello.board_id:08x}", boot_count=hello.boot_count, track_home=True)
    sim = SimulatedRig(subject, board, clock, protocol, section, rig=rig, mode=mode,
                       engine=engine)
    writer = SampleWriter(store, sid, threaded=False, clock=clock)
    count = [0]

    def on_action(action) -> None:
        if type(action).__name__ == "EndTrial":
            count[0] += 1
            if on_trial is not None:
                on_trial()

    runner = SessionRunner(engine, client, store, sid, ScriptedOperator(), effector=sim,
                           switch_mapping=sim.switch_mapping, sample_writer=writer,
                           on_action=on_action, poll_s=SIM_POLL_S)
    status = runner.run()
    writer.close()
    client.close()
    return sid, SessionStats(subject.code, section, status, clock.now(), count[0])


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


def run_demo(db: str, protocol: str = "wang2021", n_subjects: int = 6, seed: int = 0,
             progress: Progress | None = None, *, mode: str = "fast",
             subjects_dir: str | Path = SUBJECTS_DIR) -> DemoResult:
    """Create the study in ``db``, run every subject's two sections, summarise."""
    params = load_subjects(subjects_dir)
    if not 1 <= n_subjects <= len(params):
        raise ValueError(f"n_subjects must be 1..{len(params)}, got {n_subjects}")
    params = params[:n_subjects]
    proto = load_protocol(protocol)
    store = open_store(db, create=True)
    try:
        create_study(store, proto, seed=seed, n_slots=n_subjects)
        for p in params:
            a = p.anthropometrics
            sha = hashlib.sha256(Path(p.source).read_bytes()).hexdigest() if p.source else None
            store.add_subject(p.code, a.l1_m, a.upper_arm_m, a.forearm_m, sha)
        rig = load_rig()
        total = estimate_trials(proto, len(proto.mappings)) * n_subjects
        result = DemoResult(db=db, seed=seed, protocol=proto.name)
        done = [0]
        for i, p in enumerate(params):
            subject = SimulatedSubject(p, np.random.default_rng([seed, i]))
            for section in ("human", "robot"):
                label = f"{p.code} {section}"

                def tick(label=label) -> None:
                    done[0] += 1
                    if progress is not None:
                        progress(done[0], max(total, done[0]), label)

                _, stats = run_session(store, subject, section, seed=seed * 1000 + i, rig=rig,
                                       mode=mode, on_trial=tick)
                result.sessions.append(stats)
        result.summary = stable_means(store)
        return result
    finally:
        store.close()


__all__ = ["DemoResult", "SessionStats", "estimate_trials", "run_demo", "run_session",
           "stable_means"]
