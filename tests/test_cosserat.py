"""Torsionally compliant Cosserat-rod model: rigid limit, torsion balance, convergence, batching, planarity,
uniqueness where stable, the stability measure, and the tip Jacobian."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from synthetic import make_robot

from ctr_description import constraints as C
from ctr_description import load_robot
from ctr_sim.kinematics import MODELS, ConstantCurvature, Cosserat, make_model

RIG = load_robot("rig_3tube")
CUR = load_robot("curriculum_3tube")


def scaled_shear(robot, factor):
    """Same robot with every shear modulus times `factor` (factor -> inf: torsionally rigid).

    Built with dataclasses.replace: the loader (rightly) rejects non-physical moduli."""
    tubes = tuple(replace(t, shear_modulus=t.shear_modulus * factor) for t in robot.tubes)
    return replace(robot, tubes=tubes)


def q_for(robot, exposed, alpha):
    return np.concatenate([np.asarray(exposed) - robot.lengths, np.asarray(alpha, dtype=float)])


def test_registered_and_interface_shapes():
    assert MODELS["cosserat"] is Cosserat
    m = make_model("cosserat", CUR)
    q = C.sample(CUR, (4, 5), np.random.default_rng(0))
    pose = m.tip_pose(q)
    assert pose.position.shape == (4, 5, 3) and pose.rotation.shape == (4, 5, 3, 3)
    bb = m.backbone(q, 17)
    assert bb.shape == (4, 5, 17, 3)
    np.testing.assert_allclose(bb[..., 0, :], 0.0, atol=1e-15)
    np.testing.assert_allclose(bb[..., -1, :], pose.position, atol=1e-12)
    R = pose.rotation
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-10)
    with pytest.raises(ValueError):
        m.tip_position(np.full(6, np.nan))


@pytest.mark.parametrize("alpha", [0.0, 0.7, -2.5])
def test_single_curved_tube_is_the_analytic_arc_toward_plus_x(alpha):
    robot = make_robot(1, kappa=20.0, curved_fraction=1.0)
    ell, k = 0.1, 20.0
    tip = Cosserat(robot, steps=32).tip_position(q_for(robot, [ell], [alpha]))
    r = (1 - np.cos(k * ell)) / k  # 2 rad of arc in one segment: RK4 error ~ 3 µm at 8 steps, ~0.01 µm at 32
    np.testing.assert_allclose(tip, [np.cos(alpha) * r, np.sin(alpha) * r, np.sin(k * ell) / k], atol=5e-8)


@pytest.mark.parametrize("robot", [RIG, CUR, make_robot(3, kappa=15.0)], ids=["rig", "curriculum", "synthetic"])
def test_torsionally_rigid_limit_is_the_constant_curvature_model(robot):
    stiff = scaled_shear(robot, 1e8)
    q = C.sample(robot, 200, np.random.default_rng(1))
    cos, cc = Cosserat(stiff, steps=16), ConstantCurvature(stiff)
    sol = cos.solve(q, n_points=21)
    assert sol.converged.all()
    np.testing.assert_allclose(sol.position, cc.tip_position(q), atol=1e-6)
    np.testing.assert_allclose(sol.rotation, cc.tip_pose(q).rotation, atol=1e-5)
    np.testing.assert_allclose(sol.backbone, cc.backbone(q, 21), atol=1e-6)
    np.testing.assert_allclose(sol.stability, 1.0, atol=1e-5)
    # and the compliant robot really differs (torsion moves the tip by millimetres on the rig)
    if robot is RIG:
        d = np.linalg.norm(Cosserat(robot).tip_position(q) - cc.tip_position(q), axis=-1)
        assert np.median(d) > 1e-3


@pytest.mark.parametrize("robot", [RIG, CUR], ids=["rig", "curriculum"])
def test_torsion_balance_holds_along_the_whole_backbone(robot):
    m = Cosserat(robot)
    q = C.sample(robot, 100, np.random.default_rng(2))
    prof = m.twist_profile(q)
    kt = robot.torsional_stiffnesses
    moment = np.nansum(kt * prof["uz"], axis=-1)  # sum over the tubes present at each node
    scale = kt.max() * np.abs(robot.precurvatures).max()
    assert np.abs(moment).max() < 1e-9 * scale
    # each tube's twist vanishes at its own tip (the last node where it is present)
    uz = prof["uz"]
    for i in range(robot.n_tubes):
        present = ~np.isnan(uz[..., i])
        last = np.where(present.any(-1), present.shape[-1] - 1 - np.argmax(present[..., ::-1], axis=-1), 0)
        np.testing.assert_allclose(np.take_along_axis(uz[..., i], last[:, None], -1), 0.0, atol=1e-8)


def test_results_converge_as_the_step_shrinks():
    q = C.sample(RIG, 50, np.random.default_rng(3))
    ref_model = Cosserat(RIG, steps=64, tol=1e-12)
    ref = ref_model.solve(q, n_points=None)
    errs = []
    for steps in (2, 4, 8, 16):
        sol = Cosserat(RIG, steps=steps, tol=1e-12).solve(q, initial_guess=ref.uz0, n_points=None)
        assert sol.converged.all()
        errs.append(np.abs(sol.position - ref.position).max())
    errs = np.array(errs)
    assert np.all(errs[1:] < errs[:-1] / 8), errs  # fourth order: ~16x per halving
    assert errs[2] < 2e-5  # default (8 steps per segment): well under 0.02 mm on the rig


@pytest.mark.parametrize("robot", [RIG, CUR], ids=["rig", "curriculum"])
def test_batch_equals_loop(robot):
    q = C.sample(robot, 64, np.random.default_rng(4))  # >= the threaded-kernel threshold
    batch = Cosserat(robot).solve(q, n_points=9)
    cold = Cosserat(robot, warm_start=False)
    for i in range(len(q)):
        one = cold.solve(q[i], n_points=9)
        np.testing.assert_array_equal(one.position, batch.position[i])
        np.testing.assert_array_equal(one.uz0, batch.uz0[i])
        np.testing.assert_array_equal(one.backbone, batch.backbone[i])
        assert one.stability == batch.stability[i]
    # a warm-started loop along a smooth path lands on the same solutions as the batch
    path = C.project(robot, q[0] + np.linspace(0, 1, 40)[:, None] * np.r_[np.full(3, 2e-3), np.full(3, 0.05)])
    warm = Cosserat(robot)
    loop = np.array([warm.solve(p, n_points=None).uz0 for p in path])
    np.testing.assert_allclose(loop, Cosserat(robot).solve(path, n_points=None).uz0, atol=1e-8)


@pytest.mark.parametrize("robot", [RIG, CUR], ids=["rig", "curriculum"])
def test_planar_configurations_stay_planar(robot):
    q = C.sample(robot, 100, np.random.default_rng(5))
    q[:, robot.n_tubes:] = 0.0
    sol = Cosserat(robot).solve(q, n_points=15)
    np.testing.assert_allclose(sol.uz0, 0.0, atol=1e-12)
    np.testing.assert_allclose(sol.backbone[..., 1], 0.0, atol=1e-12)
    assert (sol.stability > 0).all()
    # alpha in {0, pi}: the planar equilibrium always exists (zero residual at zero twist)...
    rng = np.random.default_rng(6)
    q[:, robot.n_tubes:] = np.pi * rng.integers(0, 2, (100, robot.n_tubes))
    m = Cosserat(robot)
    r, _, det = m.shooting_residual(q, np.zeros(robot.n_tubes))
    np.testing.assert_allclose(r, 0.0, atol=1e-12)
    # ...and the solver returns it wherever it is stable; elsewhere it returns a stable, non-planar one
    sol = m.solve(q, n_points=15)
    assert sol.stable.all()
    planar = det > 0
    assert planar.any()
    np.testing.assert_allclose(sol.backbone[planar][..., 1], 0.0, atol=1e-12)
    if (~planar).any():
        assert np.abs(sol.backbone[~planar][..., 1]).max(-1).min() > 1e-4


def test_planar_opposed_rig_is_unstable_and_snaps_to_mirror_solutions():
    m = Cosserat(RIG)
    q = q_for(RIG, [0.09, 0.045, 0.02], [0.0, np.pi, 0.0])
    _, _, det = m.shooting_residual(q, np.zeros(3))
    assert det < 0  # the straight-through planar equilibrium is unstable on the rig
    sol = m.solve(q, n_points=None)
    assert sol.stable and abs(sol.position[1]) > 1e-3
    # its mirror image (y -> -y, twists reversed) is the other stable solution
    flip = m.solve(q, initial_guess=-sol.uz0, n_points=None)
    assert flip.stable
    np.testing.assert_allclose(flip.uz0, -sol.uz0, atol=1e-8)
    np.testing.assert_allclose(flip.position, sol.position * np.array([1.0, -1.0, 1.0]), atol=1e-9)


@pytest.mark.parametrize("robot", [CUR, make_robot(3, kappa=8.0)], ids=["curriculum", "synthetic"])
def test_different_initial_guesses_agree_where_stable(robot):
    q = C.sample(robot, 100, np.random.default_rng(7))
    m = Cosserat(robot, warm_start=False)
    base = m.solve(q, n_points=None)
    assert base.stable.all()
    rng = np.random.default_rng(8)
    for _ in range(3):
        g = base.uz0 + rng.uniform(-3, 3, base.uz0.shape)
        other = m.solve(q, initial_guess=g, n_points=None)
        assert other.stable.all()
        np.testing.assert_allclose(other.uz0, base.uz0, atol=1e-8)
        np.testing.assert_allclose(other.position, base.position, atol=1e-10)


def test_stability_measure_is_det_dalpha_dpsi_tip():
    """det(d r / d u_z(0)) equals det(d alpha / d psi(L)), checked by differencing solves in alpha."""
    q = C.sample(RIG, 6, np.random.default_rng(9))
    m = Cosserat(RIG, tol=1e-12)
    sol = m.solve(q, n_points=None)
    n, h = RIG.n_tubes, 1e-6
    for k in range(len(q)):
        D = np.empty((n, n))
        for j in range(n):
            qp, qm = q[k].copy(), q[k].copy()
            qp[n + j] += h
            qm[n + j] -= h
            tp = m.solve(qp, initial_guess=sol.uz0[k], n_points=None).psi_tip
            tm = m.solve(qm, initial_guess=sol.uz0[k], n_points=None).psi_tip
            D[:, j] = (tp - tm) / (2 * h)  # d psi_tip / d alpha on the solution set
        np.testing.assert_allclose(1.0 / np.linalg.det(D), sol.stability[k], rtol=1e-5)


@pytest.mark.parametrize("robot", [RIG, CUR], ids=["rig", "curriculum"])
def test_jacobian_matches_finite_differences_of_tip_position(robot):
    q = C.sample(robot, 5, np.random.default_rng(10))
    m = Cosserat(robot, tol=1e-12)
    J = m.jacobian(q)
    assert J.shape == (5, 3, 2 * robot.n_tubes)
    J6 = m.jacobian(q, orientation=True)
    np.testing.assert_allclose(J6[:, :3], J, atol=1e-12)
    h = 1e-5
    ref = Cosserat(robot, tol=1e-12)
    uz0 = ref.solve(q, n_points=None).uz0
    for j in range(2 * robot.n_tubes):
        dq = np.zeros(2 * robot.n_tubes)
        dq[j] = h
        fd = (ref.solve(q + dq, initial_guess=uz0, n_points=None).position
              - ref.solve(q - dq, initial_guess=uz0, n_points=None).position) / (2 * h)
        np.testing.assert_allclose(J[:, :, j], fd, atol=1e-6 + 1e-4 * np.abs(fd).max())


def test_a_model_on_one_thread_solves_a_large_batch_as_the_threaded_one_does():
    """`threads` (a background planner's copy of the model keeps to one core) changes where rows are
    solved, never what: row chunks are independent."""
    q = C.sample(RIG, 96, np.random.default_rng(4))
    threaded, single = Cosserat(RIG), Cosserat(RIG)
    single.threads = 1
    a, b = threaded.solve(q, n_points=None), single.solve(q, n_points=None)
    np.testing.assert_array_equal(a.position, b.position)
    np.testing.assert_array_equal(a.stability, b.stability)


def test_material_frame_is_the_backbone_frame_turned_by_tube_one_s_tip_angle():
    q = C.sample(RIG, 16, np.random.default_rng(11))
    sol = Cosserat(RIG).solve(q.reshape(4, 4, -1), n_points=None)
    M, R, psi = sol.material_rotation, sol.rotation, sol.psi_tip[..., 0]
    assert M.shape == (4, 4, 3, 3)
    c, s = np.cos(psi), np.sin(psi)
    rz = np.zeros((*psi.shape, 3, 3))
    rz[..., 0, 0], rz[..., 0, 1], rz[..., 1, 0], rz[..., 1, 1], rz[..., 2, 2] = c, -s, s, c, 1.0
    np.testing.assert_allclose(M, R @ rz, atol=1e-14)
    np.testing.assert_allclose(M @ np.swapaxes(M, -1, -2), np.broadcast_to(np.eye(3), M.shape), atol=1e-9)
    assert np.allclose(M[..., 2], R[..., 2]) and not np.allclose(M, R)  # the tangent is shared, the rest turns
