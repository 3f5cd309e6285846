"""Fault injection: the bridge node against two GRBL emulators on ptys when things go wrong.

Each test reproduces a defect found on the bridge as it was (issue 17): a board that resets
without dropping USB, a planner backlog, stop during homing, arm during a stop, homing from a
pose where GRBL's Z-first cycle breaks the tube order, crashes on differing homing outcomes,
oversized and stale commands, the status mask, arming under slow polling. A sampler watches
the emulators' *physical* carriages (which survive resets) against the joint constraints.
"""

from __future__ import annotations

import math
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from hw_rig import (
    MAPPING,
    NAMES,
    ROBOT,
    STEPS,
    PhysicalSampler,
    Rig,
    make_emulator,
    mid_config,
    rig_fixture,  # noqa: F401  (the `rig` fixture)
)

from ctr_description.constraints import is_feasible
from ctr_hw_bridge.homing import DEFAULT_CYCLES, homing_violation
from ctr_hw_bridge.safety_states import Mode


def g1_count(pe) -> int:
    return sum("G1" in ln for ln in pe.emulator.lines_received)


def glide(rig: Rig, q, timeout: float = 20.0, expect=None) -> None:
    """Stream q at 50 Hz until joint_states show it (or ``expect``, where q is not reachable) reached."""
    expect = q if expect is None else expect
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        rig.command(q)
        time.sleep(0.02)
        m = rig.latest(time.monotonic() - 0.1)
        if m is not None and np.all(np.abs(m - expect) <= 2 * STEPS):
            return
    raise AssertionError(f"did not reach {expect} (at {rig.latest()})")


def stopped_moving(pe, since: float, timeout: float = 20.0) -> float:
    """Time at which the emulated board came to rest (polled every 5 ms)."""
    end = since + timeout
    while time.monotonic() < end:
        if not pe.emulator.moving:
            return time.monotonic()
        time.sleep(0.005)
    raise AssertionError("board kept moving")


def unlocks(rig: Rig) -> list[str]:
    return [ln for pe in rig.emus.values() for ln in pe.emulator.lines_received if ln.strip().upper() == "$X"]


# ----------------------------------------------------------------------------- item 1


@pytest.mark.parametrize("late_ok", [False, True])
def test_board_reset_without_usb_drop_means_position_lost(rig, late_ok):
    rig.home_and_arm()
    sampler = PhysicalSampler(rig.emus)
    tr = rig.emus["translation"]
    with rig.streaming(mid_config()):
        assert rig.ros.wait_for(lambda: tr.emulator.state == "Run", 5.0)
        time.sleep(0.3)
        tr.emulator.hardware_reset(late_ok=late_ok)  # brown-out: banner, MPos 0, carriages stay put
        assert rig.ros.wait_for(lambda: rig.node.safety.mode is Mode.FAULT, 2.0), rig.node.safety.state
        time.sleep(0.1)
        n_lines = g1_count(tr)
        n_states = len(rig.states)
        time.sleep(0.8)  # the command stream goes on
        assert g1_count(tr) == n_lines  # nothing more was streamed onto the reset board
        assert len(rig.states) <= n_states + 1  # joint_states suspended: the origin is gone
    st = rig.node.safety.state
    assert st.position_lost and "reset by itself" in st.why
    r = rig.call("stop")  # the stop sequence is what used to send $X on the lost origin
    assert not rig.call("arm", True).success
    assert not unlocks(rig)
    assert g1_count(tr) == n_lines
    sampler.stop()
    assert sampler.samples > 100 and not sampler.violations, sampler.violations[:3]
    assert r.success or "fault" in r.message
    rig.home_and_arm()  # recovery is homing
    assert rig.node.safety.mode is Mode.ARMED


# ----------------------------------------------------------------------------- item 2


def far_pair() -> tuple[np.ndarray, np.ndarray]:
    a = mid_config()
    b = a + np.array([0.035, 0.015, 0.008, 3.0, -3.0, 2.0])
    assert is_feasible(ROBOT, a) and is_feasible(ROBOT, b)
    return a, b


def test_latest_target_is_reached_after_a_burst_of_far_targets(rig):
    rig.home_and_arm()
    a, b = far_pair()
    glide(rig, a)
    for k in range(100):  # 2 s of far-apart targets at 50 Hz
        rig.command(b if k % 2 == 0 else a)
        time.sleep(0.02)
    final = 0.5 * (a + b)
    q_now = rig.latest()
    travel = rig.node.core.plan(final, q_now).duration
    t0 = time.monotonic()
    glide(rig, final, timeout=travel + 10.0)
    took = time.monotonic() - t0
    # the bar (travel + 0.5 s) is measured in bench/bridge_rate.py; here: no backlog (was > 90 s)
    assert took <= travel + 2.0, (took, travel)
    for pe in rig.emus.values():
        assert pe.emulator.overruns == 0


def test_motion_outliving_a_dead_bridge_is_bounded(rig):
    rig.home_and_arm()
    a, b = far_pair()
    glide(rig, a)
    t_end = time.monotonic() + 0.6
    while time.monotonic() < t_end:  # heading for a target 15 s of travel away
        rig.command(b)
        time.sleep(0.02)
    assert all(pe.emulator.moving for pe in rig.emus.values())
    for client in rig.node.boards.values():  # SIGKILL: the client threads stop without a word
        client._stop.set()
        client._thread.join()
    t_dead = time.monotonic()
    rests = [stopped_moving(pe, t_dead) - t_dead for pe in rig.emus.values()]
    horizon = rig.node.boards["translation"].horizon
    # queued motion <= horizon; then GRBL decelerates (0.2 s translation, 0.25 s rotation)
    assert max(rests) <= horizon + 0.6, rests


# ----------------------------------------------------------------------------- item 3


def test_stop_during_homing_aborts_it_at_once(rig):
    fut = rig.srv["home"].call_async(rig.Trigger.Request())
    assert rig.ros.wait_for(lambda: all(pe.emulator.state == "Home" for pe in rig.emus.values()), 5.0)
    time.sleep(0.3)
    t0 = time.monotonic()
    r = rig.call("stop")
    took = time.monotonic() - t0
    assert took < 1.5, took  # it used to wait for the homing lock (7.6 s measured)
    for b, pe in rig.emus.items():
        resets = [e for e in pe.emulator.realtime_log if e[1] == 0x18 and e[0] >= t0]
        assert resets and resets[0][2] == "Home", (b, pe.emulator.realtime_log[-5:])
    assert rig.ros.wait_for(fut.done, 10.0)
    assert not fut.result().success
    assert not rig.node.safety.homed and r is not None
    t1 = time.monotonic()
    for pe in rig.emus.values():
        assert stopped_moving(pe, t1, 2.0) - t1 < 0.5


# ----------------------------------------------------------------------------- item 4


def test_arm_is_refused_during_a_stop_and_nothing_moves_after_stop(rig):
    rig.home_and_arm()
    _, b = far_pair()
    replies: list[tuple[float, float, str, bool, str]] = []  # (sent, answered, service, success, message)

    def call(name, data=None):
        t = time.monotonic()
        r = rig.call(name, data)
        replies.append((t, time.monotonic(), name, r.success, r.message))
        return r

    with rig.streaming(b, period=0.01):
        for _ in range(8):
            time.sleep(0.15)
            fut = rig.srv["stop"].call_async(rig.Trigger.Request())
            time.sleep(0.02)
            r = call("arm", True)  # while the stop sequence runs
            assert rig.ros.wait_for(fut.done, 10.0)
            replies.append((0.0, time.monotonic(), "stop", fut.result().success, fut.result().message))
            if r.success:  # only possible if the stop had already finished
                assert replies[-1][1] > replies[-2][0] - 1.0
                call("arm", False)
            assert not rig.node.safety.armed
            call("arm", True)
    # after each stop answered, no block was planned on a board before the next successful arm
    stops = [t for _, t, n, _, _ in replies if n == "stop"]
    arms = sorted(t0 for t0, _, n, ok, m in replies if n == "arm" and ok and m == "armed")
    for t_stop in stops:
        nxt = next((t for t in arms if t > t_stop), math.inf)
        for pe in rig.emus.values():
            late = [t for t, _ in pe.emulator.motion_log if t_stop + 0.005 < t < nxt]
            assert not late, (t_stop, late[:3])
    refused = [m for _, _, n, ok, m in replies if n == "arm" and not ok]
    assert all("busy" in m or "not armed" in m or "refused" in m for m in refused), refused


# ----------------------------------------------------------------------------- item 5


def unsafe_pose() -> np.ndarray:
    q = mid_config()
    q[:3] = np.array([0.060, 0.015, 0.010]) - ROBOT.lengths  # l2 = 15 mm < l3,max + gap = 22.1 mm
    assert is_feasible(ROBOT, q)
    assert homing_violation(MAPPING, q, DEFAULT_CYCLES, 1.0)  # GRBL's Z-first homing breaks the order
    return q


@pytest.mark.parametrize(("declared", "expect_violation"), [("Z,XY", False), ("XYZ", True)])
def test_homing_from_an_unsafe_pose_prepositions_first(ros, tmp_path, declared, expect_violation):
    """With the firmware's real order declared the bridge pre-positions; declaring a safe order the
    firmware does not have (the control) lets the sampler see the tube order break."""
    rig = Rig(ros, tmp_path, homing_cycles=declared)
    try:
        rig.home_and_arm()
        q = unsafe_pose()
        glide(rig, q)
        n_g1 = g1_count(rig.emus["translation"])
        sampler = PhysicalSampler(rig.emus)
        r = rig.call("home", timeout=60.0)
        sampler.stop()
        assert r.success, r.message
        assert sampler.samples > 200
        assert bool(sampler.violations) is expect_violation, sampler.violations[:3]
        moved_first = g1_count(rig.emus["translation"]) > n_g1
        assert moved_first is not expect_violation
    finally:
        rig.close()


def test_homing_from_an_unknown_pose_needs_a_safe_order_or_consent(ros, tmp_path):
    rig = Rig(ros, tmp_path, allow_unverified_homing=False)
    try:
        r = rig.call("home")
        assert not r.success and "allow_unverified_homing" in r.message and "Z" in r.message
        assert not any("$H" in ln for pe in rig.emus.values() for ln in pe.emulator.lines_received)
        from rclpy.parameter import Parameter

        res = rig.node.set_parameters([Parameter("watchdog_timeout", value=0.0)])
        assert not res[0].successful  # read-only: a change that would not be applied is refused
        res = rig.node.set_parameters([Parameter("allow_unverified_homing", value=True)])
        assert res[0].successful
        rig.home_and_arm()
    finally:
        rig.close()


# ----------------------------------------------------------------------------- item 6


def test_homing_outcomes_that_differ_do_not_crash(rig):
    rig.home_and_arm()
    with rig.streaming(mid_config()):
        assert rig.ros.wait_for(lambda: rig.emus["translation"].emulator.state == "Run", 5.0)
        r = rig.call("home", timeout=60.0)  # home while moving: held, flushed, then homed
    assert r.success, r.message
    rig.emus["rotation"].close()  # unplugged
    assert rig.ros.wait_for(lambda: not rig.node.boards["rotation"].connected, 3.0)
    r = rig.call("home")
    assert not r.success and "rotation" in r.message
    rig.emus["rotation"] = make_emulator("rotation", rig.links["rotation"])
    assert rig.ros.wait_for(lambda: rig.node.boards["rotation"].connected, 5.0)
    rig.home_and_arm()  # a good one after a failed one: the node is alive and answers
    assert rig.node.safety.mode is Mode.ARMED


# ----------------------------------------------------------------------------- item 7


def test_oversized_stale_and_future_commands_are_refused(rig):
    from builtin_interfaces.msg import Time

    rig.home_and_arm()
    tr = rig.emus["translation"]
    n = g1_count(tr)
    q = mid_config()
    msg = rig.JointState()
    msg.name = ["tube1_translation"] * 50_000
    msg.position = [0.0] * 50_000
    t0 = time.monotonic()
    rig.pub.publish(msg)
    assert rig.ros.wait_for(lambda: "more than" in (rig.node.core.last_rejection or ""), 5.0)
    assert time.monotonic() - t0 < 2.0  # it used to freeze the callback for tens of seconds

    def stamp(offset: float) -> Time:
        ns = rig.node.get_clock().now().nanoseconds + int(offset * 1e9)
        return Time(sec=ns // 10**9, nanosec=ns % 10**9)

    rig.command(q, stamp=stamp(-5.0))
    assert rig.ros.wait_for(lambda: "ago" in (rig.node.core.last_rejection or ""), 3.0)
    rig.command(q, stamp=stamp(+5.0))
    assert rig.ros.wait_for(lambda: "future" in (rig.node.core.last_rejection or ""), 3.0)
    time.sleep(0.2)
    assert g1_count(tr) == n
    rig.command(q, stamp=stamp(0.0))  # fresh: accepted
    assert rig.ros.wait_for(lambda: g1_count(tr) > n, 3.0)


def test_a_bridge_that_fell_behind_acts_on_the_newest_command_not_on_a_backlog(rig):
    """Stalled for 1 s under a 100 Hz stream (a loaded machine), the bridge must not then work
    through a queue of older commands (each ageing past max_command_age while the rig waits)."""
    rig.home_and_arm()
    q0 = mid_config()
    handled = []
    command = rig.node.core.command

    def counting(*a, **k):
        handled.append(time.monotonic())
        return command(*a, **k)

    rig.node.core.command = counting
    with rig.node._lock:  # the command callback waits here, as if its CPU were taken
        for k in range(100):
            q = q0.copy()
            q[0] += 1e-5 * k
            rig.command(q)
            time.sleep(0.01)
        released = time.monotonic()
    assert rig.ros.wait_for(lambda: rig.node._last_heading is not None
                            and abs(rig.node._last_heading[0] - q[0]) < 1e-12, 2.0)
    time.sleep(0.3)
    after = [t for t in handled if t >= released]
    assert 1 <= len(after) <= 3, f"{len(after)} commands handled after the stall (a backlog)"


def test_commands_from_before_a_watchdog_hold_are_not_executed(rig):
    rig.home_and_arm()
    q = mid_config()
    rig.command(q)
    assert rig.ros.wait_for(lambda: rig.node.watchdog_trips >= 1, 3.0)
    assert rig.ros.wait_for(lambda: rig.node.safety.mode is Mode.ARMED, 5.0)
    from builtin_interfaces.msg import Time

    ns = rig.node.get_clock().now().nanoseconds - int(0.3e9)  # issued before the hold ended
    tr = rig.emus["translation"]
    n = g1_count(tr)
    rig.command(q, stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9))
    assert rig.ros.wait_for(lambda: "before the last hold" in (rig.node.core.last_rejection or ""), 3.0)
    assert g1_count(tr) == n


# ----------------------------------------------------------------------------- items 17, 18


def test_status_mask_set_on_connect_and_arming_under_slow_polling(ros, tmp_path):
    rig = Rig(ros, tmp_path, status_rate=0.5, emulator_options={"translation": {"settings": {10: 0}}})
    try:
        em = rig.emus["translation"].emulator
        assert rig.ros.wait_for(lambda: em.settings[10] == 3, 5.0)
        assert "was 0; set to 3" in (rig.node.boards["translation"].config_note or "")
        r = rig.call("home")
        assert r.success and "?" not in r.message, r.message  # q known: MPos reported
        r = rig.call("arm", True)  # reports every 2 s: arming asks for a fresh one itself
        assert r.success, r.message
    finally:
        rig.close()


# ----------------------------------------------------------------------------- parameters, logs


def run_bridge(*params: str, seconds: float = 20.0) -> subprocess.CompletedProcess:
    args = [sys.executable, "-m", "ctr_hw_bridge.bridge_node", "--ros-args"]
    for p in params:
        args += ["-p", p]
    return subprocess.run(args, capture_output=True, text=True, timeout=seconds)


@pytest.mark.parametrize("param", ["watchdog_timeout:=-1.0", "status_rate:=.inf", "robot:=nonexistent",
                                   "homing_cycles:=ZZ", "lookahead:=0.0", "baud_rate:=fast",
                                   "stream_window:=-0.1"])
def test_bad_parameters_give_one_line(ros_env, param):
    out = run_bridge(param)
    text = out.stdout + out.stderr
    assert out.returncode == 2, text
    assert "Traceback" not in text
    errors = [ln for ln in text.splitlines() if ln.startswith("error: parameter")]
    assert len(errors) == 1 and param.split(":=")[0] in errors[0], text


def test_integer_for_a_float_parameter_is_accepted(ros):
    from rclpy.parameter import Parameter

    from ctr_hw_bridge.bridge_node import BridgeNode

    node = ros.add(BridgeNode(context=ros.context, parameter_overrides=[
        Parameter("dry_run", value=True), Parameter("watchdog_timeout", value=1),
        Parameter("status_rate", value=50)]))
    assert node.watchdog_timeout == 1.0 and node.status_rate == 50.0


def test_each_board_connect_failure_is_logged(ros_env, tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "ctr_hw_bridge.bridge_node", "--ros-args",
                             "-p", f"translation_port:={tmp_path}/none_t", "-p", f"rotation_port:={tmp_path}/none_r",
                             "-p", "reconnect_period:=0.2"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, env=ros_env)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, "")), daemon=True)
    reader.start()
    end = time.monotonic() + 20.0
    while time.monotonic() < end and not (any("none_t" in ln for ln in lines) and any("none_r" in ln for ln in lines)):
        time.sleep(0.1)
    proc.terminate()
    proc.wait(10)
    text = "".join(lines)
    assert "none_t" in text and "none_r" in text, text
    assert NAMES  # the joint names the bridge drives


# ----------------------------------------------------------------------------- item 16


def test_commands_at_the_switches_keep_the_pull_off(rig):
    """The description's maximum exposed length is where the switch trips (machine 0): a command
    there is kept the pull-off (1 mm) below it instead of driving onto the switch (ALARM:1)."""
    rig.home_and_arm()
    glide(rig, mid_config())
    top = ROBOT.home_configuration.copy()  # every tube at its maximum: the switches
    assert is_feasible(ROBOT, top)
    n = rig.node.core.clamped
    expect = top - np.array([1e-3, 1e-3, 1e-3, 0.0, 0.0, 0.0])
    glide(rig, top, timeout=15.0, expect=expect)
    assert rig.node.core.clamped > n
    assert rig.node.safety.mode is Mode.ARMED, rig.node.safety.state  # no ALARM:1
    m = rig.latest(time.monotonic() - 0.1)
    assert m is not None and np.all(np.abs(m - expect) <= 2 * STEPS), (m - expect) / STEPS
    assert not any(pe.emulator.state == "Alarm" for pe in rig.emus.values())


# ----------------------------------------------------------------------------- item 15


def test_rotation_homing_succeeds_from_far_past_the_flag(ros, tmp_path):
    """From 57 deg past its home flag a stage must turn 303 deg to find it: with the factory
    $13x = 200 GRBL searched 300 deg and raised ALARM:9; the settings the bridge implies search 540."""
    settings = MAPPING.expected_settings("rotation")
    assert settings[130] * 1.5 >= 360.0 + 90.0  # every angle, with margin
    rig = Rig(ros, tmp_path, homing_timeout=60.0,
              emulator_options={"rotation": {"switch_distance": (303.0, 60.0, 30.0)}})
    try:
        t0 = time.monotonic()
        r = rig.call("home", timeout=90.0)
        assert r.success, r.message
        assert time.monotonic() - t0 < 60.0
        assert all(pe.emulator.homed for pe in rig.emus.values())
    finally:
        rig.close()
