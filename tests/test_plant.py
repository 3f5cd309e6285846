"""Plants apart from the controller's model: the perturbed description, latency, ctr-eval's plant options,
and no command leaving the joint constraints on any plant."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ctr_description import constraints as C
from ctr_description import load_robot
from ctr_policy.closed_loop import Tracker
from ctr_policy.controllers import SHIPPED_POLICY, FeedbackDLSController, HybridController, PolicyController
from ctr_sim.kinematics import MODELS, make_model
from ctr_sim.plant import DelayLine, PlantSpec, perturbed_robot

RIG = load_robot("rig_3tube")


def test_perturbed_robot_scales_within_bounds_deterministically():
    a, b = perturbed_robot(RIG, 7, 0.2), perturbed_robot(RIG, 7, 0.2)
    assert a.digest == b.digest != perturbed_robot(RIG, 8, 0.2).digest
    assert perturbed_robot(RIG, 7, 0.0) is RIG
    for t0, t in zip(RIG.tubes, a.tubes, strict=True):
        for f in ("precurvature", "youngs_modulus", "shear_modulus"):
            assert 0.8 - 1e-12 <= getattr(t, f) / getattr(t0, f) <= 1.2 + 1e-12
        assert t.curved_length <= t.length and t.curved_length >= 0.8 * t0.curved_length - 1e-12
    assert a.limits == RIG.limits and a.calibration == RIG.calibration
    assert RIG.tubes[0].precurvature == load_robot("rig_3tube").tubes[0].precurvature  # nominal untouched
    with pytest.raises(ValueError):
        perturbed_robot(RIG, 0, 1.0)


def test_delay_line_hands_measurements_on_late():
    d = DelayLine(2)
    assert [float(d.push(np.array([k]))[0][0]) for k in range(5)] == [0, 0, 0, 1, 2]
    d.clear()
    assert float(d.push(np.array([9]))[0][0]) == 9


def test_ctr_eval_runs_on_a_plant_that_differs(tmp_path):
    from ctr_policy.evaluate import main

    out = tmp_path / "m.json"
    assert main(["--controller", "dls_feedback", "--targets", "6", "--plant-model", "dominant_stiffness",
                 "--perturb", "0.1", "--tip-noise", "1e-5", "--latency", "1", "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["plant"]["model"] == "dominant_stiffness" and res["plant"]["perturb"] == 0.1
    with pytest.raises(SystemExit):
        main(["--perturb", "1.5"])


def test_ctr_eval_calibrates_online_on_a_perturbed_plant_and_not_on_the_described_one(tmp_path):
    """--calibrate-online: every fit is reported; on tubes ±20 % off the first is adopted and predicts
    held-out poses far better than the description, on the described tubes none is adopted."""
    from ctr_policy.evaluate import main

    fits = {}
    for name, plant in (("perturbed", ["--perturb", "0.2", "--perturb-seed", "1001"]), ("described", [])):
        out = tmp_path / f"{name}.json"
        assert main(["--controller", "dls", "--targets", "80", "--max-steps", "40", "--calibrate-online", "1",
                     "--json", str(out), *plant]) == 0
        res = json.loads(out.read_text())
        assert res["calibrate_online"] == 1
        fits[name] = res["controllers"]["dls"]["online_calibration"]["targeting"]
    first = fits["perturbed"][0]
    assert first["call"] == 1 and first["samples"] == 80 and first["adopted"], first
    assert first["median_calibrated"] < 0.1 * first["median_nominal"], first
    assert fits["described"] and not any(f["adopted"] for f in fits["described"]), fits["described"]
    with pytest.raises(SystemExit):
        main(["--calibrate-online", "0"])


@pytest.fixture(scope="module")
def controllers():
    """The two feedback controllers the property test drives (the hybrid needs the shipped policy)."""
    out = {"dls": FeedbackDLSController()}
    if (SHIPPED_POLICY / "model.zip").exists():
        out["hybrid"] = HybridController(PolicyController.from_dir())
    return out


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(model=st.sampled_from(sorted(MODELS)), perturb=st.floats(0.0, 0.4), seed=st.integers(0, 1000),
       noise=st.floats(0.0, 2e-3), name=st.sampled_from(["dls", "hybrid"]))
def test_no_command_leaves_the_constraints_on_any_plant(controllers, model, perturb, seed, noise, name):
    ctrl = controllers.get(name, controllers["dls"])
    ctrl.reset()
    mode = "hybrid" if isinstance(ctrl, HybridController) else "closed_loop"
    tracker = Tracker(ctrl, mode, robot=RIG)
    plant = make_model(model, PlantSpec(perturb=perturb, perturb_seed=seed).robot(tracker.robot))
    rng = np.random.default_rng(seed)
    q = C.sample(tracker.robot, 1, rng)[0]
    goal = plant.tip_position(C.sample(tracker.robot, 1, rng)[0])
    for _ in range(12):
        q_meas = q + noise * rng.standard_normal(q.shape) * [1, 1, 1, 50, 50, 50]  # joint readings off
        tip_meas = plant.tip_position(q) + noise * rng.standard_normal(3)
        cmd = tracker.step(q_meas, tip_meas, goal).command
        assert C.is_feasible(tracker.robot, cmd)
        q = cmd
