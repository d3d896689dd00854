"""``run_bench()``: the teleoperation benchmark behind ``batak bench teleop``.

Measured for real, in this process:
* ``step_us_<mapping>``: median wall time of one full loop step (mapping + velocity approximator +
  safety + transmission, ``TeleopLoop.compute``) over a recorded reaching trajectory;
* ``batch_samples_per_s``: ``command_batch`` throughput over the same arrays, the slowest mapping;
* ``robot_sim_steps_per_s``: 1 kHz control periods of the simulated robot per second;
* ``loop_period_error_us_*``: |actual period - 1 ms| of the full loop (simulated pilot and robot)
  on the wall clock with its deadline schedule, beside a naive ``time.sleep(T)`` loop doing the
  same work, same run.
"""

from __future__ import annotations

import time

import numpy as np

from batak.clock import WallClock
from batak.teleop.chain import build_loop, build_robot
from batak.teleop.mappings import MAPPINGS
from batak.teleop.rig import load_rig
from batak.teleop.sources import SimulatedPilot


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
