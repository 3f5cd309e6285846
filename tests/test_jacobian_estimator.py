"""The online Jacobian estimate: Broyden's update recovers a linear map, its safeguards hold, and DLS
on it converges to the measured tip on a plant its model gets wrong."""

from __future__ import annotations

import numpy as np

from ctr_policy import protocols
from ctr_policy.controllers import DLSController, FeedbackDLSController
from ctr_policy.jacobian_estimator import EstimatorSettings, JacobianEstimator, broyden_update
from ctr_sim.plant import PlantSpec

SCALE = np.array([1e-3] * 3 + [0.087] * 3)


def test_broyden_recovers_the_jacobian_of_a_linear_map():
    rng = np.random.default_rng(0)
    A = rng.standard_normal((4, 3, 6)) / SCALE  # four maps, O(1) per step-limit unit
    J = A + 0.5 * rng.standard_normal(A.shape) / SCALE
    for _ in range(200):
        dq = rng.standard_normal((4, 6)) * SCALE
        J, ok = broyden_update(J, dq, np.einsum("ikj,ij->ik", A, dq), SCALE, max_correction=1e9)
        assert ok.all()
    assert np.linalg.norm((J - A) * SCALE) < 1e-6 * np.linalg.norm(A * SCALE)


def test_tiny_moves_are_skipped_and_corrections_bounded():
    rng = np.random.default_rng(1)
    J = rng.standard_normal((2, 3, 6)) / SCALE
    dq = np.stack([1e-5 * SCALE, SCALE])  # row 0: a hundred-thousandth of a step
    dx = 1e3 * rng.standard_normal((2, 3))  # absurd tip moves (a glitch of the sensor)
    J2, ok = broyden_update(J, dq, dx, SCALE, min_step=1e-3, max_correction=0.5)
    assert ok.tolist() == [False, True]
    assert np.array_equal(J2[0], J[0])
    size = np.linalg.norm((J2[1] - J[1]) * SCALE)
    assert size <= 0.5 * np.linalg.norm(J[1] * SCALE) * (1 + 1e-9)


def test_estimator_learns_a_mismatched_linear_plant_and_forgets_on_a_new_target():
    rng = np.random.default_rng(2)
    A = 1e-3 * rng.standard_normal((1, 3, 6)) / SCALE  # the plant: about 1 mm per step
    B = A * (1 + 0.3 * rng.uniform(-1, 1, A.shape))  # the model, off by up to 30 %
    est = JacobianEstimator(EstimatorSettings(max_correction=1e9, max_total=1e9))
    q = np.zeros((1, 6))
    goal = np.full((1, 3), 1e-4)

    def model_jacobian(q):
        return np.repeat(B, len(q), axis=0)

    for _ in range(60):
        J = est(q, np.einsum("ikj,ij->ik", A, q), goal, model_jacobian, SCALE)
        q = q + rng.standard_normal((1, 6)) * SCALE * 1e-2
    assert np.linalg.norm((J - A) * SCALE) < 1e-3 * np.linalg.norm(A * SCALE)
    J = est(q, np.einsum("ikj,ij->ik", A, q), goal + 0.01, model_jacobian, SCALE)  # a new target 17 mm away
    assert np.array_equal(J, B)


def test_feedback_dls_converges_on_a_perturbed_plant_where_model_gauss_newton_does_not():
    plant = PlantSpec(perturb=0.2, perturb_seed=3)
    new = protocols.precision(FeedbackDLSController(), 20, seed=4, max_steps=150, plant=plant)["metrics"]
    old = protocols.precision(DLSController(inner_iterations=4), 20, seed=4, max_steps=150, plant=plant)["metrics"]
    assert new["fraction_under_stop"] >= 0.9, new
    assert new["median_error_mm"] < 0.05
    assert old["median_error_mm"] > 0.1, old  # the model's solution, not the measured tip's


def test_the_refinement_model_follows_the_branch_the_tubes_are_on():
    """The inner tube turned 0 -> 130 deg (tests/test_tip_estimator.py: there a cold solve is another
    equilibrium, 76 mm away): the feedback refinement's Jacobian is the followed branch's, not the cold
    solve's, and its step from there moves the tip on that branch towards the goal."""
    from ctr_description import load_robot
    from ctr_policy.control_state import ControlLimits, ControlState
    from ctr_sim.kinematics import Cosserat

    robot = load_robot("rig_3tube")
    model = Cosserat(robot, warm_start=False)
    limits = ControlLimits(robot, SCALE)
    ctrl = FeedbackDLSController(inner_iterations=4)
    q = np.array([[-0.2529, -0.1501, -0.0625, 0.0, 0.0, 0.0]])
    uz = None
    for a in np.radians(np.arange(0.0, 131.0, 10.0)):
        q[0, 3] = a
        ctrl.track(model, q)
        uz = model.solve(q, initial_guess=uz, n_points=None).uz0  # the chain of followed solves
    np.testing.assert_allclose(ctrl.branch.twists, uz, atol=1e-9)
    h = np.where(np.arange(6) < 3, 1e-6, 1e-5)
    probes = np.concatenate([q + np.diag(h), q - np.diag(h)])
    p = model.solve(probes, initial_guess=np.repeat(uz, 12, axis=0), n_points=None).position
    on_branch = ((p[:6] - p[6:]) / (2 * h)[:, None]).T
    np.testing.assert_allclose(ctrl.jacobian(model, limits, q, ctrl.branch.twists)[0], on_branch, rtol=1e-6,
                               atol=1e-9)
    cold = ctrl.jacobian(model, limits, q)[0]
    assert np.linalg.norm((cold - on_branch) * SCALE) > 0.3 * np.linalg.norm(on_branch * SCALE)
    tip = model.solve(q, initial_guess=uz, n_points=None).position
    goal = tip + np.array([[1e-3, -1e-3, 0.5e-3]])
    for _ in range(4):  # the plant: the model, following its branch
        q = q + ctrl.delta(ControlState(q, tip, goal), model, limits)
        sol = model.solve(q, initial_guess=uz, n_points=None)
        uz, tip = sol.uz0, sol.position
    assert np.linalg.norm(goal - tip) < 1e-5, np.linalg.norm(goal - tip)
