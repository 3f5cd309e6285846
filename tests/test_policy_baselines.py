"""Baseline controllers, protocols, the training CLI (config overrides, output folder) and ctr-eval outputs."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ctr_description.constraints import is_feasible
from ctr_policy.control_state import ControlLimits
from ctr_policy.controllers import DLSController, JacobianController, numerical_jacobian
from ctr_policy.protocols import control_state, error_metrics, make_core, path_following, precision, targeting
from ctr_policy.train import apply_overrides, load_config
from ctr_sim.envs.core import ReachConfig


def test_numerical_jacobian_matches_finite_step():
    c = make_core(DLSController(), 4, 0)
    c.reset_envs(np.arange(4))
    J = numerical_jacobian(c.model, c.q)
    dq = np.array([1e-6, -2e-6, 1e-6, 1e-4, -2e-4, 1e-4])
    p1 = c.model.tip_position(c.q + dq)
    np.testing.assert_allclose(p1 - c.tip, J @ dq, atol=2e-9)


def test_jacobian_law_eq312_no_limits():
    ctrl = JacobianController(gain=2.0, dt=0.1)
    c = make_core(ctrl, 3, 1)
    c.reset_envs(np.arange(3))
    dq = ctrl.delta(control_state(c), c.model, ControlLimits(c.robot, c.step_limits))
    J = numerical_jacobian(c.model, c.q)
    np.testing.assert_allclose(J @ dq[..., None], 0.2 * (c.goal - c.tip)[..., None], atol=1e-9)
    assert not ctrl.constrained


def test_dls_respects_step_limits_and_constraints():
    ctrl = DLSController()
    r = targeting(ctrl, n_targets=40, seed=3)
    c = make_core(ctrl, 40, 3)
    c.reset_envs(np.arange(40))
    dq = ctrl.delta(control_state(c), c.model, ControlLimits(c.robot, c.step_limits))
    assert np.all(np.abs(dq) <= c.step_limits + 1e-12)
    assert r["metrics"]["success_rate"] > 0.5


def test_dls_precision_converges_quadratically_near_goal():
    ctrl = DLSController()
    c = make_core(ctrl, 30, 9)
    c.reset_envs(np.arange(30))
    from ctr_description.constraints import sample

    q_goal = sample(c.robot, 30, np.random.default_rng(0))
    start = q_goal.copy()
    start[:, 3:] += 0.02  # a nearby start
    c.reset_envs(np.arange(30), start=start, goal=c.forward(q_goal))
    from ctr_policy.protocols import run_episodes

    r = run_episodes(ctrl, c, 1e-7, 10)
    assert np.mean(r["errors"] < 1e-6) > 0.9
    assert all(is_feasible(c.robot, q) for q in c.q)


def test_path_following_reachable_paths():
    r = path_following(DLSController(), "circle", n_starts=2, seed=0)
    d = np.asarray(r["desired"])
    assert d.shape[0] == 2 and np.allclose(d[:, 0], d[:, -1], atol=1e-9)  # closed circle
    assert r["metrics"]["mean_error_mm"] < 1.0


def test_error_metrics():
    m = error_metrics(np.array([0.0005, 0.002]), np.array([3, 50]), 0.001)
    assert m["success_rate"] == 0.5 and m["mean_error_mm"] == pytest.approx(1.25)
    assert m["max_error_mm"] == pytest.approx(2.0) and m["mean_episode_length"] == 26.5


def test_precision_protocol_reports_fraction():
    r = precision(DLSController(), n_targets=10, seed=0, max_steps=30)
    assert 0.0 <= r["metrics"]["fraction_under_stop"] <= 1.0


def test_targeting_stop_ends_episodes_deeper_and_still_judges_at_the_tolerance(capsys):
    """stop < tolerance runs on past the 1 mm crossing (DLS then lands far deeper), stop 0 runs every
    step, and success stays judged at the tolerance; ctr-eval refuses a stop outside [0, 1 mm]."""
    crossed = targeting(DLSController(), n_targets=12, seed=1, max_steps=100)
    deep = targeting(DLSController(), n_targets=12, seed=1, max_steps=100, stop=1e-5)
    every = targeting(DLSController(), n_targets=12, seed=1, max_steps=100, stop=0.0)
    assert crossed["metrics"]["stop_tolerance_mm"] == 1.0 and deep["metrics"]["stop_tolerance_mm"] == 0.01
    assert deep["metrics"]["success_tolerance_mm"] == 1.0
    e1, e2 = np.array(crossed["errors_m"]), np.array(deep["errors_m"])
    ok = e1 < 1e-3
    assert ok.sum() >= 10 and np.all(e2[ok] < 1e-4) and e1[ok].mean() > 10 * e2[ok].mean()  # crossing stops short
    assert np.all(np.array(deep["lengths"])[ok] >= np.array(crossed["lengths"])[ok])
    assert np.all(np.array(every["lengths"]) == 100)
    with pytest.raises(ValueError, match="stop"):
        targeting(DLSController(), n_targets=2, seed=1, stop=-1e-3)
    from ctr_policy.evaluate import main

    with pytest.raises(ValueError, match="stop must be"):
        targeting(DLSController(), n_targets=2, seed=1, stop=2e-3)  # past the tolerance: success unreachable
    for bad in ("-0.001", "0.002", "nan"):
        with pytest.raises(SystemExit):
            main(["--stop", bad])
        assert "--stop must be" in capsys.readouterr().err


def test_config_overrides_and_shipped_configs():
    cfg = load_config("ppo")
    cfg2 = apply_overrides(cfg, ["algo_kwargs.gamma=0.9", "env.tolerance.final=0.001", "total_timesteps=1e3"])
    assert cfg2["algo_kwargs"]["gamma"] == 0.9 and cfg["algo_kwargs"]["gamma"] != 0.9
    assert cfg2["env"]["tolerance"]["final"] == 0.001
    for name in ("ppo", "ppo_thesis", "a2c", "ddpg_her", "sac", "td3", "ddpg_her_curriculum",
                 "ppo_curriculum_cosserat", "ppo_precise"):
        c = load_config(name)
        assert c["algo"] in ("ppo", "a2c", "ddpg", "sac", "td3")
        ReachConfig(**c["env"]).validate()  # every env key is a real option with an allowed value
    seed3 = load_config("ddpg_her_curriculum")
    assert (seed3["env"]["robot"], seed3["env"]["model"], seed3["n_envs"], seed3["total_timesteps"]) == (
        "curriculum_3tube", "cosserat", 19, 300_000)
    from ctr_policy.controllers import SHIPPED_POLICY

    precise = load_config("ppo_precise")  # `make train`'s second stage gives the shipped default
    assert (precise["init_from"], precise["policy_name"]) == ("rig_3tube_ppo", SHIPPED_POLICY.name)
    t = load_config("ppo_thesis")["algo_kwargs"]
    assert (t["n_steps"], t["batch_size"], t["gamma"], t["n_epochs"], t["vf_coef"]) == (512, 32, 0.9, 4, 0.45)


@pytest.mark.parametrize("algo", ["ppo", "ddpg_her"])
def test_train_cli_writes_output_folder(tmp_path, algo):
    from ctr_policy.train import main

    out = tmp_path / algo
    over = ["total_timesteps=600", "n_envs=4", "eval.freq=300", "eval.n_targets=5", "eval.max_steps=7",
            "checkpoint_freq=400"]
    if algo == "ppo":
        over += ["algo_kwargs.n_steps=64", "algo_kwargs.batch_size=64"]
    else:
        over += ["algo_kwargs.learning_starts=300", "algo_kwargs.buffer_size=2000", "env.max_steps=20"]
    assert main([algo, *over, "--output", str(out)]) == 0
    for f in ("model.zip", "config.yaml", "robot.yaml", "metrics.json", "vecnormalize.pkl"):
        assert (out / f).exists(), f
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["evaluations"] and "env_steps_per_s" in metrics
    assert all(e["mean_episode_length"] <= 7 for e in metrics["evaluations"])  # eval.max_steps is honoured
    if algo == "ppo":  # resume continues from the saved model; options may precede the overrides
        assert main([algo, "--output", str(out / "r"), *over, "total_timesteps=200",
                     "--resume", str(out / "model.zip")]) == 0


def test_ctr_eval_cli_writes_json_markdown_png(tmp_path):
    from ctr_policy.evaluate import main

    js = tmp_path / "m.json"
    assert main(["--controller", "dls,jacobian", "--protocol", "targeting,path", "--targets", "20",
                 "--starts", "2", "--max-steps", "8", "--json", str(js), "--report", str(tmp_path / "rep")]) == 0
    res = json.loads(js.read_text())
    assert set(res["controllers"]) == {"dls", "jacobian"}
    m = res["controllers"]["dls"]["targeting"]
    assert res["targeting_max_steps"] == 8 and m["mean_episode_length"] <= 8
    for k in ("mean_error_mm", "sd_error_mm", "median_error_mm", "p95_error_mm", "max_error_mm", "success_rate",
              "mean_episode_length", "compute_ms_per_step"):
        assert k in m
    assert (tmp_path / "rep" / "report.md").exists()
    assert (tmp_path / "rep" / "targeting_errors.png").exists()
    assert list((tmp_path / "rep").glob("dls_path_*.png"))


def test_evaluation_on_another_kinematic_model():
    """ctr-eval --model cosserat: controllers (a policy trained on constant curvature too) run on the Cosserat model."""
    from ctr_policy.controllers import DLSController
    from ctr_policy.evaluate import evaluate
    from ctr_policy.protocols import make_core

    core = make_core(DLSController(), 4, seed=0, env={"model": "cosserat"})
    assert core.model.name == "cosserat"
    out = evaluate(["dls"], ["targeting"], targets=8, seed=0, progress=False, model="cosserat")
    assert out["results"]["model"] == "cosserat"
    m = out["results"]["controllers"]["dls"]["targeting"]
    assert m["n"] == 8 and 0.0 <= m["success_rate"] <= 1.0


def test_her_policy_folder_loads_for_evaluation(tmp_path):
    """A DDPG+HER training folder loads back (SB3 needs a goal env to rebuild the HER buffer) and acts."""
    import subprocess
    import sys
    from pathlib import Path

    import numpy as np

    from ctr_policy.controllers import PolicyController
    from ctr_policy.protocols import targeting

    exe = Path(sys.executable).parent / "ctr-train"
    r = subprocess.run([str(exe), "ddpg_her", "total_timesteps=300", "n_envs=2", "eval.freq=100000",
                        "algo_kwargs.learning_starts=100", "checkpoint_freq=100000", "--output", str(tmp_path / "her")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    ctrl = PolicyController.from_dir(tmp_path / "her")
    m = targeting(ctrl, n_targets=5, seed=0, max_steps=3)["metrics"]
    assert m["n"] == 5 and np.isfinite(m["mean_error_mm"])


def test_init_from_seeds_a_policy_that_observes_more_features(tmp_path):
    """A policy without branch features seeds one with them: the new inputs start with zero weights, so
    the seeded policy acts as its source did; a different network is refused."""
    from ctr_policy.algorithms import algorithm
    from ctr_policy.train import build_model, init_from_policy, main, make_training_env

    tiny = ["n_envs=2", "algo_kwargs.n_steps=64", "algo_kwargs.batch_size=64", "eval.freq=100000",
            "eval.n_targets=2", "eval.max_steps=3", "checkpoint_freq=100000"]
    src = tmp_path / "src"
    assert main(["ppo", "total_timesteps=128", *tiny, "--output", str(src)]) == 0
    cfg = apply_overrides(load_config("ppo"), [*tiny, "env.model=cosserat", "env.branch_features=true"])
    venv = make_training_env(cfg)
    model = build_model(cfg, venv, tmp_path / "new")
    init_from_policy(model, venv, src)
    raw = venv.venv.reset()
    obs = venv.normalize_obs(raw)
    old = algorithm("ppo").load(str(src / "model.zip"), device="cpu")
    a_new, _ = model.predict(obs, deterministic=True)
    a_old, _ = old.predict(obs[:, :-4], deterministic=True)
    np.testing.assert_allclose(a_new, a_old, atol=1e-6)
    assert np.any(obs[:, -4:] != 0)  # the features are there, and do not move the seeded policy yet
    # deployed, the policy computes them on its own model, following the branch; only on the Cosserat one
    from ctr_policy.controllers import PolicyController
    from ctr_policy.fast_inference import FastPolicy
    from ctr_sim.kinematics import make_model

    ctrl = PolicyController.from_model(model, venv, cfg)
    m = targeting(ctrl, n_targets=3, seed=0, max_steps=3, env={"model": "cosserat"})["metrics"]
    assert m["n"] == 3 and np.isfinite(m["mean_error_mm"])
    core = venv.venv.core
    assert FastPolicy.build(ctrl, ControlLimits(core.robot, core.step_limits)) is None
    with pytest.raises(ValueError, match="branch of a Cosserat equilibrium"):
        ctrl.branch(make_model("constant_curvature", core.robot), core.q)
    same_cfg = apply_overrides(load_config("ppo"), tiny)  # the same network: weights as saved
    venv1 = make_training_env(same_cfg)
    same = build_model(same_cfg, venv1, tmp_path / "same")
    init_from_policy(same, venv1, src)
    np.testing.assert_allclose(same.predict(obs[:, :-4], deterministic=True)[0], a_old, atol=1e-6)
    wide = apply_overrides(load_config("ppo"), [*tiny, "policy_kwargs.net_arch.pi=[64,64]"])
    venv2 = make_training_env(wide)
    with pytest.raises(ValueError, match="another observation or network"):
        init_from_policy(build_model(wide, venv2, tmp_path / "w"), venv2, src)
