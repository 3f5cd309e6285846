"""The quickest goal configuration (ctr_sim.time_optimal): the bound of the targeting protocol."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ctr_description import constraints, load_robot
from ctr_sim.kinematics import make_model
from ctr_sim.time_optimal import GoalConfigurations, chebyshev_steps

LIMITS = np.r_[np.full(3, 1e-3), np.full(3, math.radians(5))]


@pytest.fixture(scope="module")
def configs():
    robot = load_robot("rig_3tube")
    return GoalConfigurations(robot, make_model("constant_curvature", robot), LIMITS, samples=200_000, seed=1)


def test_chebyshev_steps_turn_the_short_way_round():
    q0 = np.array([-0.01, -0.005, 0.0, 3.1, 0.0, 0.0])
    q = np.array([-0.02, -0.005, 0.0, -3.1, 0.0, math.radians(12)])
    d, t = chebyshev_steps(q0, q, LIMITS, 3)
    assert d[3] == pytest.approx(2 * math.pi - 6.2)  # across ±π, not 6.2 rad back
    assert t == pytest.approx(10.0)  # the 10 mm translation, not the 12° (2.4 steps) or the roll


def test_quickest_configuration_is_reached_at_full_speed_and_beats_the_drawn_one(configs):
    robot, model = configs.robot, configs.model
    rng = np.random.default_rng(5)
    q0s, qgs = constraints.sample(robot, 6, rng), constraints.sample(robot, 6, rng)
    goals = model.tip_position(qgs)
    polished = 0
    for q0, qg, goal in zip(q0s, qgs, goals, strict=True):
        q_star, t = configs.quickest(q0, goal, 1e-3, also=qg)
        sampled_t = configs.quickest(q0, goal, 1e-3, also=qg, polish=0)[1]
        assert t <= chebyshev_steps(q0, qg, LIMITS, 3)[1] + 1e-9  # never slower than the goal's own draw
        assert t <= sampled_t + 1e-9
        polished += t < sampled_t - 0.5
        # every joint at full speed towards q*: inside the constraints all the way, on the goal in ceil(t) steps
        q = q0.copy()
        for _ in range(math.ceil(t - 1e-9)):
            q = q + np.clip(q_star - q, -LIMITS, LIMITS)
            assert constraints.is_feasible(robot, q[None])[0]
        assert np.linalg.norm(model.tip_position(q[None])[0] - goal) <= 1e-3
    assert polished >= 2  # the local optimisation gains whole steps over a 200k-sample table


def test_no_candidate_within_the_tolerance_says_so(configs):
    q0 = constraints.sample(configs.robot, 1, np.random.default_rng(0))[0]
    q, t = configs.quickest(q0, np.array([1.0, 1.0, 1.0]), 1e-3)  # a metre outside the workspace
    assert q is None and t == math.inf
