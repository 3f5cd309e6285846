"""The reach environment, reward, exploration noise, training and evaluation on an RCM base ([DDPG-IK]).

Seed 000's configurations (README "Sources", key [DDPG-IK]): distal (the tubes' β, α act), proximal
(the base's ψ, φ, θ, r act, the tubes held) and full (both); reward eq. 6; linearly decaying
Gaussian exploration eq. 7. Everything here is small: the training smoke runs a few hundred steps.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from ctr_description import load_robot
from ctr_sim.envs.core import ReachConfig, ReachCore
from ctr_sim.envs.observation import N_BASE_FEATURES
from ctr_sim.envs.rewards import normalised
from ctr_sim.kinematics import make_model

TILT = math.radians(1.0)


@pytest.mark.parametrize(("robot", "active", "n_act"), [
    ("rcm_1tube", "all", 6), ("rcm_1tube", "base", 4), ("rcm_1tube", "tubes", 2), ("rcm_3tube", "all", 10),
    ("rig_3tube", "all", 6), ("rig_3tube", "tubes", 6)])
def test_action_and_observation_shapes(robot: str, active: str, n_act: int) -> None:
    """Actions cover the active joints only; observations carry 5 base features before the tubes' 3n."""
    from ctr_sim.envs.vec import CtrReachVecEnv

    env = CtrReachVecEnv(3, seed=0, robot=robot, active_joints=active, goal_features="vector")
    r = env.core.robot
    assert env.action_space.shape == (n_act,)
    obs = env.reset()
    assert obs.shape == (3, (N_BASE_FEATURES if r.has_base else 0) + 3 * r.n_tubes + 8)
    _, _, _, infos = env.step(np.zeros((3, n_act)))
    assert infos[0]["delta_q"].shape == (r.n_joints,)


def test_base_step_limits_and_errors() -> None:
    """Base limits come first (tilt, tilt, roll, insertion); no base: the 2n limits of before."""
    cfg = ReachConfig()
    np.testing.assert_allclose(cfg.step_limits(1, 4), [TILT, TILT, math.radians(5.0), 1e-3, 1e-3, math.radians(5.0)])
    np.testing.assert_allclose(cfg.step_limits(3), [1e-3] * 3 + [math.radians(5.0)] * 3)
    with pytest.raises(ValueError, match="needs a robot with an rcm base"):
        ReachCore(1, robot="rig_3tube", active_joints="base")
    with pytest.raises(ValueError, match="active_joints"):
        ReachCore(1, robot="rcm_1tube", active_joints="distal")


@pytest.mark.parametrize(("active", "moves", "holds"), [("base", slice(0, 4), slice(4, 6)),
                                                        ("tubes", slice(4, 6), slice(0, 4))])
def test_held_joints_stay_at_home(active: str, moves: slice, holds: slice) -> None:
    """Proximal holds the tube at home, distal-on-base holds the base; goals are tips of such poses."""
    core = ReachCore(4, robot="rcm_1tube", active_joints=active, seed=3, reset_mode="resample")
    core.reset_envs(np.arange(4))
    q0 = core.q.copy()
    np.testing.assert_array_equal(core.q[:, holds], np.broadcast_to(core.held[holds], core.q[:, holds].shape))
    rng = np.random.default_rng(0)
    for _ in range(10):
        core.step(rng.uniform(-1, 1, (4, core.action_size)))
    np.testing.assert_array_equal(core.q[:, holds], q0[:, holds])
    assert np.all(np.abs(core.q[:, moves] - q0[:, moves]).max(axis=0) > 0)
    goal_q = core._sample(np.random.default_rng(1))
    np.testing.assert_array_equal(goal_q[0, holds], core.held[holds])


def test_base_observation_features() -> None:
    """ψ, φ, r map their limits onto ±1; the roll is (cos θ, sin θ)."""
    core = ReachCore(1, robot="rcm_1tube", seed=0)
    lo = np.array([-0.5236, -0.5236, -3.1416, 0.0])
    hi = np.array([0.5236, 0.5236, 3.1416, 0.1])
    q = np.concatenate([[lo[0], hi[1], math.pi / 2, 0.05], core.held[4:]])[None]
    feats = core.observer.joints(q)[0, :N_BASE_FEATURES]
    np.testing.assert_allclose(feats, [-1.0, 1.0, 0.0, 1.0, 0.0], atol=1e-4)


def test_reward_eq6_hand_case() -> None:
    """Eq. 6 by hand: r = -e/D - (1/sqrt(k)) ||Δq / range||, k the active joints, D the workspace bound."""
    # 0.1 m of error in a 0.5 m workspace, half of one joint's range over 4 active joints (6 columns)
    r = normalised(np.array([0.1]), np.array([[0.5, 0, 0, 0, 0, 0]]), np.ones(6), 0.5, n_active=4)
    assert r[0] == pytest.approx(-0.2 - 0.5 * 0.5)
    # in the proximal environment: one full tilt step from home towards a fixed goal
    core = ReachCore(1, robot="rcm_1tube", active_joints="base", reward="normalised", seed=0)
    core.reset_envs([0], start=core.held[None], goal=np.array([[0.0, 0.05, 0.15]]))
    rew, *_, info = core.step(np.array([[1.0, 0.0, 0.0, 0.0]]))
    D = 2 * (0.1 + 0.1047)  # 2 x (insertion max + exposed length max)
    expected = -info["measured_error"][0] / D - 0.5 * TILT / (2 * 0.5236)
    assert rew[0] == pytest.approx(expected, rel=1e-4)
    np.testing.assert_allclose(info["delta_q"][0], [TILT, 0, 0, 0, 0, 0], atol=1e-12)


def test_noise_decays_linearly() -> None:
    """σ_t = σ_max - (σ_max - σ_min) min(1, t/T) over all environments' steps; reset keeps t."""
    from ctr_policy.train import linear_decay_noise

    noise = linear_decay_noise(2, 0.5, 0.1, decay_steps=100, steps_per_call=4)
    assert noise.sigma() == pytest.approx(0.5)
    for _ in range(10):
        noise()
    assert noise.sigma() == pytest.approx(0.5 - 0.4 * 40 / 100)
    noise.reset()
    assert noise.t == 40
    for _ in range(30):
        noise()
    assert noise.sigma() == pytest.approx(0.1)
    np.random.seed(0)
    late = np.array([noise() for _ in range(4000)])
    assert late.std() == pytest.approx(0.1, rel=0.05)
    with pytest.raises(ValueError):
        linear_decay_noise(2, 0.1, 0.5, 100)


def test_build_model_uses_the_decaying_noise(tmp_path: Path) -> None:
    """algo_kwargs.action_noise_schedule gives DDPG the eq. 7 noise, its clock counting all environments."""
    from ctr_policy.train import build_model, make_training_env

    cfg = {"algo": "ddpg", "n_envs": 2, "seed": 0, "env": {"robot": "rcm_1tube", "active_joints": "base"},
           "algo_kwargs": {"learning_starts": 50, "buffer_size": 1000,
                           "action_noise_schedule": {"sigma_max": 0.5, "sigma_min": 0.1, "decay_steps": 400}}}
    model = build_model(cfg, make_training_env(cfg), tmp_path)
    model.learn(40)  # 20 steps of each of 2 environments, before learning_starts: no gradient steps
    copies = model.action_noise.noises  # SB3's VectorizedActionNoise: one copy per environment
    assert len(copies) == 2 and all(c.t == 40 for c in copies)
    assert copies[0].sigma() == pytest.approx(0.5 - 0.4 * 40 / 400)


def test_cosserat_on_a_base_composes_the_inner_solution() -> None:
    """Branch following on a base: the tube model solves q[4:], the tip is carried into rcm."""
    robot = load_robot("rcm_1tube")
    core = ReachCore(2, robot=robot, model="cosserat", seed=0)
    core.reset_envs([0, 1])
    np.testing.assert_allclose(core.tip, make_model("cosserat", robot).tip_position(core.q), atol=1e-9)
    _, _, _, info = core.step(np.full((2, 6), 0.3))
    assert not info["snapped"].any()


def test_ddpg_seed000_proximal_trains_and_evaluates(tmp_path: Path) -> None:
    """A tiny run of seed 000's proximal config: the decaying noise is used, the policy loads, and its
    targeting evaluation moves the base only."""
    from ctr_policy.controllers import PolicyController
    from ctr_policy.protocols import make_core, run_episodes
    from ctr_policy.train import apply_overrides, load_config, train

    cfg = apply_overrides(load_config("ddpg_seed000_proximal"), [
        "total_timesteps=300", "n_envs=2", "algo_kwargs.learning_starts=100", "algo_kwargs.buffer_size=1000",
        "algo_kwargs.action_noise_schedule.decay_steps=200", "eval.n_targets=8", "eval.max_steps=5",
        "eval.freq=100000", f"output_dir={tmp_path}"])
    out = train(cfg)
    assert (out / "model.zip").is_file() and (out / "normalization.json").is_file()
    ctrl = PolicyController.from_dir(out)
    assert ctrl.model.action_space.shape == (4,)
    core = make_core(ctrl, 6, seed=1, max_steps=10)
    core.reset_envs(np.arange(6))
    q0 = core.q.copy()
    r = run_episodes(ctrl, core, 1e-3, 10)
    assert r["errors"].shape == (6,) and r["lengths"].max() > 0
    np.testing.assert_array_equal(core.q[:, 4:], q0[:, 4:])
    assert np.abs(core.q[:, :4] - q0[:, :4]).max() > 0


def test_numerical_jacobian_on_a_base_matches_the_model() -> None:
    """The controllers' central differences step each joint by its kind (4 + 2n joints, not half and half)."""
    from ctr_description.constraints import sample
    from ctr_policy.controllers import numerical_jacobian, translation_mask

    robot = load_robot("rcm_3tube")
    model = make_model("constant_curvature", robot)
    assert translation_mask(robot).tolist() == [False] * 3 + [True] * 4 + [False] * 3
    q = sample(robot, 5, np.random.default_rng(2))
    np.testing.assert_allclose(numerical_jacobian(model, q), model.jacobian(q), atol=1e-5)


def test_roll_limit_feature_tells_the_two_ends_of_a_bounded_roll_apart() -> None:
    """(cos θ, sin θ) are the same at -π and +π; with roll_limit_feature a sixth feature maps θ over its
    limits (-1 .. 1), so a policy can see which way round the bounded roll may still turn."""
    from ctr_description import constraints as C
    from ctr_sim.envs.observation import ObservationSpec, Observer

    robot = load_robot("rcm_1tube")
    q = np.repeat(C.project(robot, robot.home_configuration)[None], 2, axis=0)
    q[0, 2], q[1, 2] = -math.pi + 1e-6, math.pi - 1e-6
    plain = Observer(ObservationSpec(goal_features="vector"), robot)
    limit = Observer(ObservationSpec(goal_features="vector", roll_limit_feature=True), robot)
    assert limit.size == plain.size + 1 and limit.n_base == N_BASE_FEATURES + 1
    a, b = plain.joints(q), limit.joints(q)
    np.testing.assert_allclose(a[0], a[1], atol=1e-5)  # the two ends look alike without it
    np.testing.assert_allclose(b[:, N_BASE_FEATURES], [-1.0, 1.0], atol=1e-5)
    np.testing.assert_allclose(b[:, :N_BASE_FEATURES], a[:, :N_BASE_FEATURES])
    core = ReachCore(3, ReachConfig(robot="rcm_1tube", active_joints="base", goal_features="vector",
                                    roll_limit_feature=True), seed=0)
    core.reset_envs(np.arange(3))
    assert core.observation().shape == (3, limit.size)
    with pytest.raises(ValueError, match="roll_limit_feature must be true or false"):
        ReachConfig(roll_limit_feature="yes").validate()
