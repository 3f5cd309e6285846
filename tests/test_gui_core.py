"""Pure core of the GUI (no Qt, no rclpy): unit mapping, interlocks, throttle, service picking."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ctr_description import constraints as C
from ctr_description import load_robot, robot_from_dict
from ctr_gui.core import (
    CommandState,
    DiagnosticsSummary,
    InputError,
    Throttle,
    check_target,
    joint_axes,
    limit_joint,
    parse_number,
    pick_services,
    reached,
)

RIG = load_robot("rig_3tube")
L = RIG.lengths


def test_axes_map_display_units_to_si_and_back():
    axes = joint_axes(RIG)
    assert [a.name for a in axes] == RIG.joint_names
    ext1, rot1 = axes[0], axes[3]
    assert (ext1.lo, ext1.hi) == pytest.approx((7.7, 104.7))
    assert (rot1.lo, rot1.hi) == (-180.0, 180.0)  # unbounded rotation: GUI range
    assert ext1.from_display(90.0) == pytest.approx(0.090 - L[0], abs=1e-15)  # beta = l - L
    assert ext1.to_display(ext1.from_display(90.0)) == pytest.approx(90.0)
    assert rot1.from_display(45.0) == pytest.approx(math.pi / 4)
    assert ext1.from_ticks(9000) == pytest.approx(0.090 - L[0])
    assert ext1.to_ticks(0.090 - L[0]) == 9000
    assert axes[1].tick_range == (10, 5000)  # 0.1 mm (min tip gap) .. 50 mm


def test_parse_number_rejects_nan_inf_and_text():
    assert parse_number(" 12,5 ", "x") == 12.5
    for bad in ("nan", "NaN", "inf", "-inf", "", "abc"):
        with pytest.raises(InputError, match="x"):
            parse_number(bad, "x")


HOME_MM = (104.7, 50.0, 22.0)


@pytest.mark.parametrize(
    ("start_mm", "index", "value_mm", "expect_mm", "why"),
    [
        (HOME_MM, 0, 10.0, 50.1, "tube 1 tip must stay >= 0.10 mm beyond the tip of tube 2"),
        (HOME_MM, 0, 200.0, 104.7, "tube 1 travel limit"),
        (HOME_MM, 1, 60.0, 50.0, "tube 2 travel limit"),
        ((30.0, 25.0, 22.0), 1, 40.0, 29.9, "tube 2 tip must stay >= 0.10 mm behind the tip of tube 1"),
        (HOME_MM, 2, 60.0, 22.0, "tube 3 travel limit"),
        (HOME_MM, 1, 10.0, 22.1, "tube 2 tip must stay >= 0.10 mm beyond the tip of tube 3"),
        ((30.0, 20.0, 10.0), 2, 30.0, 19.9, "tube 3 tip must stay >= 0.10 mm behind the tip of tube 2"),
    ],
)
def test_limit_joint_stops_at_the_boundary_and_says_why(start_mm, index, value_mm, expect_mm, why):
    q = np.concatenate([np.array(start_mm) / 1e3 - L, np.zeros(3)])
    assert C.is_feasible(RIG, q)
    q2, reason = limit_joint(RIG, q, index, value_mm / 1e3 - L[index])
    assert C.is_feasible(RIG, q2)
    assert (q2[index] + L[index]) * 1e3 == pytest.approx(expect_mm, abs=1e-9)
    others = np.delete(np.arange(6), index)
    np.testing.assert_array_equal(q2[others], q[others])  # the other joints are held
    assert reason is not None and why in reason


def test_carriage_clearance_interlock():
    d = RIG.to_dict()
    d["tubes"][1]["length"] = 0.12  # tube 2 only 120 - 72.75 = 47.25 mm longer than tube 3
    robot = robot_from_dict(d)
    q = np.concatenate([np.array([0.06, 0.047, 0.0]) - robot.lengths, np.zeros(3)])
    assert C.is_feasible(robot, q)
    q2, reason = limit_joint(robot, q, 1, 0.049 - robot.lengths[1])
    assert C.is_feasible(robot, q2) and "carriage clearance" in reason
    assert q2[1] + robot.lengths[1] == pytest.approx(robot.lengths[1] - robot.lengths[2])


def test_limit_joint_passes_feasible_moves_unchanged():
    q = C.project(RIG, RIG.home_configuration)
    q2, reason = limit_joint(RIG, q, 0, 0.080 - L[0])
    assert reason is None and q2[0] == 0.080 - L[0]
    q3, reason = limit_joint(RIG, q, 4, 2.0)
    assert reason is None and q3[4] == 2.0


def test_limit_joint_never_leaves_the_feasible_set():
    rng = np.random.default_rng(1)
    qs = C.sample(RIG, 300, rng)
    for q in qs:
        k = int(rng.integers(6))
        v = q[k] + rng.normal(0, 0.05 if k < 3 else 3.0)
        q2, _ = limit_joint(RIG, q, k, v)
        assert C.is_feasible(RIG, q2)


def test_bounded_rotation_is_clipped_with_a_reason():
    d = RIG.to_dict()
    d["joint_limits"]["rotation"] = [[-1.0, 1.0], None, None]
    robot = robot_from_dict(d)
    assert joint_axes(robot)[3].lo == pytest.approx(-1.0 * 180 / math.pi)
    q = C.project(robot, robot.home_configuration)
    q2, reason = limit_joint(robot, q, 3, 2.0)
    assert q2[3] == 1.0 and "rotation limited" in reason


def test_command_state_entries():
    s = CommandState(RIG)
    assert C.is_feasible(RIG, s.q) and not s.touched
    out = s.set_joint_display(3, "nan")
    assert not out.accepted and out.level == "error" and "NaN" in out.message
    out = s.set_joint_display(0, "500")
    assert not out.accepted and "outside its range" in out.message
    out = s.set_joint_display(3, "90")
    assert out.accepted and out.q[3] == pytest.approx(math.pi / 2) and s.touched
    out = s.set_joint_display(0, "20")  # below tube 2 (50 mm): limited
    assert out.accepted and out.level == "warn" and "interlock" in out.message
    assert (out.q[0] + L[0]) * 1e3 == pytest.approx(50.1)
    bad = s.q.copy()
    bad[0] = -L[0] + 0.2  # beyond the travel limit: projected
    out = s.set_configuration(bad, "sync")
    assert out.accepted and out.level == "warn" and C.is_feasible(RIG, out.q)
    out = s.set_configuration(np.full(6, np.nan), "sync")
    assert not out.accepted


def test_throttle_rate_change_only_and_trailing_edge():
    th: Throttle[np.ndarray] = Throttle(10.0)  # 0.1 s
    a, b, c = np.zeros(2), np.ones(2), np.full(2, 2.0)
    assert th.submit(a, 0.0) is a
    assert th.submit(a, 0.5) is None  # unchanged: not sent again
    assert th.submit(b, 0.55) is b
    assert th.submit(c, 0.56) is None  # too soon: held back
    assert th.poll(0.60) is None
    assert th.poll(0.66) is c  # trailing edge
    assert th.poll(0.9) is None
    assert th.submit(b, 0.67) is None  # held back ...
    assert th.submit(c, 0.68) is None  # ... then back to the value last sent: nothing left to send
    assert th.poll(1.2) is None
    th.reset()
    assert th.submit(c, 1.21) is c  # after reset the same value goes out again
    sent = [t for t in np.arange(0, 2, 0.001) if th.submit(np.array([t]), t) is not None]
    assert len(sent) <= 21 and np.all(np.diff(sent) >= 0.1 - 1e-9)
    with pytest.raises(ValueError):
        Throttle(0.0)


def test_pick_services_by_basename_type_and_namespace():
    graph = [
        ("/ctr_sim/stop", ["std_srvs/srv/Trigger"]),
        ("/robot2/ctr_sim/stop", ["std_srvs/srv/Trigger"]),
        ("/bridge/stop", ["std_srvs/srv/SetBool"]),
        ("/bridge/emergency_stop", ["std_srvs/srv/Trigger"]),
        ("/robot2/bridge/arm", ["std_srvs/srv/SetBool"]),
    ]
    assert pick_services(graph, "stop", "std_srvs/srv/Trigger") == ["/ctr_sim/stop", "/robot2/ctr_sim/stop"]
    assert pick_services(graph, "stop", "std_srvs/srv/Trigger", "/robot2") == ["/robot2/ctr_sim/stop"]
    assert pick_services(graph, "arm", "std_srvs/srv/SetBool", "robot2") == ["/robot2/bridge/arm"]
    assert pick_services(graph, "arm", "std_srvs/srv/SetBool", "/robot") == []


def test_diagnostics_headline_is_the_worst_latest():
    d = DiagnosticsSummary()
    assert d.headline() is None
    d.update([("sim", 0, "idle"), ("bridge", 2, "alarm")])
    assert d.headline() == (2, "ERROR bridge: alarm")
    d.update([("bridge", 0, "ok")])
    assert d.headline()[0] == 0


class FakeWorkspace:
    """A ball of radius 50 mm around (0, 0, 50) mm."""

    c = np.array([0.0, 0.0, 0.05])

    def contains(self, p):
        return np.linalg.norm(np.asarray(p) - self.c, axis=-1) <= 0.05

    def nearest(self, p):
        p = np.asarray(p, dtype=float)
        v = p - self.c
        n = np.linalg.norm(v, axis=-1, keepdims=True)
        return np.where(n <= 0.05, p, self.c + v / n * 0.05)


def test_check_target_limits_to_the_workspace():
    p, msg, ok = check_target(np.array([0.0, 0.0, 0.06]), FakeWorkspace())
    assert ok and msg is None and p[2] == 0.06
    p, msg, ok = check_target(np.array([0.0, 0.0, 0.2]), FakeWorkspace())
    assert ok is False and p[2] == pytest.approx(0.1) and "outside the reachable workspace" in msg
    p, msg, ok = check_target(np.array([0.0, 0.0, 0.2]), None)
    assert ok is None and p[2] == 0.2
    with pytest.raises(InputError):
        check_target(np.array([np.nan, 0, 0]), FakeWorkspace())


def test_reached_compares_with_tolerances_and_wraps_rotations():
    q = C.project(RIG, RIG.home_configuration)
    assert reached(RIG, q, q)
    m = q.copy()
    m[0] += 4e-5
    m[4] += 2 * math.pi - math.radians(0.1)  # the same angle one turn on, 0.1 deg short
    assert reached(RIG, m, q)
    m[1] += 1e-4  # 0.1 mm off
    assert not reached(RIG, m, q)
    m = q.copy()
    m[5] += math.radians(0.5)
    assert not reached(RIG, m, q)
