"""The shipped PPO policy loads and stays within the first bar on a 50-target targeting run."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ctr_policy.controllers import SHIPPED_POLICY, HybridController, PolicyController
from ctr_policy.protocols import precision, targeting

pytestmark = pytest.mark.skipif(not (SHIPPED_POLICY / "model.zip").exists(), reason="no shipped policy")


@pytest.fixture(scope="module")
def policy() -> PolicyController:
    import torch

    torch.set_num_threads(1)
    return PolicyController.from_dir()


def test_shipped_policy_files_are_complete():
    for f in ("model.zip", "normalization.json", "config.yaml", "robot.yaml", "metrics.json"):
        assert (SHIPPED_POLICY / f).exists(), f
    norm = json.loads((SHIPPED_POLICY / "normalization.json").read_text())
    assert len(norm["mean"]) == len(norm["var"])


# The 50-step bar, restated (issue 12, item 6): "99 % in 50 steps" contradicted its own protocol.
# Restated: >= 98.5 % of the optimum's share, with mean steps within 10 % of the optimum's. The
# optimum on this very sample (`bench/targeting_bound.py --protocol-seed 0`: the quickest goal
# configuration within 1 mm of each goal, polished) reaches 88.4 % of the 500 targets within 50 steps,
# 26.8 steps mean as ctr-eval counts (a miss counts 50): so >= 87.1 % and <= 29.5 steps. The issue's
# 88 % came from the first estimate of the optimum, 89.2 % on random start/goal pairs.
OPTIMUM_SHARE_50, OPTIMUM_MEAN_STEPS = 0.884, 26.8


@pytest.mark.xfail(strict=True, raises=AssertionError,
                   reason="the shipped constant-curvature policy reaches 85.0 % of the bar's 500 targets in 50 "
                   "steps (30.2 steps mean), under 98.5 % of the optimum's 88.4 % (87.1 %); strict: remove once "
                   "a policy that does is shipped")
def test_shipped_policy_targeting_50_meets_the_restated_bar(policy):
    # the bar's own sample (500 targets, seed 0; 3 s here): 100 targets are too few, seed 2024's gave 89 %
    m = targeting(policy, n_targets=500, seed=0)["metrics"]
    assert m["success_rate"] >= 0.985 * OPTIMUM_SHARE_50
    assert m["mean_episode_length"] <= 1.1 * OPTIMUM_MEAN_STEPS


def test_shipped_policy_regression_floor(policy):
    """Guards the level the shipped checkpoint measured on 500 targets in 100 steps: 100 % < 1 mm,
    0.72 mm stopped on crossing 1 mm; 100 %, 0.37 mm stopped under its own 0.5 mm tolerance."""
    assert SHIPPED_POLICY.name == "rig_3tube_ppo_precise"
    crossing = targeting(policy, n_targets=50, seed=2024, max_steps=100)["metrics"]
    assert crossing["success_rate"] >= 0.98  # measured 1.0 on this sample
    assert crossing["mean_error_mm"] <= 0.85  # measured 0.71: lands well inside 1 mm, not just under it
    own = targeting(policy, n_targets=50, seed=2024, max_steps=100, stop=5e-4)["metrics"]
    assert own["success_rate"] >= 0.98 and own["mean_error_mm"] <= 0.45  # measured 1.0, 0.36 mm


def test_precise_policy_stays_on_the_goal_it_reached():
    """Run on for all 100 steps, the shipped policy holds the goal (measured 100 % < 1 mm, 0.07 mm on
    500 targets; 0.05 mm on these 60), where the policy it was continued from drifts off some (97.6 %,
    0.23 mm; 96.7 %, 0.22 mm on these)."""
    import torch

    torch.set_num_threads(1)
    held = targeting(PolicyController.from_dir(), n_targets=60, seed=2026, max_steps=100, stop=0.0)["metrics"]
    assert held["success_rate"] >= 0.98 and held["mean_error_mm"] <= 0.2
    base = targeting(PolicyController.from_dir(SHIPPED_POLICY.parent / "rig_3tube_ppo"), n_targets=60, seed=2026,
                     max_steps=100, stop=0.0)["metrics"]
    assert held["mean_error_mm"] < base["mean_error_mm"]


def test_base_policy_regression_floor():
    """rig_3tube_ppo (`make train`'s first stage, every rig policy's start) keeps its level: 500 targets,
    83.8 % < 1 mm in 50 steps, 99.2 % and 0.77 mm in 100."""
    import torch

    torch.set_num_threads(1)
    base = PolicyController.from_dir(SHIPPED_POLICY.parent / "rig_3tube_ppo")
    m = targeting(base, n_targets=50, seed=2024, max_steps=100)["metrics"]
    assert m["success_rate"] >= 0.96  # measured 1.0 on this sample
    assert m["mean_error_mm"] <= 0.85  # measured 0.78


def test_hybrid_precision_sample(policy):
    m = precision(HybridController(policy), n_targets=50, seed=77)["metrics"]
    assert m["success_rate"] >= 0.98
    assert m["max_error_mm"] < 1.0


def test_policy_is_deterministic_and_respects_step_limits(policy):
    from ctr_policy.control_state import ControlLimits
    from ctr_policy.protocols import control_state, make_core

    core = make_core(policy, 16, 5)
    core.reset_envs(np.arange(16))
    state, limits = control_state(core), ControlLimits(core.robot, core.step_limits)
    d1, d2 = policy.delta(state, core.model, limits), policy.delta(state, core.model, limits)
    np.testing.assert_array_equal(d1, d2)
    assert np.all(np.abs(d1) <= core.step_limits[None] + 1e-12)


def test_numpy_actor_matches_the_torch_policy():
    """The fast numpy forward pass used in the control loop gives the SB3 policy's deterministic action."""
    import numpy as np

    from ctr_policy.controllers import NumpyActor, PolicyController
    from ctr_policy.protocols import make_core

    ctrl = PolicyController.from_dir(None)
    assert isinstance(ctrl.actor, NumpyActor)
    core = make_core(ctrl, 300, seed=3)
    core.reset_envs(np.arange(300))
    obs = ctrl.normalise(core.observation())
    expected, _ = ctrl.model.predict(obs, deterministic=True)
    np.testing.assert_allclose(ctrl.actor(obs), expected, atol=1e-5)
    assert np.abs(expected).max() <= 1.0


def test_compiled_single_state_policy_equals_the_batched_path():
    """The control loop's compiled observation + network + scaling gives the general path's increments."""
    import numpy as np

    from ctr_description import constraints as C
    from ctr_policy.closed_loop import Tracker
    from ctr_policy.controllers import PolicyController

    ctrl = PolicyController.from_dir(None)
    tr = Tracker(ctrl)
    assert tr.fast is not None
    rng = np.random.default_rng(4)
    qs = C.sample(tr.robot, 200, rng)
    tips = tr.model.tip_position(qs)
    goals = tips + rng.normal(0, 0.01, tips.shape) * rng.choice([0.01, 0.3, 1.0, 3.0], (200, 1))
    for q, tip, goal in zip(qs, tips, goals, strict=True):
        np.testing.assert_allclose(tr.fast.delta(q, tip, goal), tr.controller_delta(q, tip, goal), rtol=1e-5, atol=1e-9)


def test_fast_path_is_keyed_by_the_observation_spec():
    """Every flat observation spec gets the compiled path, equal to the general one; a Dict (HER) spec does not."""
    import dataclasses

    import numpy as np

    from ctr_description import constraints as C
    from ctr_policy.closed_loop import Tracker
    from ctr_policy.controllers import PolicyController
    from ctr_policy.fast_inference import FastPolicy
    from ctr_sim.envs.observation import ObservationSpec

    base = PolicyController.from_dir(None)
    for jr, gf in (("egocentric", "vector"), ("egocentric", "norm"), ("proprioceptive", "norm")):
        ctrl = PolicyController(base.model, {**base.env_config, "joint_representation": jr, "goal_features": gf},
                                base.norm, base.obs_tolerance)
        if gf == "norm":  # a 10-feature observation: statistics of that size (values only need to be positive)
            ctrl.norm = dataclasses.replace(base.norm, stats={"mean": np.zeros(10), "var": np.ones(10)})
            ctrl.actor = None
        tr = Tracker(ctrl)
        assert ctrl.spec == ObservationSpec(jr, gf, 0.05)
        if ctrl.actor is None:
            assert tr.fast is None
            continue
        rng = np.random.default_rng(1)
        qs = C.sample(tr.robot, 20, rng)
        tips = tr.model.tip_position(qs)
        for q, tip in zip(qs, tips, strict=True):
            goal = tip + rng.normal(0, 0.005, 3)
            np.testing.assert_allclose(tr.fast.delta(q, tip, goal), tr.controller_delta(q, tip, goal),
                                       rtol=1e-5, atol=1e-9)
    her = dataclasses.replace(base.spec, goal_conditioned=True)
    ctrl = PolicyController(base.model, base.env_config, base.norm, base.obs_tolerance)
    object.__setattr__(ctrl, "spec", her)
    assert FastPolicy.build(ctrl, Tracker(base).limits) is None


def test_shipped_cosserat_policy_regression_floor():
    """Guards the Cosserat policy (ppo_cosserat, 4M steps): 83 % < 1 mm on 200 nominal targets in 100 steps
    (72.5 % on this sample of 40), with snaps (docs/plant_and_model.md)."""
    from ctr_policy.train import POLICY_DIR

    pol = PolicyController.from_dir(POLICY_DIR / "rig_3tube_ppo_cosserat")
    assert pol.env_config["model"] == "cosserat"
    m = targeting(pol, n_targets=40, seed=2025, max_steps=100)["metrics"]
    assert m["success_rate"] >= 0.6
    assert m["median_error_mm"] <= 1.0


def test_shipped_branch_policy_snaps_far_less_than_the_first_cosserat_policy():
    """Guards rig_3tube_ppo_cosserat_branch (ppo_cosserat_branch: observes its equilibrium, snap penalty 500):
    on 200 nominal targets it reaches 85.5 % < 1 mm with 30 snaps against the first policy's 83.0 % with
    1,361; on this sample of 40, 80 % with 3 snaps against 72.5 % with 270 (docs/plant_and_model.md)."""
    from ctr_policy.closed_loop import Tracker
    from ctr_policy.fast_inference import FastPolicy
    from ctr_policy.train import POLICY_DIR

    branch = PolicyController.from_dir(POLICY_DIR / "rig_3tube_ppo_cosserat_branch")
    assert branch.spec.branch_features and branch.env_config["model"] == "cosserat"
    first = PolicyController.from_dir(POLICY_DIR / "rig_3tube_ppo_cosserat")
    m = targeting(branch, n_targets=40, seed=2025, max_steps=100)["metrics"]
    m0 = targeting(first, n_targets=40, seed=2025, max_steps=100)["metrics"]
    assert m["success_rate"] >= max(0.7, m0["success_rate"]) and m["median_error_mm"] <= 1.0
    assert 10 * m["snaps"] <= m0["snaps"]
    assert FastPolicy.build(branch, Tracker(branch).limits) is None  # its features need the model: general path
