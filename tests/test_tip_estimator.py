"""The tip the controller acts on (ctr_policy.tip_estimator): joints looked up by stamp, the offset's low-pass, the
three tip inputs, and (no ROS, a 1 ms replica of the tracked loop) a 40 Hz noisy tracked tip that the newest-sample
input turns into a limit cycle while model_offset converges on the true tip."""

from __future__ import annotations

import numpy as np
import pytest

from ctr_description import constraints, load_robot
from ctr_policy.control_state import ControlLimits, ControlState
from ctr_policy.controllers import Controller, ModelOffsetController
from ctr_policy.tip_estimator import TIP_INPUTS, JointHistory, OffsetFilter, TipInput
from ctr_sim.joint_motion import step_toward
from ctr_sim.kinematics import ConstantCurvature
from ctr_sim.plant import perturbed_robot

RIG = load_robot("rig_3tube")


def test_joint_history_interpolates_by_stamp_and_forgets_the_old():
    h = JointHistory(horizon=0.5)
    assert h.at(1.0) is None
    for t in (0.0, 0.1, 0.2, 0.3):
        h.add(t, np.full(6, t))
    h.add(0.05, np.full(6, 0.05))  # out of order
    assert np.allclose(h.at(0.15), 0.15) and np.allclose(h.at(0.075), 0.075)
    assert np.allclose(h.at(-1.0), 0.0) and np.allclose(h.at(9.0), 0.3)  # clamped outside
    h.add(0.7, np.full(6, 0.7))
    assert len(h) == 3 and np.allclose(h.at(0.0), 0.2)  # 0.0, 0.05, 0.1 are older than 0.7 - 0.5
    with pytest.raises(ValueError):
        JointHistory(0.0)


def test_offset_filter_first_sample_time_constant_noise_and_jumps():
    f = OffsetFilter(time_constant=0.2, reset_distance=0.01)
    assert np.allclose(f.update(0.0, [1e-3, 0, 0]), [1e-3, 0, 0])  # the first sample sets it
    t, o = 0.0, None
    while t < 0.2 - 1e-9:  # a 2 mm step, sampled at 40 Hz for one time constant
        t += 0.025
        o = f.update(t, [3e-3, 0, 0])
    assert o[0] == pytest.approx(1e-3 + 2e-3 * (1 - np.exp(-1.0)), rel=1e-9)
    assert np.allclose(f.update(t + 0.025, [0.05, 0, 0]), [0.05, 0, 0])  # a 47 mm jump (a snap) resets
    # σ per axis averages down to σ·sqrt(a / (2 - a)), a = 1 - exp(-dt/τ), about the true offset
    rng = np.random.default_rng(0)
    f, sigma, true = OffsetFilter(0.2), 0.25e-3, np.array([2e-3, -1e-3, 4e-3])
    out = np.array([f.update(0.025 * k, true + sigma * rng.standard_normal(3)) for k in range(8000)])[200:]
    a = 1 - np.exp(-0.025 / 0.2)
    assert np.allclose(out.mean(axis=0), true, atol=2e-5)
    assert np.std(out, axis=0) == pytest.approx(np.full(3, sigma * np.sqrt(a / (2 - a))), rel=0.15)
    assert np.allclose(OffsetFilter(0.0).update(1.0, [1, 2, 3]), [1, 2, 3])
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError):
            OffsetFilter(bad)


def test_tip_inputs_pair_gate_and_predict():
    def predict(q):
        return np.array([q[0], 2 * q[1], 0.0])

    with pytest.raises(ValueError):
        TipInput("fused", predict)
    with pytest.raises(ValueError):
        TipInput("measured", predict, tip_delay=-0.1)
    made = {mode: TipInput(mode, predict, time_constant=0.0, tip_delay=0.01) for mode in TIP_INPUTS}
    for inp in made.values():
        assert inp.control_input() is None  # nothing yet
        for k in range(11):  # joints at 100 Hz: q[0] = q[1] = t
            inp.joints(0.01 * k, np.array([0.01 * k, 0.01 * k, 0, 0, 0, 0]))
        inp.measure(0.06, np.array([0.5, 0.5, 0.5]))  # taken at 0.05 (tip_delay)
    latest, measured, model = (made[m].control_input() for m in ("latest", "measured", "model_offset"))
    assert np.allclose(latest.q[:2], 0.1) and np.allclose(latest.tip, 0.5)
    assert np.allclose(measured.q[:2], 0.05) and np.allclose(measured.tip, 0.5) and measured.fresh
    assert not made["measured"].control_input().fresh  # each sample once
    # model_offset: the model at the newest joints plus (measured - model at the sample's joints)
    assert np.allclose(model.q[:2], 0.1)
    assert np.allclose(model.tip, predict(model.q) + np.array([0.5, 0.5, 0.5]) - predict(measured.q))
    assert made["model_offset"].diagnostics()["tip_offset_mm"] > 0 and made["latest"].diagnostics() == {}


def tracked_loop(tip_input: str, noise: float = 0.25e-3, seconds: float = 4.0, targets: int = 3,
                 seed: int = 0) -> np.ndarray:
    """True-tip errors (m) over each target's last 0.5 s: a ±20 % CC plant at 100 Hz, Aurora-like frames at 40 Hz
    polled at 40 Hz (each up to a frame old, stamped at the poll, 2 ms transport), DLS at 100 Hz on TipInput."""
    from ctr_policy.closed_loop import Tracker, make_tracker_controller

    plant = ConstantCurvature(perturbed_robot(RIG, 1, 0.2))
    tracker = Tracker(make_tracker_controller("dls", "closed_loop"), robot="rig_3tube")
    inp = TipInput(tip_input, tracker.model.tip_position, time_constant=0.2)
    rng = np.random.default_rng(seed)
    q = constraints.project(RIG, RIG.home_configuration)
    cmd = q.copy()
    start = q.copy()
    goals = plant.tip_position(constraints.project(
        RIG, start + rng.uniform(-1, 1, (targets, 6)) * [0.01, 0.005, 0.003, 0.5, 0.5, 0.5]))
    frames = [(0, plant.tip_position(q))]  # true tip after each plant tick (ms, tip)
    inbox: list[tuple[int, str, int, np.ndarray]] = []  # (delivery ms, kind, stamp ms, value)
    ms, next_poll, last_frame, out = 0, 3.0, -1, []
    for goal in goals:
        errs = []
        for _ in range(int(seconds * 1000)):
            ms += 1
            if ms % 10 == 0:  # the plant
                q, _ = step_toward(q, cmd, RIG.velocity_limits, 0.01)
                frames.append((ms, plant.tip_position(q)))
                del frames[:-20]
                inbox.append((ms + 1, "q", ms, q.copy()))
                errs.append(np.linalg.norm(frames[-1][1] - goal))
            if ms >= next_poll:  # the tracker: the newest 40 Hz frame, published if new
                next_poll += 25.3
                frame = ms // 25
                if frame != last_frame:
                    last_frame = frame
                    tip = [p for t, p in frames if t <= frame * 25][-1]
                    inbox.append((ms + 2, "tip", ms, tip + noise * rng.standard_normal(3)))
            for m in [m for m in inbox if m[0] <= ms]:
                inbox.remove(m)
                (inp.joints if m[1] == "q" else inp.measure)(m[2] / 1000, m[3])
            if ms % 10 == 5 and (ci := inp.control_input()) is not None and ci.fresh:  # the policy
                cmd = tracker.step(ci.q, ci.tip, goal).command
        out.append(np.mean(errs[-50:]))
    return np.array(out)


def test_a_slow_noisy_tracked_tip_converges_with_model_offset_and_limit_cycles_with_the_newest_sample():
    latest_exact = tracked_loop("latest", noise=0.0)
    latest = tracked_loop("latest")
    measured_exact = tracked_loop("measured", noise=0.0)
    offset = tracked_loop("model_offset")
    # acting every tick on a 40 Hz tip with the newest joints overshoots, even without noise
    assert latest_exact.max() > 1e-3 and latest.max() > 1e-3, (latest_exact, latest)
    # each sample once, with the joints of its time: converges exactly without noise ...
    assert measured_exact.max() < 0.05e-3, measured_exact
    # ... and the filtered offset averages the σ = 0.25 mm noise out instead of chasing it
    assert offset.max() < 0.25e-3, offset


def test_model_offset_reset_takes_the_newest_sample():
    inp = TipInput("model_offset", lambda q: np.zeros(3), time_constant=1.0)
    inp.joints(0.0, np.zeros(6))
    inp.measure(0.0, np.array([1e-3, 0.0, 0.0]))
    inp.measure(0.025, np.array([2e-3, 0.0, 0.0]))  # filtered: a small part of the change
    assert inp.control_input().tip[0] < 1.1e-3
    inp.reset()
    assert np.allclose(inp.control_input().tip, [2e-3, 0.0, 0.0])


def test_offset_filter_keeps_one_offset_per_row_of_a_batch_and_resets_a_jumping_row_alone():
    f = OffsetFilter(time_constant=0.1)
    rng = np.random.default_rng(5)
    true = np.array([[1e-3, 0.0, 0.0], [0.0, -2e-3, 0.0]])
    for k in range(200):
        off = f.update(0.01 * k, true + rng.normal(0.0, 2.5e-4, true.shape))
    assert off.shape == (2, 3) and np.max(np.abs(off - true)) < 1.2e-4  # noise averaged per row
    jumped = true.copy()
    jumped[1] += [0.03, 0.0, 0.0]  # a snap on row 1
    off = f.update(2.01, jumped)
    np.testing.assert_allclose(off[1], jumped[1])
    assert np.linalg.norm(off[0] - true[0]) < 2e-4  # row 0 keeps its filtered offset


def test_model_offset_controller_hands_its_inner_controller_the_model_tip_plus_the_filtered_offset():
    class Recorder(Controller):
        def delta(self, state, model, limits):
            self.seen = state.tip.copy()
            return np.zeros_like(state.q)

    model = ConstantCurvature(RIG)
    rng = np.random.default_rng(9)
    q = constraints.sample(RIG, 3, rng)
    offset = np.array([5e-4, -3e-4, 2e-4])
    inner = Recorder()
    ctrl = ModelOffsetController(inner, time_constant=0.2)
    limits = ControlLimits(RIG, np.r_[np.full(3, 1e-3), np.full(3, np.radians(5.0))])
    true = model.tip_position(q) + offset
    for _ in range(300):
        ctrl.delta(ControlState(q, true + rng.normal(0.0, 2.5e-4, (3, 3)), true), model, limits)
    raw = np.abs(rng.normal(0.0, 2.5e-4, 20000)).mean()
    assert np.abs(inner.seen - true).mean() < 0.3 * raw  # the tracker's noise, averaged away
    ctrl.reset()
    tip = true + 1e-4
    ctrl.delta(ControlState(q, tip, true), model, limits)
    np.testing.assert_allclose(inner.seen, tip)  # after a reset the first sample sets the offset


def test_branch_tip_follows_the_wound_branch_a_cold_solve_leaves():
    """The inner tube turned 0 -> 130 deg in 10 deg steps: there a cold solve finds another
    equilibrium, 76 mm from the tubes' (followed) one; BranchTip keeps to the followed one."""
    from ctr_policy.tip_estimator import BranchTip
    from ctr_sim.kinematics import Cosserat

    model = Cosserat(RIG, warm_start=False)
    q0 = np.array([[-0.2529, -0.1501, -0.0625, 0.0, 0.0, 0.0], [-0.20, -0.12, -0.05, 0.3, -0.2, 0.1]])
    branch = BranchTip()
    uz0 = None
    for a in np.radians(np.arange(0.0, 131.0, 10.0)):
        q = q0.copy()
        q[0, 3] = a
        tip = branch(model, q)
        ref = model.solve(q, initial_guess=uz0, n_points=None)  # the chain of followed solves
        uz0 = ref.uz0
        np.testing.assert_allclose(tip, ref.position, atol=1e-9)
    cold = model.tip_position(q)
    assert np.linalg.norm(cold[0] - tip[0]) > 5e-3  # the test's path does leave a cold solve's branch
    np.testing.assert_allclose(cold[1], tip[1], atol=1e-9)  # the row that did not move
    branch.reset()
    np.testing.assert_allclose(branch(model, q), cold, atol=1e-9)  # after reset(): cold again
    far = q.copy()
    far[0, 3] += 0.5  # a jump beyond `radius`: that row alone is solved cold
    np.testing.assert_allclose(branch(model, far)[0], model.tip_position(far[:1])[0], atol=1e-9)
    cc = ConstantCurvature(RIG)
    np.testing.assert_allclose(branch(cc, q), cc.tip_position(q))  # no equilibria to follow
    with pytest.raises(ValueError, match="radius"):
        BranchTip(radius=0.0)
