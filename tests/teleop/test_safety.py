import math

from batak.teleop.arm import ArmGeometry
from batak.teleop.safety import SafetyFlag, SafetyLayer, SafetyLimits

ROBOT = ArmGeometry(0.045, 0.19, 0.16, math.radians(140))
T = 0.001


def layer(**kw):
    lim = dict(joint_min=(-1.2, -0.2, -0.7, -0.1), joint_max=(1.2, 1.6, 2.8, 2.4),
               velocity=(3, 3, 20, 25), acceleration=(60, 60, 400, 500), target_plane_x=0.26,
               wall_margin=0.03, watchdog_s=0.010)
    lim.update(kw)
    s = SafetyLayer(SafetyLimits(**lim), ROBOT, T)
    s.reset((0.0, 0.3, 0.5, 1.0), 0.0)
    return s


def kinds(s):
    return [e.kind for e in s.events]


def test_normal_motion_passes_untouched():
    s = layer()
    th = [0.0, 0.3, 0.5, 1.0]
    for k in range(1, 200):
        v = min(1.0, 0.05 * k)  # accelerating at 50 rad/s^2 (< 60), then 1 and 2 rad/s
        th = [th[0] + v * T, th[1], th[2] - 2 * v * T, th[3]]
        out, _, flags = s.filter(k * T, th, (v, 0, -2 * v, 0))
        assert flags == 0 and out == tuple(th)
    assert s.events == []


def test_joint_limit_fires_and_is_logged():
    s = layer(velocity=(1e5,) * 4, acceleration=(1e9,) * 4)
    out, _, flags = s.filter(T, (0.0, 0.3, 0.5, 2.45), (0, 0, 0, 0))
    assert flags & SafetyFlag.JOINT_LIMIT and out[3] == 2.4
    assert (s.events[0].kind == "joint_limit" and s.events[0].joints == (3,)
            and "joint 4" in s.events[0].reason)


def test_velocity_and_acceleration_limits_fire():
    s = layer()
    out, tdot, flags = s.filter(T, (0.5, 0.3, 0.5, 1.0), (50.0, 0, 0, 0))
    assert flags & SafetyFlag.VELOCITY_LIMIT and flags & SafetyFlag.ACCEL_LIMIT
    assert abs(out[0]) <= 60 * T * T + 1e-12  # first step: v <= a T
    assert tdot[0] == 3.0
    assert set(kinds(s)) >= {"velocity_limit", "accel_limit"}
    # keep pushing: the command approaches at no more than 3 rad/s and never overshoots
    prev = out[0]
    for k in range(2, 2000):
        out, _, _ = s.filter(k * T, (0.5, 0.3, 0.5, 1.0), (0, 0, 0, 0))
        assert out[0] - prev <= 3.0 * T + 1e-12
        assert out[0] <= 0.5 + 1e-12
        prev = out[0]
    assert abs(prev - 0.5) < 1e-6
    assert kinds(s).count("velocity_limit") == 1  # onset logged once, counted every step
    assert s.counts["velocity_limit"] > 100


def test_workspace_wall_cuts_back():
    s = layer(velocity=(1e5,) * 4, acceleration=(1e9,) * 4)
    reach = (0.0, 0.0, math.pi / 2, 0.0)  # arm straight forward: x = 0.35 > 0.26 + 0.03
    out, tdot, flags = s.filter(T, reach, (0, 0, 5.0, 0))
    assert flags & SafetyFlag.WORKSPACE_WALL
    assert s.wall_x(out) <= 0.29 + 1e-9 and s.wall_x(out) > 0.28
    assert tdot == (0, 0, 0, 0)
    assert kinds(s) == ["workspace_wall"]


def test_non_finite_rejected():
    s = layer()
    out, tdot, flags = s.filter(T, (float("nan"), 0.3, 0.5, 1.0), (0, 0, 0, 0))
    assert flags & SafetyFlag.NON_FINITE and out == (0.0, 0.3, 0.5, 1.0) and tdot == (0, 0, 0, 0)
    out, _, flags = s.filter(2 * T, (0.0, 0.3, 0.5, 1.0), (0, math.inf, 0, 0))
    assert flags & SafetyFlag.NON_FINITE
    assert "non_finite" in kinds(s)


def test_watchdog_holds_position():
    s = layer()
    s.filter(T, (0.001, 0.3, 0.5, 1.0), (0, 0, 0, 0))
    held = s.prev[:]
    for k in range(2, 30):  # no fresh command for 28 ms
        out, tdot, flags = s.filter(k * T, (0.5, 0.5, 0.5, 0.5), (1, 1, 1, 1), fresh=False)
        assert out == tuple(held) and tdot == (0, 0, 0, 0)
    assert flags & SafetyFlag.WATCHDOG
    assert "watchdog" in kinds(s)
    out, _, flags = s.filter(30 * T, (0.001, 0.3, 0.5, 1.0), (0, 0, 0, 0), fresh=True)
    assert not flags & SafetyFlag.WATCHDOG


def test_estop_latches_until_reset():
    s = layer()
    s.estop(0.0, "operator pressed e-stop")
    for k in range(1, 5):
        out, tdot, flags = s.filter(k * T, (0.01, 0.3, 0.5, 1.0), (1, 0, 0, 0))
        assert flags & SafetyFlag.ESTOP and out == (0.0, 0.3, 0.5, 1.0) and tdot == (0, 0, 0, 0)
    s.reset_estop(5 * T)
    _, _, flags = s.filter(6 * T, (0.00005, 0.3, 0.5, 1.0), (0, 0, 0, 0))
    assert flags == 0
    assert kinds(s) == ["estop", "estop_reset"]
    assert s.events[0].reason == "operator pressed e-stop"


def test_a_limit_that_comes_back_within_the_gap_is_one_intervention():
    """Braking drops a limit's flag for a tick or two: one episode, one event; a limit
    engaged again after EPISODE_GAP_S is a new intervention."""
    from batak.teleop.safety import EPISODE_GAP_S

    s = layer(velocity=(1e5,) * 4, acceleration=(1e9,) * 4)
    out_of_range, inside = (0.0, 0.3, 0.5, 2.45), (0.0, 0.3, 0.5, 2.39)
    pattern = [out_of_range, inside, inside, out_of_range, out_of_range]
    k = 0
    for cmd in pattern:
        k += 1
        s.filter(k * T, cmd, (0, 0, 0, 0))
    assert kinds(s) == ["joint_limit"] and s.counts["joint_limit"] == 3
    for _ in range(round(EPISODE_GAP_S / T) + 5):
        k += 1
        s.filter(k * T, inside, (0, 0, 0, 0))
    k += 1
    s.filter(k * T, out_of_range, (0, 0, 0, 0))
    assert kinds(s) == ["joint_limit", "joint_limit"] and s.counts["joint_limit"] == 4
