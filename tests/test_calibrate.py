"""ctr-calibrate: still-sample pairing, parameter recovery, bad input, and a session recorded over DDS.

The DDS test records a real rosbag2 MCAP bag from a perturbed simulated plant tracked through
the Aurora emulator on a pty, real ndicapi and tracker_node, then calibrates from it.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ctr_description import constraints, load_robot
from ctr_hw_bridge.calibrate_cli import main as calibrate_main
from ctr_hw_bridge.calibration_session import calibration_poses, synthetic_session, write_bag
from ctr_sim import calibration as cal
from ctr_sim.kinematics import ConstantCurvature
from ctr_sim.plant import perturbed_robot

RIG = load_robot("rig_3tube")


def _samples(s) -> cal.Samples:
    return cal.still_samples(s.js_t, s.js_q, s.tip_t, s.tip_p, truth_t=s.truth_t, truth_p=s.truth_p)


def _plant_rms(robot, plant, n: int = 400) -> float:
    """RMS tip distance (m) between a description and the plant on fresh random poses (both CC)."""
    q = constraints.sample(RIG, n, np.random.default_rng(99))
    return cal.rms(ConstantCurvature(robot).tip_position(q) - ConstantCurvature(plant).tip_position(q))


def test_only_tips_taken_while_the_joints_were_still_are_kept_one_dwell_per_pose():
    poses = calibration_poses(RIG, 5, seed=1)
    s = synthetic_session(RIG, "constant_curvature", poses, dwell=0.5, move=0.3, noise_mm=0.0)
    got = _samples(s)
    assert got.n_dwells == 5
    for d in range(4):  # (the last pose is held to the end of the session)
        t = got.t[got.dwell == d]
        # still for 0.15 s either side: only the middle 0.2 s of each 0.5 s dwell, 8 frames at 40 Hz
        assert np.all((t >= d * 0.8 + 0.15 - 1e-9) & (t <= d * 0.8 + 0.35 + 1e-9)) and 7 <= len(t) <= 9
    for d in range(5):
        assert np.allclose(got.q[got.dwell == d], poses[d])
    assert np.allclose(got.tip, got.truth, atol=1e-5)  # noise-free: tracked = true (0.01 mm rounding)


def test_calibration_recovers_a_perturbed_plant_and_held_out_tips_reach_the_noise_floor():
    plant = perturbed_robot(RIG, 3, 0.2)
    s = synthetic_session(plant, "constant_curvature", calibration_poses(RIG, 40, seed=3), seed=3)
    r = cal.calibrate(RIG, _samples(s), model="constant_curvature", holdout=0.25)
    assert r.test.n_dwells == 10 and r.train.n_dwells == 30
    assert r.rms["test_nominal_truth"] > 3e-3  # several mm for the nominal description
    assert r.rms["test_calibrated_truth"] < 0.3e-3
    assert r.rms["test_calibrated"] - r.rms["test_tracker_vs_truth"] < 0.1e-3
    assert abs(r.rms["test_noise_floor"] - np.sqrt(3) * 0.25e-3) < 0.08e-3  # spread within dwells ~ σ√3
    # the constant-curvature model is torsionally rigid and the middle/outer curves never leave the base
    assert set(r.dropped) == {"curved_length[middle]", "curved_length[outer]", "G/E[inner]", "G/E[middle]",
                              "G/E[outer]"}
    est = {e.parameter.name: e for e in r.estimates}
    for t in plant.tubes:  # within 4 sd of the plant's precurvature
        e = est[f"precurvature[{t.name}]"]
        assert abs(e.value - t.precurvature) < 4 * e.sigma + 1e-3, (t.name, e.value, t.precurvature, e.sigma)
        assert e.sigma > 0
    assert _plant_rms(r.robot, plant) < 0.3e-3 < 3e-3 < _plant_rms(RIG, plant)


def test_reported_uncertainty_matches_the_spread_over_repeated_sessions():
    plant = perturbed_robot(RIG, 3, 0.2)
    poses = calibration_poses(RIG, 30, seed=3)
    est, sd = [], []
    for k in range(12):  # the same poses, fresh tracker noise
        s = synthetic_session(plant, "constant_curvature", poses, seed=100 + k)
        r = cal.calibrate(RIG, _samples(s), holdout=0.0)  # every group: the model can be the plant
        est.append([e.value for e in r.estimates])
        sd.append([e.sigma for e in r.estimates])
    ratio = np.std(est, axis=0, ddof=1) / np.mean(sd, axis=0)
    assert np.all((0.5 < ratio) & (ratio < 2.0)), ratio  # 12 repeats: the empirical sd is itself ±20 %


def test_home_offsets_are_recovered_and_the_calibrated_file_loads_with_its_limits_moved(tmp_path):
    shift = np.array([1.5e-3, -1.0e-3, 0.5e-3])  # true home offset - nominal
    s = synthetic_session(RIG, "constant_curvature", calibration_poses(RIG, 30, seed=4), seed=4, noise_mm=0.1)
    s.js_q[:, :3] += shift  # the bridge computed beta with the nominal offsets
    r = cal.calibrate(RIG, _samples(s), model="constant_curvature", groups=["home_offset"], holdout=0.2)
    h = np.array([e.value for e in r.estimates])
    assert np.allclose(h - np.array(RIG.calibration.home_offset), shift, atol=0.05e-3)
    path = tmp_path / "cal.yaml"
    path.write_text(cal.robot_yaml(r, source="synthetic"))
    back = load_robot(path)
    assert np.allclose(back.calibration.home_offset, h)
    moved = h - np.array(RIG.calibration.home_offset)
    for (lo0, hi0), (lo, hi), d in zip(RIG.limits.exposed_length, back.limits.exposed_length, moved, strict=True):
        assert hi == pytest.approx(hi0 - d, abs=1e-9) and lo == pytest.approx(max(0.0, lo0 - d), abs=1e-9)


def _bag(tmp_path, **kw):
    plant = perturbed_robot(RIG, 2, 0.2)
    s = synthetic_session(plant, "constant_curvature", calibration_poses(RIG, 16, seed=2), seed=2)
    return write_bag(tmp_path / "session", RIG, s, **kw)


def test_cli_bad_input_is_one_error_line_and_status_2(tmp_path, capsys):
    good = _bag(tmp_path)
    (tmp_path / "other").mkdir()
    wrong_topic = write_bag(tmp_path / "other" / "s", RIG, synthetic_session(
        RIG, "constant_curvature", calibration_poses(RIG, 4), noise_mm=0.0), tip_topic="/tracker_raw")
    cases = [
        ([str(wrong_topic)], "no topic /tip_pose in the bag"),
        ([str(good), "--fit", "precurvature,stiffnes"], "unknown --fit parameter 'stiffnes'"),
        ([str(good), "--output", str(tmp_path / "missing" / "r.yaml")], "no such directory"),
        ([str(good), "--output", str(tmp_path)], "is a directory"),
        ([str(tmp_path / "nope")], "no such file or directory"),
        ([str(good), "--holdout", "1.5"], "--holdout must be in [0, 1)"),
        ([str(good), "--robot", str(tmp_path / "none.yaml")], "--robot"),
    ]
    for argv, text in cases:
        rc = calibrate_main([*argv, "--output", str(tmp_path / "r.yaml")] if "--output" not in argv else argv)
        err = capsys.readouterr().err.strip()
        assert rc == 2 and err.startswith("error: ") and text in err and "\n" not in err, (argv, err)
    assert not (tmp_path / "r.yaml").exists()


def test_cli_writes_a_description_and_plot_from_a_bag(tmp_path, capsys):
    out = tmp_path / "calibrated.yaml"
    rc = calibrate_main([str(_bag(tmp_path)), "--output", str(out), "--truth-topic", "true_tip_pose",
                         "--fit", "precurvature,stiffness_ratio"])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "held out: tracked tips RMS" in text and "held out: true tips RMS" in text
    assert "E_ratio[middle/inner]" in text
    robot = load_robot(out)
    assert robot.name == "rig_3tube_calibrated" and robot.digest != RIG.digest
    assert out.with_suffix(".png").stat().st_size > 10_000


# --- over DDS: sim plant -> Aurora emulator (pty) -> ndicapi -> tracker_node -> record_node -> ctr-calibrate ---
FG_ROT = Rotation.from_euler("xyz", [180.0, 0.0, 30.0], degrees=True)
FG_T = np.array([0.02, -0.01, -0.15])


def test_ctr_calibrate_on_a_session_recorded_over_dds(ros, tmp_path, capsys):
    pytest.importorskip("ndicapy")
    from geometry_msgs.msg import PoseStamped
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState

    from ctr_hw_bridge import registration
    from ctr_hw_bridge.aurora_emulator import AuroraEmulator, SensorModel
    from ctr_hw_bridge.grbl_emulator import PtyEmulator
    from ctr_hw_bridge.tracker_node import TrackerNode
    from ctr_sim.sim_node import SimNode
    from ctr_teleop.bags import open_bag
    from ctr_teleop.record_node import RecordNode

    seed = 3
    plant = perturbed_robot(RIG, seed, 0.2)
    link = str(tmp_path / "aurora")
    registration.save(registration.Registration(FG_ROT.inv(), -FG_ROT.inv().apply(FG_T)), tmp_path / "reg.yaml")
    em = AuroraEmulator(SensorModel(noise_mm=0.25), base_to_tracker=(FG_ROT, FG_T), seed=5)
    pty = PtyEmulator(em, link=link)
    try:
        ros.add(SimNode(context=ros.context, cli_args=["--ros-args", "-r", "tip_pose:=true_tip_pose"],
                        parameter_overrides=[Parameter("perturb", value=0.2), Parameter("perturb_seed", value=seed),
                                             Parameter("max_translation_speed", value=[0.2]),
                                             Parameter("max_rotation_speed", value=[40.0])]))
        helper = ros.node("calibration_driver")

        def on_true(m: PoseStamped) -> None:
            p, o = m.pose.position, m.pose.orientation
            em.set_tip((p.x, p.y, p.z), (o.x, o.y, o.z, o.w))

        latest: dict[str, np.ndarray] = {}
        helper.create_subscription(PoseStamped, "true_tip_pose", on_true, 10)
        helper.create_subscription(JointState, "joint_states",
                                   lambda m: latest.__setitem__("q", np.asarray(m.position, float)), 10)
        cmd = helper.create_publisher(JointState, "joint_commands", 10)
        ros.add(TrackerNode(context=ros.context, parameter_overrides=[
            Parameter("port", value=link), Parameter("rate", value=40.0),
            Parameter("registration_file", value=str(tmp_path / "reg.yaml"))]))
        bag = tmp_path / "session"
        rec = ros.add(RecordNode(["-o", str(bag), "joint_states", "tip_pose", "true_tip_pose"], context=ros.context))
        assert ros.wait_for(lambda: all(rec._subs.get(rec.resolve_topic_name(t))
                                        for t in ("joint_states", "tip_pose", "true_tip_pose")), 15)
        poses = calibration_poses(RIG, 24, seed=seed)
        for q in poses:
            msg = JointState(name=RIG.joint_names, position=[float(v) for v in q])
            cmd.publish(msg)
            assert ros.wait_for(lambda q=q: "q" in latest and np.max(np.abs(latest["q"] - q)) < 1e-9, 5.0)
            time.sleep(0.6)  # dwell: ~24 tracked frames, the middle 0.3 s of them still for ±0.15 s
        rec.stop()
    finally:
        pty.close()
    ros.remove_all()  # the fit runs offline, as a user runs it after the session
    topics = {t.name: t.message_count for t in open_bag(bag).info.topics}
    # the tracker kept publishing through the session (its rate is not a unit-test bar: under a loaded 2-core
    # CI run it was 74 % of 40 Hz; a tracker that stalled would give a fraction of this)
    assert topics["/tip_pose"] > 24 * 0.6 * 40 * 0.5

    out = tmp_path / "rig_calibrated.yaml"
    rc = calibrate_main([str(bag), "--output", str(out), "--truth-topic", "true_tip_pose",
                         "--model", "constant_curvature"])
    text = capsys.readouterr().out
    print(text)  # the report, shown with -rP
    assert rc == 0, text
    robot = load_robot(out)
    assert _plant_rms(robot, plant) < 0.5e-3 < 3e-3 < _plant_rms(RIG, plant), text
    # the nodes take the calibrated file (robot:=PATH)
    from ctr_policy.policy_node import PolicyNode

    sim = ros.add(SimNode(context=ros.context, namespace="check", parameter_overrides=[
        Parameter("robot", value=str(out))]))
    pol = ros.add(PolicyNode(context=ros.context, namespace="check", parameter_overrides=[
        Parameter("robot", value=str(out)), Parameter("policy", value="dls")]))
    assert sim.robot.digest == robot.digest and pol.robot.digest == robot.digest
