"""``run_bench()``: the teleoperation benchmark behind ``batak bench teleop``.

Measured for real, in this process:
* ``step_us_<mapping>``: median wall time of one full loop step (mapping + velocity approximator +
  safety + transmission, ``TeleopLoop.compute``) over a recorded reaching trajectory;
* ``batch_samples_per_s``: ``command_batch`` throughput over the same arrays, the slowest mapping;
* ``robot_sim_steps_per_s``: 1 kHz control periods of the simulated robot per second;
* ``loop_period_error_us_*``: |actual period - 1 ms| of the full loop (simulated pilot and robot)
  on the wall clock with its deadline schedule, beside a naive ``time.sleep(T)`` loop doing the
  same work, same run.

``run_stress_bench()`` (``--stress``) runs the loop process itself (``TeleopProcess``: simulated
pilot, ``--robot``'s link) with the real-time measures of ``batak.teleop.realtime`` and without
them ("off"), idle and then beside ``StressLoad``: ``loop_period_error_us_p99[_idle|_stress]
[_rt]``; beside each, a bare sleep-and-spin loop with no work under the same measures
(``floor_*``: what the machine gives any loop, the loop's own work is the difference); and the
robot link's time per tick, each run: ``bus_us_per_tick_*`` through actuators (``--robot
emulated:RIG.toml``: the rig's buses served by emulators this bench starts and stops, as the
session's ``--teleop robot=``; ``RIG.toml``, ``serial:URL``), ``robot_link_us_per_tick_*``
the simulated robot's physics (``sim``, which has no bus).
"""

from __future__ import annotations

import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from contextlib import nullcontext
from multiprocessing import get_context

import numpy as np

from batak.clock import WallClock
from batak.errors import TeleopError
from batak.teleop import realtime
from batak.teleop.actuators.emulate import robot_link
from batak.teleop.chain import build_loop, build_robot
from batak.teleop.ipc import LoopSpec, TeleopProcess, sigint_ignored
from batak.teleop.loop import next_tick
from batak.teleop.mappings import MAPPINGS
from batak.teleop.rig import load_rig
from batak.teleop.sources import SimulatedPilot
from batak.teleop.stress import StressLoad


def _pilot(rig, repeat=False, t0=0.0):
    c = rig.human_targets.centres()
    seq = [c["TM"], c["BL"], c["TR"], c["BM"], c["TL"], c["BR"], c["TM"]]
    return SimulatedPilot(rig.human, seq, [0.5] * (len(seq) - 1), rate_hz=rig.loop.rate_hz,
                          t0=t0, repeat=repeat)


def _step_us(rig, name, theta) -> tuple[float, float]:
    loop = build_loop(rig, name, None, None)
    loop.safety.reset(theta[0], 0.0)
    loop.velocity.reset(theta[0])
    T = loop.T
    pc = time.perf_counter_ns
    compute = loop.compute
    times = np.empty(len(theta))
    for k, th in enumerate(theta):
        t = k * T
        a = pc()
        compute(t, th, True)
        times[k] = pc() - a
    return float(np.median(times)) / 1e3, float(np.percentile(times, 99)) / 1e3


def _period_errors(times, T) -> np.ndarray:
    return np.abs(np.diff(np.asarray(times)) - T) * 1e6


def run_bench(loop_seconds: float = 2.0, rig_path=None) -> dict:
    rig = load_rig(rig_path)
    pilot = _pilot(rig)
    theta = [tuple(r) for r in pilot.theta_h] * 2
    out: dict = {}
    for name in MAPPINGS:
        med, p99 = _step_us(rig, name, theta)
        out[f"step_us_{name}"] = round(med, 3)
        out[f"step_us_{name}_p99"] = round(p99, 3)

    arr = np.tile(np.asarray(pilot.theta_h), (60, 1))  # ~200k recorded samples
    rates = {}
    for name, cls in MAPPINGS.items():
        m = cls(rig.human, rig.robot)
        m.command_batch(arr[:1000])
        best = min(_timed(lambda: m.command_batch(arr)) for _ in range(3))  # noqa: B023 - run here
        rates[name] = len(arr) / best
        out[f"batch_samples_per_s_{name}"] = round(rates[name])
    out["batch_samples_per_s"] = round(min(rates.values()))

    robot = build_robot(rig, tuple(theta[0]))
    phi_cmd = rig.transmission.phi_from_theta_batch(np.asarray(theta * 4))
    n = len(phi_cmd)
    phi_dot = np.zeros_like(phi_cmd)
    out["robot_sim_steps_per_s"] = round(
        n / min(_timed(lambda: robot.simulate(phi_cmd, phi_dot)) for _ in range(2)))

    steps = int(loop_seconds * rig.loop.rate_hz)
    clock = WallClock()
    loop = build_loop(rig, "task3d", _pilot(rig, True, clock.now()), clock, theta0=tuple(theta[0]))
    loop.run(steps, record_ticks=True)
    err = _period_errors(loop.tick_times, loop.T)
    out["loop_period_error_us_median"] = round(float(np.median(err)), 2)
    out["loop_period_error_us_p99"] = round(float(np.percentile(err, 99)), 2)
    out["loop_overruns"] = loop.overruns

    naive = build_loop(rig, "task3d", _pilot(rig, True, time.perf_counter()), clock,
                       theta0=tuple(theta[0]))
    naive.start()
    ticks = []
    T = naive.T
    for _ in range(steps):
        time.sleep(T)
        now = time.perf_counter()
        ticks.append(now)
        naive.tick(now)
    err_n = _period_errors(ticks, T)
    out["loop_period_error_us_median_naive"] = round(float(np.median(err_n)), 2)
    out["loop_period_error_us_p99_naive"] = round(float(np.percentile(err_n, 99)), 2)
    return out


def _timed(fn) -> float:
    a = time.perf_counter()
    fn()
    return time.perf_counter() - a


GOAL_P99_US = 100.0
GOAL_RATIO = 5.0
NO_BUS = ("none: --robot sim has no actuator bus (--robot "
          "emulated:protocols/rig_wang2021_arm.toml runs the paper's arm, emulated)")


def _loop_process_ticks(seconds: float, mode: str, robot: str,
                        rig_path: str | None) -> tuple[dict, dict]:
    """Run the loop process for ``seconds`` and return (its tick record, its final health)."""
    proc = TeleopProcess(LoopSpec(mapping="task3d", robot=robot, rig_path=rig_path,
                                  max_s=seconds, realtime=mode, record_ticks=True))
    try:
        proc.start(timeout=120.0)
        health = proc.wait_stopped(timeout=seconds + 60.0)
    finally:
        proc.stop()
    if proc.ticks is None:
        raise TeleopError(f"the loop process ({mode}) ended without its tick record")
    return proc.ticks, health


def bare_loop_ticks(steps: int, mode: str, T: float = 0.001) -> np.ndarray:
    """A sleep-and-spin loop doing nothing, under ``mode``'s measures (run in a child): the
    loop's schedule (WallClock, next_tick's skipping) without the loop's work."""
    realtime.apply(realtime.plan(mode, frozenset(os.sched_getaffinity(0))))
    clock = WallClock()
    times = np.empty(steps)
    t0 = clock.now()
    k = n = 0
    while k < steps:
        k = next_tick(t0, k + 1, T, clock.now())
        clock.sleep_until(t0 + k * T)
        times[n] = clock.now()
        n += 1
    return times[:n]


def _in_child(fn, *args):
    """``fn(*args)`` in a fresh spawned process (its real-time measures die with it)."""
    pool = ProcessPoolExecutor(1, mp_context=get_context("spawn"))
    try:
        with sigint_ignored():  # the pool starts its worker here
            job = pool.submit(fn, *args)
        return job.result()
    finally:
        pool.shutdown(cancel_futures=True)


def _stats(base: str, suffix: str, values_us: np.ndarray, out: dict, mid="median") -> None:
    out[f"{base}_{mid}{suffix}"] = round(float(np.median(values_us)), 2)
    out[f"{base}_p99{suffix}"] = round(float(np.percentile(values_us, 99)), 2)
    out[f"{base}_max{suffix}"] = round(float(values_us.max()), 2)


def run_stress_bench(loop_seconds: float = 2.0, robot: str = "sim", workers: int | None = None,
                     mem_mb: int = 64) -> dict:
    """Period error of the loop process with and without the real-time measures, idle and
    beside a load of ``workers`` processes of ``mem_mb`` each (all in this one run), through
    ``robot`` (``sim``, ``serial:URL``, ``RIG.toml``, ``emulated:RIG.toml``); emulators
    started for it are stopped on every way out, Ctrl-C too."""
    with tempfile.TemporaryDirectory(prefix="batak-bench-") as tmp:
        kind, rig_path, emulated = robot_link(robot, tmp)
        with emulated or nullcontext():
            return _stress_runs(loop_seconds, kind, rig_path, workers, mem_mb)


def _stress_runs(loop_seconds, robot, rig_path, workers, mem_mb) -> dict:
    out: dict = {}
    steps = int(loop_seconds * 1000)
    budget = 4 * loop_seconds + 240.0  # two loop starts on a busy machine, then it stops
    for phase in ("idle", "stress"):
        load = StressLoad(workers, mem_mb, budget) if phase == "stress" else nullcontext()
        with load:
            if phase == "stress":
                out["stress_workers"], out["stress_mem_mb"] = load.workers, mem_mb
            for mode, tag in (("fifo", "_rt"), ("off", "")):
                sfx = f"_{phase}{tag}"
                ticks, health = _loop_process_ticks(loop_seconds, mode, robot, rig_path)
                _stats("loop_period_error_us", sfx,
                       _period_errors(ticks["tick_times"], ticks["T"]), out)
                out[f"loop_overruns{sfx}"] = health["overruns"]
                if mode != "off":
                    out[f"realtime_{phase}"] = health["realtime"]
                # the first tick's link time holds loop.start's read (a rig's configuration)
                link_us = ticks["link_s"][1:] * 1e6
                if robot == "sim":
                    if mode != "off":
                        _stats("robot_link_us_per_tick", f"_{phase}", link_us, out)
                else:
                    _stats("bus_us_per_tick", sfx, link_us, out, mid="p50")
                bare = _in_child(bare_loop_ticks, steps, mode)
                _stats("floor_period_error_us", sfx, _period_errors(bare, 0.001), out)
            if phase == "stress":  # else the figures were not measured beside it
                out["stress_load_ran_throughout"] = all(p.is_alive() for p in load.procs)
    if robot == "sim":
        out["bus_us_per_tick"] = NO_BUS
    rt, plain = out["loop_period_error_us_p99_stress_rt"], out["loop_period_error_us_p99_stress"]
    met = rt <= GOAL_P99_US and rt * GOAL_RATIO <= plain
    out["stress_goal"] = (f"{'met' if met else 'not met'}: p99 {rt:.0f} us with the measures "
                          f"(goal <= {GOAL_P99_US:.0f} us and <= {plain:.0f} / {GOAL_RATIO:.0f})")
    return out
