"""Reach environments: env checker, batched VecEnv = N single envs, constraints after every action, options."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest

import ctr_sim.envs  # noqa: F401  (registers the environments)
from ctr_description import load_robot
from ctr_description.constraints import is_feasible
from ctr_sim.envs import CtrReachEnv, CtrReachGoalEnv
from ctr_sim.envs.vec import CtrReachVecEnv
from ctr_sim.kinematics import ConstantCurvature


@pytest.mark.parametrize("env_id", ["CtrReach-v0", "CtrReachGoal-v0"])
@pytest.mark.parametrize("kw", [{}, {"goal_features": "vector", "action_scaling": "adaptive"},
                                {"joint_representation": "egocentric", "reward": "normalised",
                                 "domain_randomisation": 0.2, "tip_noise": 1e-4, "rotation_noise": 0.01}])
def test_env_checker_passes(env_id, kw):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(env_id, **kw)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(env.unwrapped, skip_render_check=True)


def test_thesis_observation_layout():
    env = CtrReachEnv()
    obs, _ = env.reset(seed=3)
    core = env.core
    assert obs.shape == (11,)  # 3 x (cos, sin, beta) + |e| + delta (eq. 3.5)
    a = core.q[0, 3:]
    np.testing.assert_allclose(obs[0:9:3], np.cos(a), atol=1e-6)
    np.testing.assert_allclose(obs[1:9:3], np.sin(a), atol=1e-6)
    e = np.linalg.norm(core.goal[0] - core.tip[0])
    assert obs[9] == pytest.approx(e / core.cfg.error_scale, rel=1e-5)
    assert obs[10] == pytest.approx(0.020 / core.cfg.error_scale, rel=1e-5)


def test_goal_is_reachable_forward_kinematics_and_start_feasible():
    env = CtrReachEnv(reset_mode="resample")
    fk = ConstantCurvature(load_robot("rig_3tube"))
    for s in range(20):
        env.reset(seed=s)
        assert is_feasible(env.core.robot, env.core.q[0])
        np.testing.assert_allclose(env.core.tip[0], fk.tip_position(env.core.q[0]), atol=1e-12)
        assert np.all(np.abs(env.core.goal[0]) < 0.2)


def test_actions_bounded_and_constraints_hold_after_every_step():
    env = CtrReachEnv(max_steps=1000, tolerance=1e-9)
    env.reset(seed=0)
    robot = env.core.robot
    rng = np.random.default_rng(1)
    for _ in range(400):
        q_prev = env.core.q[0].copy()
        a = rng.choice([-5.0, 5.0], size=6)  # out of range on purpose: clipped to ±1
        _, _, _, _, info = env.step(a.astype(np.float32))
        assert is_feasible(robot, env.core.q[0])
        dq = env.core.q[0] - q_prev
        assert np.all(np.abs(dq[:3]) <= 1e-3 + 1e-12)
        assert np.all(np.abs(dq[3:]) <= math.radians(5) + 1e-12)
        np.testing.assert_allclose(info["delta_q"], dq, atol=1e-15)


def test_episode_ends_on_success_and_at_step_limit():
    env = CtrReachEnv(max_steps=7, tolerance=1e-9)
    env.reset(seed=0)
    for _k in range(7):
        _, _, term, trunc, _ = env.step(np.zeros(6, dtype=np.float32))
    assert trunc and not term
    env = CtrReachEnv(tolerance=0.5)  # everything is within 0.5 m
    env.reset(seed=0)
    _, r, term, _, info = env.step(np.zeros(6, dtype=np.float32))
    assert term and info["is_success"] and r == 0.0


def test_last_pose_vs_resample():
    env = CtrReachEnv(reset_mode="last_pose", max_steps=3, tolerance=1e-9)
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.ones(6, dtype=np.float32))
    q_end = env.core.q[0].copy()
    env.reset()
    np.testing.assert_array_equal(env.core.q[0], q_end)
    env = CtrReachEnv(reset_mode="resample")
    env.reset(seed=0)
    q0 = env.core.q[0].copy()
    env.reset()
    assert not np.allclose(env.core.q[0], q0)


def test_adaptive_action_scaling_shrinks_steps_near_goal():
    env = CtrReachEnv(action_scaling="adaptive", action_scale_distance=0.005)
    env.reset(seed=0)
    c = env.core
    c.goal[0] = c.tip[0] + np.array([0.001, 0, 0])
    c.tip_meas[0] = c.tip[0]
    np.testing.assert_allclose(c.action_to_delta(np.ones((1, 6))), 0.2 * c.step_limits[None], rtol=1e-9)
    c.goal[0] = c.tip[0] + np.array([0.05, 0, 0])
    np.testing.assert_allclose(c.action_to_delta(np.ones((1, 6))), c.step_limits[None], rtol=1e-9)


def _run_singles(n, seed, steps, actions, **kw):
    envs = [CtrReachEnv(**kw) for _ in range(n)]
    obs = [e.reset(seed=seed + i)[0] for i, e in enumerate(envs)]
    out = [np.array(obs)]
    rews, dones = [], []
    for t in range(steps):
        row_o, row_r, row_d = [], [], []
        for i, e in enumerate(envs):
            e.set_total_steps(n * t)
            o, r, term, trunc, _info = e.step(actions[t, i])
            e.set_total_steps(n * (t + 1))  # the batched env counts all n steps before observing
            o = e.reset()[0] if term or trunc else e._obs()
            row_o.append(o)
            row_r.append(r)
            row_d.append(term or trunc)
        out.append(np.array(row_o))
        rews.append(row_r)
        dones.append(row_d)
    return np.array(out), np.array(rews), np.array(dones)


@pytest.mark.parametrize("kw", [
    {"goal_features": "vector", "action_scaling": "adaptive", "tolerance": 0.004, "max_steps": 15},
    {"reset_mode": "last_pose", "tolerance": {"kind": "linear", "initial": 0.02, "final": 0.001, "n_steps": 2000},
     "max_steps": 20, "domain_randomisation": 0.1, "tip_noise": 2e-4, "translation_noise": 1e-4,
     "rotation_noise": 0.01, "reward": "sparse"},
])
def test_batched_vecenv_equals_single_envs(kw):
    n, seed, steps = 6, 100, 120
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (steps, n, 6)).astype(np.float32)
    o_s, r_s, d_s = _run_singles(n, seed, steps, actions, **kw)
    venv = CtrReachVecEnv(n, **kw)
    venv.seed(seed)
    obs = [venv.reset()]
    rews, dones = [], []
    for t in range(steps):
        o, r, d, _ = venv.step(actions[t])
        obs.append(o)
        rews.append(r)
        dones.append(d)
    assert np.array(dones).sum() > 3  # episodes did end and reset during the comparison
    np.testing.assert_array_equal(np.array(dones), d_s)
    np.testing.assert_allclose(np.array(rews), r_s, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(np.array(obs), o_s, rtol=1e-6, atol=1e-6)


def test_vecenv_terminal_observation_and_tolerance_counts_all_envs():
    venv = CtrReachVecEnv(8, seed=0, max_steps=5, tolerance={"kind": "linear", "initial": 0.02, "final": 0.001,
                                                              "n_steps": 80})
    venv.reset()
    for _ in range(5):
        _, _, d, infos = venv.step(np.zeros((8, 6), dtype=np.float32))
    assert d.all() and all("terminal_observation" in i for i in infos)
    assert venv.core.total_steps == 40
    assert venv.core.current_tolerance() == pytest.approx(0.02 - 0.019 * 40 / 80)


@pytest.mark.parametrize(("bonus", "tol"), [(0.0, 0.002), (10.0, 0.15)])
def test_goal_env_compute_reward_matches_step_reward(bonus, tol):
    env = CtrReachGoalEnv(reward="dense", tolerance=tol, success_bonus=bonus)
    obs, _ = env.reset(seed=4)
    successes = 0
    for _ in range(10):
        obs, r, *_rest, info = env.step(env.action_space.sample())
        r2 = env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
        assert r2 == pytest.approx(r, rel=1e-4, abs=1e-4)
        successes += bool(info["is_success"])
    if bonus:  # the 150 mm tolerance makes every step a success, so the bonus is what is compared
        assert successes == 10 and 0.0 < r <= bonus
    batch = env.compute_reward(np.zeros((5, 3)), np.ones((5, 3)) * 0.01, [info] * 5)
    assert batch.shape == (5,)


def test_cosserat_env_reports_and_penalises_unstable_configurations():
    """model='cosserat': the stability determinant is exposed; snapping costs reward and can end the episode."""
    import dataclasses

    import numpy as np
    import pytest

    from ctr_sim.envs.core import ReachCore

    with pytest.raises(ValueError, match="need model='cosserat'"):
        ReachCore(2, seed=0, unstable_penalty=1.0)
    plain = ReachCore(6, seed=0, model="cosserat")
    core = ReachCore(6, seed=0, model="cosserat", unstable_penalty=100.0, terminate_unstable=True)
    for c in (plain, core):
        c.reset_envs(np.arange(6))
    real_solve = core.model.solve

    def solve_with_env0_unstable(q, *a, **k):  # unstable equilibria are rare on the rig: mark one
        sol = real_solve(q, *a, **k)
        stability = sol.stability.copy()
        stability[0] = -abs(stability[0]) - 1.0
        return dataclasses.replace(sol, stability=stability)

    core.model.solve = solve_with_env0_unstable
    act = np.random.default_rng(1).uniform(-1, 1, (6, core.robot.n_joints))
    r0, term0, _, info0 = plain.step(act)
    r, term, _, info = core.step(act)
    np.testing.assert_allclose(core.tip, plain.tip, atol=1e-12)  # the solve's tip is the model's tip
    assert info["unstable"][0] and not info["unstable"][1:].any()
    assert not info0["unstable"].any()
    np.testing.assert_allclose(r[0], r0[0] - 100.0)
    np.testing.assert_allclose(r[1:], r0[1:])
    assert term[0] and not info["is_success"][0]
    np.testing.assert_array_equal(term[1:], term0[1:])


@pytest.mark.parametrize("model", ["constant_curvature", "cosserat"])
def test_replay_missed_repeats_a_missed_episode_on_its_own_plant(model):
    """A missed episode comes back once (its plant's tubes, start pose and goal, so its start tip too);
    a reached one never does, and evaluation plants draw their own targets whatever the config says."""
    from ctr_policy.protocols import EvalCore
    from ctr_sim.envs.core import ReachConfig, ReachCore

    cfg = ReachConfig(robot="rig_3tube", model=model, max_steps=2, reset_mode="resample", replay_missed=0.5,
                      domain_randomisation=0.2, tolerance=1e-9)
    core = ReachCore(16, cfg, seed=0)
    core.reset_envs(np.arange(16))
    before = {k: getattr(core, k).copy() for k in ("goal", "start_q", "tip")}
    kappa = core.params["kappa"].copy()
    for _ in range(2):
        *_, truncated, _ = core.step(np.zeros((16, core.action_size)))
    assert truncated.all() and len(core.missed) == 16  # a tolerance of 1 nm: every episode missed
    core.reset_envs(np.arange(16))
    replays = 0
    for i in range(16):
        src = [j for j in range(16) if np.array_equal(core.goal[i], before["goal"][j])]
        if src:
            j = src[0]
            replays += 1
            np.testing.assert_array_equal(core.start_q[i], before["start_q"][j])
            np.testing.assert_array_equal(core.params["kappa"][i], kappa[j])
            np.testing.assert_allclose(core.tip[i], before["tip"][j], atol=1e-9)
    assert 3 <= replays <= 13 and len(core.missed) == 16 - replays  # about half, each taken out once
    reached = ReachCore(4, ReachConfig(robot="rig_3tube", model=model, max_steps=2, reset_mode="resample",
                                       replay_missed=0.5, tolerance=1.0), seed=0)
    reached.reset_envs(np.arange(4))
    reached.step(np.zeros((4, reached.action_size)))
    assert not reached.missed  # every episode reached its goal at once (a 1 m tolerance)
    ev = EvalCore(4, cfg, seed=0, controller_model=None)
    assert ev.cfg.replay_missed == 0.0
    with pytest.raises(ValueError, match="replay_missed must be in"):
        ReachConfig(replay_missed=1.0, reset_mode="resample").validate()
    with pytest.raises(ValueError, match="needs reset_mode='resample'"):
        ReachConfig(replay_missed=0.2).validate()


def test_hold_on_success_runs_the_episode_on_and_a_held_goal_is_no_miss():
    """With hold_on_success an episode inside its tolerance goes on to max_steps (reward 0 there) and
    ends truncated; one that ends outside is a miss for replay, one that ends inside is not."""
    from ctr_sim.envs.core import ReachConfig, ReachCore

    def run(hold: bool, tol: float) -> tuple[list, list, list, ReachCore]:
        core = ReachCore(3, ReachConfig(robot="rig_3tube", max_steps=4, reset_mode="resample", replay_missed=0.5,
                                        hold_on_success=hold, tolerance=tol), seed=0)
        core.reset_envs(np.arange(3))
        out = [core.step(np.zeros((3, core.action_size))) for _ in range(4)]
        return [o[0] for o in out], [o[1] for o in out], [o[2] for o in out], core

    r, term, trunc, core = run(True, 1.0)  # a 1 m tolerance: inside from the first step
    assert all(t.dtype == bool for t in term + trunc)  # int flags would index, not mask, in VecNormalize
    assert not np.any(term[:3]) and not np.any(trunc[:3]) and trunc[3].all() and not term[3].any()
    assert np.all(np.array(r) == 0.0) and not core.missed
    _, term, trunc, _ = run(False, 1.0)
    assert term[0].all() and all(t.dtype == bool for t in term + trunc)  # the [Thesis] episode ends on success
    with pytest.raises(ValueError, match="hold_on_success must be true or false"):
        ReachConfig(hold_on_success="yes").validate()
    r, term, trunc, core = run(True, 1e-9)
    assert trunc[3].all() and np.all(np.array(r) < 0) and len(core.missed) == 3


def test_time_shaping_telescopes_to_the_potentials_and_pays_for_progress():
    """Potential-based shaping (time_shaping): per episode, Σ γ^t (shaped - sparse) = w(γ^T Φ_T - Φ_0)
    whatever the actions (so the optimal policies are the sparse reward's), and a step towards the
    quickest goal configuration earns more than the step away from it."""
    from ctr_sim.envs.core import ReachConfig, ReachCore
    from ctr_sim.time_optimal import chebyshev_steps

    kw = dict(robot="rig_3tube", reward="sparse", reset_mode="resample", max_steps=8, tolerance=1e-4)
    w, gamma = 2.0, 0.9
    shaped = ReachCore(4, ReachConfig(**kw, time_shaping=w, shaping_gamma=gamma, time_shaping_samples=20_000), seed=3)
    plain = ReachCore(4, ReachConfig(**kw), seed=3)
    for c in (shaped, plain):
        c.reset_envs(np.arange(4))
    np.testing.assert_array_equal(shaped.q, plain.q)  # the table draws from no environment's generator
    phi0 = shaped.potential.copy()
    assert np.all(phi0 < 0) and (shaped.time_to_go.count > 0).all()
    rng = np.random.default_rng(0)
    total = np.zeros(4)
    for t in range(8):
        a = rng.uniform(-1, 1, (4, shaped.action_size))
        rs, term, _, _ = shaped.step(a)
        rp, term_p, _, _ = plain.step(a)
        np.testing.assert_array_equal(term, term_p)
        assert not term.any()
        total += gamma ** t * (rs - rp)
    np.testing.assert_allclose(total, w * (gamma ** 8 * shaped.potential - phi0), atol=1e-9)

    shaped.reset_envs(np.arange(4))
    ttg = shaped.time_to_go
    _, steps = chebyshev_steps(shaped.q[:, None], ttg.candidates, shaped.step_limits, 3)
    d, _ = chebyshev_steps(shaped.q, ttg.candidates[np.arange(4), steps.argmin(1)], shaped.step_limits, 3)
    towards = np.clip(d / shaped.step_limits, -1, 1)
    q0 = shaped.q.copy()
    r_towards = shaped.step(towards)[0]
    shaped.q = q0.copy()
    shaped.tip = shaped.forward(q0)
    shaped.potential = shaped._potential()
    r_away = shaped.step(-towards)[0]
    assert np.all(r_towards > r_away + 1.0)
    from ctr_policy.controllers import DLSController
    from ctr_policy.protocols import make_core

    assert make_core(DLSController(), 2, 0, env={"time_shaping": 1.0}).time_to_go is None  # a training reward
    with pytest.raises(ValueError, match="time_shaping needs a model with one tip"):
        ReachConfig(time_shaping=1.0, model="cosserat").validate()
    with pytest.raises(ValueError, match="time_shaping must be >= 0"):
        ReachConfig(time_shaping=-1.0).validate()
