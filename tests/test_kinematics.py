"""Constant-curvature and dominant-stiffness kinematics: analytic cases, symmetry, batching, continuity."""

from __future__ import annotations

import numpy as np
import pytest
from synthetic import make_robot

from ctr_description import constraints as C
from ctr_description import load_robot
from ctr_sim.kinematics import ConstantCurvature, DominantStiffness, make_model

RIG = load_robot("rig_3tube")
MODELS = [ConstantCurvature, DominantStiffness]


def q_for(robot, exposed, alpha):
    return np.concatenate([np.asarray(exposed) - robot.lengths, np.asarray(alpha, dtype=float)])


@pytest.mark.parametrize("model_cls", MODELS)
def test_straight_tubes_give_a_straight_line_of_the_right_length(model_cls):
    robot = make_robot(3, kappa=0.0)
    m = model_cls(robot)
    q = q_for(robot, [0.12, 0.07, 0.03], [0.3, -1.0, 2.0])
    np.testing.assert_allclose(m.tip_position(q), [0, 0, 0.12], atol=1e-12)
    b = m.backbone(q, 13)
    np.testing.assert_allclose(b[:, :2], 0, atol=1e-12)
    np.testing.assert_allclose(b[:, 2], np.linspace(0, 0.12, 13), atol=1e-12)


@pytest.mark.parametrize("model_cls", MODELS)
@pytest.mark.parametrize("alpha", [0.0, 0.7, -2.5])
def test_single_curved_tube_is_the_analytic_arc(model_cls, alpha):
    robot = make_robot(1, kappa=20.0, curved_fraction=1.0)
    m = model_cls(robot)
    ell, k = 0.1, 20.0
    tip = m.tip_position(q_for(robot, [ell], [alpha]))
    planar = np.array([(1 - np.cos(k * ell)) / k, 0.0, np.sin(k * ell) / k])  # toward +x at alpha = 0
    c, s = np.cos(alpha), np.sin(alpha)
    np.testing.assert_allclose(tip, [c * planar[0], s * planar[0], planar[2]], atol=1e-12)
    R = m.tip_pose(q_for(robot, [ell], [alpha])).rotation
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(R[:, 2], [c * np.sin(k * ell), s * np.sin(k * ell), np.cos(k * ell)], atol=1e-12)


def test_straight_then_curved_section():
    robot = make_robot(1, kappa=10.0, curved_fraction=0.5)  # L = 0.3, curved last 0.15
    m = ConstantCurvature(robot)
    ell, k = 0.2, 10.0  # 0.05 straight exposed, then 0.15 curved
    tip = m.tip_position(q_for(robot, [ell], [0.0]))
    np.testing.assert_allclose(tip, [(1 - np.cos(k * 0.15)) / k, 0, 0.05 + np.sin(k * 0.15) / k], atol=1e-12)


@pytest.mark.parametrize("model_cls", MODELS)
def test_rotating_all_tubes_rotates_the_backbone_about_z(model_cls):
    m = model_cls(RIG)
    q = C.sample(RIG, 50, np.random.default_rng(0))
    g = 0.9
    q2 = q.copy()
    q2[:, 3:] += g
    Rz = np.array([[np.cos(g), -np.sin(g), 0], [np.sin(g), np.cos(g), 0], [0, 0, 1]])
    np.testing.assert_allclose(m.backbone(q2, 30), m.backbone(q, 30) @ Rz.T, atol=1e-12)


@pytest.mark.parametrize("model_cls", MODELS)
@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 6])
def test_batch_equals_loop_for_any_number_of_tubes(model_cls, n):
    robot = make_robot(n, kappa=[12.0 + 3 * i for i in range(n)])
    m = model_cls(robot)
    q = C.sample(robot, 1500, np.random.default_rng(n))  # above the threaded-kernel threshold
    batch = m.tip_pose(q)
    for k in range(0, 1500, 97):
        single = m.tip_pose(q[k])
        np.testing.assert_array_equal(batch.position[k], single.position)
        np.testing.assert_array_equal(batch.rotation[k], single.rotation)
    np.testing.assert_allclose(m.backbone(q[:20], 25)[:, -1], batch.position[:20], atol=1e-14)


def test_tip_tangent_matches_backbone_direction_and_quaternion():
    m = ConstantCurvature(RIG)
    q = C.sample(RIG, 20, np.random.default_rng(3))
    b = m.backbone(q, 2001)
    pose = m.tip_pose(q)
    d = b[:, -1] - b[:, -2]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    assert np.all(np.einsum("ij,ij->i", d, pose.rotation[:, :, 2]) > 1 - 1e-6)
    quat = pose.quaternion
    np.testing.assert_allclose(np.linalg.norm(quat, axis=1), 1.0, atol=1e-12)
    assert (quat[:, 3] >= 0).all()


@pytest.mark.parametrize("model_cls", MODELS)
def test_tip_is_continuous_as_beta_crosses_a_transition_point(model_cls):
    m = model_cls(RIG)
    base = q_for(RIG, [0.08, 0.04, 0.015], [0.4, 1.9, -0.8])
    # middle tube's curved section starts at its tip - 87.5 mm; outer tip at 15 mm: sweep the inner
    # tube's curved-section start (tip - 90 mm) across the outer tip and the middle tip
    for crossing in (0.015 + 0.090, 0.040 + 0.0):
        for eps in (1e-6, 1e-8):
            lo, hi = base.copy(), base.copy()
            lo[0] = crossing - eps - RIG.lengths[0]
            hi[0] = crossing + eps - RIG.lengths[0]
            if crossing < 0.05:  # middle crossing: sweep the middle tube instead
                lo, hi = base.copy(), base.copy()
                lo[1] = 0.02 - eps - RIG.lengths[1]
                hi[1] = 0.02 + eps - RIG.lengths[1]
            jump = np.linalg.norm(m.tip_position(hi) - m.tip_position(lo))
            assert jump < 10 * eps


def test_models_agree_where_their_assumptions_coincide():
    # equal precurvature, fully curved, equal rotations: every tube present has the same u*
    robot = make_robot(3, kappa=12.0, curved_fraction=1.0)
    q = C.sample(robot, 200, np.random.default_rng(4))
    q[:, 4] = q[:, 3]
    q[:, 5] = q[:, 3]
    np.testing.assert_allclose(ConstantCurvature(robot).tip_position(q),
                               DominantStiffness(robot).tip_position(q), atol=1e-12)
    # one tube vastly stiffer than the next: the weighted mean tends to the dominant tube's curvature
    errs = []
    for ratio in (3.0, 10.0, 100.0):
        stiff = make_robot(3, kappa=[20.0, 15.0, 10.0], curved_fraction=0.6, E=[1e8, 1e8 * ratio, 1e8 * ratio**2])
        qs = C.sample(stiff, 200, np.random.default_rng(5))
        errs.append(np.abs(ConstantCurvature(stiff).tip_position(qs) - DominantStiffness(stiff).tip_position(qs)).max())
    assert errs[2] < errs[1] < errs[0] and errs[2] < 0.05 * errs[0], errs


def test_rig_workspace_extent_matches_the_reference():
    q = C.sample(RIG, 100_000, np.random.default_rng(6))
    p = ConstantCurvature(RIG).tip_position(q)
    assert 0.065 < np.abs(p[:, :2]).max() < 0.08  # about +-70 mm laterally
    assert 0.0075 < p[:, 2].min() < 0.010 and 0.090 < p[:, 2].max() < 0.100  # z about 8-94 mm


def test_bad_shapes_and_unknown_model():
    m = ConstantCurvature(RIG)
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 6\)"):
        m.tip_position(np.zeros(5))
    with pytest.raises(ValueError, match="unknown kinematic model"):
        make_model("magic", RIG)
    with pytest.raises(ValueError, match="n_points"):
        m.backbone(np.zeros(6), 1)
