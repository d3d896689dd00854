"""How the simulated robot follows a stroke its teleoperator plans straight, and what two
remedies would give (batak/sim/ASSUMPTIONS.md, "Known differences"): the figures behind the
expected failure in test_findings.py. ``python -m tests.simdriver.tracking`` prints them.

A stroke is the subject's own plan (``SimulatedSubject.path`` with the rig as its teleop:
straight and minimum-jerk for the robot's end-effector, paced), sampled at the loop's 1 kHz
with rests before and after, and run through the whole chain with the safety layer
(``simulate_chain``). Route (b) reruns it on a rig with other PD gains; route (a) lets the
subject learn, repetition by repetition, the command whose robot response follows the
planned line (anticipatory P-type iterative learning with a low-pass Q filter: Bristow,
Tharayil & Alleyne 2006, IEEE Control Systems 26(3)), the robot's response always the
chain's own (``simulate_chain``) and the fist the static map's inverse
(``SimulatedRig.invert``).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time

import numpy as np
from scipy.ndimage import gaussian_filter1d

from batak.analysis.trajectories import straightness
from batak.board.virtual import BoardWorld, VirtualBoard
from batak.builtin import SUBJECTS_DIR
from batak.clock import VirtualClock
from batak.engine.protocol import load_protocol
from batak.sim.behaviour import SimulatedSubject
from batak.sim.driver import SimulatedRig
from batak.sim.subject_file import load_subject
from batak.store.records import SealedMapping
from batak.teleop import arm
from batak.teleop.chain import simulate_chain
from batak.teleop.control import PDGains
from batak.teleop.rig import Rig, load_rig
from batak.teleop.sources import NATURAL_SWIVEL

TARGETS = ("TL", "TM", "TR", "BL", "BM", "BR")
STROKES = (("TR", "BR"), ("TL", "BR"), ("TL", "TR"), ("BL", "TM"))
REST_BEFORE_S, REST_AFTER_S = 0.1, 0.4
DURATION_S = 0.3
"""The subject's planned duration; the pace floor lengthens the longer strokes."""
LEARN = {"repetitions": 10, "gain": 0.5, "lead_s": 0.015, "q_sigma_s": 0.008}
"""Route (a)'s learner: per repetition the robot's error, advanced by ``lead_s`` (the robot
lags) and smoothed by a Gaussian Q filter, is added to the goal at ``gain``."""


def rig_for(subject: str, mapping: str, rig: Rig | None = None) -> SimulatedRig:
    """A robot-section SimulatedRig for one subject file and mapping (no session run)."""
    protocol, rig = load_protocol("wang2021"), rig or load_rig()
    targets = tuple(tuple(float(v) * rig.robot.length for v in protocol.targets_ndl[n])
                    for n in TARGETS)
    clock = VirtualClock()
    board = VirtualBoard(clock, BoardWorld(seed=0, positions=targets))
    person = SimulatedSubject(load_subject(SUBJECTS_DIR / f"{subject}.toml"),
                              np.random.default_rng(0))
    sim = SimulatedRig(person, board, clock, protocol, "robot", rig=rig)
    sim.switch_mapping(SealedMapping("A", mapping))
    return sim


def with_gains(rig: Rig, kp_scale: float, zeta: float | None = None) -> Rig:
    """The rig with every kp times ``kp_scale`` and kd set for damping ratio ``zeta`` of each
    actuator's inertia and viscous damping (None: kd times sqrt(kp_scale), the same ratio)."""
    kp = tuple(k * kp_scale for k in rig.gains.kp)
    if zeta is None:
        kd = tuple(d * math.sqrt(kp_scale) for d in rig.gains.kd)
    else:
        kd = tuple(max(0.0, 2 * zeta * math.sqrt(k * a.inertia) - a.damping)
                   for k, a in zip(kp, rig.actuators, strict=True))
    return dataclasses.replace(rig, gains=PDGains(kp, kd))


def planned(sim: SimulatedRig, a: str, b: str, duration_s: float = DURATION_S) -> np.ndarray:
    """The fist at 1 kHz over the subject's stroke from target a to b, rests included."""
    path = sim.subject.path(sim.fist_targets[a], sim.fist_targets[b], duration_s, sim)
    t = np.arange(-round(REST_BEFORE_S * 1000), round((path.duration_s + REST_AFTER_S) * 1000))
    return path.position(np.clip(t * 1e-3, 0.0, path.duration_s))


def robot_path(sim: SimulatedRig, fist: np.ndarray, rig: Rig | None = None):
    """The chain's response to the fist (1 kHz): robot end-effector (N, 3), safety flags."""
    th = arm.ik_position_batch(sim.human, fist, np.full(len(fist), NATURAL_SWIVEL), 1.0, 0.0)
    r = simulate_chain(th, sim.mapping, rig=rig or sim.rig, safety=True)
    return r.robot_ee, r.flags


def tracking(sim: SimulatedRig, fist: np.ndarray, rig: Rig | None = None) -> dict:
    """Lag at mid-stroke (ms), overshoot and largest sideways bow (% of the chord), path over
    chord of the robot's and of the fist's path, ticks the safety layer changed."""
    ee, flags = robot_path(sim, fist, rig)
    goal = sim.robot_points(fist)  # where the robot would be if it followed without lag
    p0, d = goal[0], goal[-1] - goal[0]
    chord = float(np.linalg.norm(d))
    u = d / chord
    along, along_goal = (ee - p0) @ u, (goal - p0) @ u
    side = np.linalg.norm((ee - p0) - np.outer(along, u), axis=1)
    lag = int(np.argmax(along >= chord / 2)) - int(np.argmax(along_goal >= chord / 2))
    return {"lag_ms": float(lag), "overshoot_pct": 100 * (along.max() - chord) / chord,
            "bow_pct": 100 * side.max() / chord, "robot": straightness(ee),
            "fist": straightness(fist), "limited_ticks": int((flags != 0).sum())}


def learnt(sim: SimulatedRig, fist: np.ndarray, repetitions: int = LEARN["repetitions"]):
    """Route (a): the fist path after ``repetitions`` of learning to make the robot follow the
    planned line (the robot's path under the plan ``fist``), and the CPU seconds it took."""
    line = sim.robot_points(fist)
    goal, lead = line.copy(), round(LEARN["lead_s"] * 1000)
    t0 = time.process_time()
    for _ in range(repetitions):
        ee, _ = robot_path(sim, fist)
        e = line - ee
        e = np.vstack([e[lead:], np.repeat(e[-1:], lead, axis=0)])
        goal = goal + LEARN["gain"] * gaussian_filter1d(e, LEARN["q_sigma_s"] * 1000, axis=0,
                                                        mode="nearest")
        fist, _ = sim.invert(fist, goal)
    return fist, time.process_time() - t0


def _row(label: str, m: dict) -> str:
    return (f"{label:28s} lag {m['lag_ms']:4.0f} ms  overshoot {m['overshoot_pct']:5.2f} %  "
            f"bow {m['bow_pct']:5.2f} %  robot {m['robot']:.4f}  fist {m['fist']:.4f}  "
            f"limited {m['limited_ticks']}")


def main() -> None:
    for mapping in ("joint", "task"):
        sim = rig_for("S01", mapping)
        for a, b in STROKES:
            fist = planned(sim, a, b)
            print(_row(f"{mapping} {a}-{b} default", tracking(sim, fist)))
            for scale, zeta in ((4, None), (16, None), (16, 0.5)):
                rig = with_gains(sim.rig, scale, zeta)
                print(_row(f"  (b) kp x{scale} zeta {zeta or 'same'}", tracking(sim, fist, rig)))
            fl, cpu = learnt(sim, fist)
            print(_row(f"  (a) learnt, {cpu:.2f} s CPU", tracking(sim, fl)))
    print("route (a) over the 42 strokes between two of the targets and home, S01-S06: fist "
          "minus robot path/chord before / after learning, median (mean)")
    for subject in ("S01", "S02", "S03", "S04", "S05", "S06"):
        line = [subject]
        for mapping in ("joint", "task"):
            sim = rig_for(subject, mapping)
            sim.fist_targets["home"] = sim.fist_home
            gaps = []
            for a, b in itertools.permutations([*TARGETS, "home"], 2):
                fist = planned(sim, a, b)
                before, after = tracking(sim, fist), tracking(sim, learnt(sim, fist)[0])
                gaps.append((before["fist"] - before["robot"], after["fist"] - after["robot"]))
            g = np.array(gaps)
            line.append(f"{mapping} {np.median(g[:, 0]):+.4f} ({g[:, 0].mean():+.4f}) / "
                        f"{np.median(g[:, 1]):+.4f} ({g[:, 1].mean():+.4f})")
        print("  ".join(line), flush=True)

if __name__ == "__main__":
    main()
