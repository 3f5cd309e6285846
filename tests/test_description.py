"""Robot descriptions: built-ins load, user files work, every bad file gets a precise error."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import yaml

from ctr_description import RobotDescriptionError, list_robots, load_robot, robot_from_dict


def rig_dict() -> dict:
    return load_robot("rig_3tube").to_dict()


def test_builtins_listed_and_load():
    assert {"rig_3tube", "curriculum_3tube"} <= set(list_robots())
    rig = load_robot("rig_3tube")
    assert rig.n_tubes == 3
    assert rig.joint_names == ["tube1_translation", "tube2_translation", "tube3_translation",
                               "tube1_rotation", "tube2_rotation", "tube3_rotation"]
    # thesis Table 3.1 as corrected: kappa in 1/m, E = 75 GPa
    assert rig.tubes[0].precurvature == pytest.approx(24.61)
    assert rig.tubes[2].youngs_modulus == pytest.approx(7.5e10)
    # homed exposed lengths 104.7 / 50 / 22 mm
    np.testing.assert_allclose(rig.lengths + rig.home_configuration[:3], [0.1047, 0.050, 0.022], atol=1e-9)
    cur = load_robot("curriculum_3tube")
    assert cur.tubes[1].curved_length == pytest.approx(0.0216)
    assert cur.calibration is None


def test_user_file_round_trip(tmp_path):
    d = rig_dict()
    d["name"] = "my_rig"
    p = tmp_path / "my_rig.yaml"
    p.write_text(yaml.safe_dump(d))
    r = load_robot(p)
    assert r.name == "my_rig"
    assert r.digest == load_robot("rig_3tube").digest  # content identical, name ignored
    d["tubes"][0]["precurvature"] = 20.0
    assert robot_from_dict(d).digest != r.digest


def _problems(d) -> str:
    with pytest.raises(RobotDescriptionError) as ei:
        robot_from_dict(d, "test.yaml")
    return str(ei.value)


@pytest.mark.parametrize(
    "mutate, expect",
    [
        (lambda d: d["tubes"][0].pop("length"), "tubes[0].length: missing"),
        (lambda d: d["tubes"][0].__setitem__("length", 340.36), "tubes[0].length = 340.36"),
        (lambda d: d["tubes"][1].__setitem__("inner_diameter", 0.002), "must be < outer_diameter"),
        (lambda d: d["tubes"][0].__setitem__("outer_diameter", 0.0008), "tubes do not nest"),
        (lambda d: d["tubes"][2].__setitem__("curved_length", 0.08), "must be <= length"),
        (lambda d: d["tubes"][0].__setitem__("youngs_modulus", 75), "a value in GPa?"),
        (lambda d: d["tubes"][0].__setitem__("shear_modulus", -2.5e10), "tubes[0].shear_modulus = -25000000000.0"),
        (lambda d: d["tubes"][0].__setitem__("youngs_modulus", "7.5e10"), "write 7.5e+10"),
        (lambda d: d["tubes"][0].__setitem__("precurvature", float("nan")), "must be a finite number"),
        (lambda d: d["tubes"].reverse(), "inner tubes must be longer"),
        (lambda d: d["joint_limits"].__setitem__("exposed_length", [[0, 0.1], [0, 0.05]]), "3 [min, max] pairs"),
        (lambda d: d["joint_limits"]["exposed_length"].__setitem__(0, [0.0077, 104.7]), "(a value in mm?)"),
        (lambda d: d["joint_limits"]["exposed_length"].__setitem__(1, [0.04, 0.03]), "min must be <= max"),
        (lambda d: d["joint_limits"].__setitem__("rotation", [[1.0, -1.0], None, None]), "min must be <= max"),
        (lambda d: d["calibration"].__setitem__("home_offset", [0.1, 0.11969, 0.05075]), "homed exposed length"),
        (lambda d: d["calibration"].__setitem__("steps_per_metre", [800000.0, 0.0, 1.0]), "must be > 0"),
        (lambda d: d["calibration"]["axes"][1].__setitem__("axis", "A"), "must be X, Y or Z"),
        (lambda d: d["calibration"]["axes"][1].__setitem__("axis", "X"), "same board axis"),
        (lambda d: d.__setitem__("colour", "blue"), "unknown top-level field"),
        (lambda d: d["tubes"][0].__setitem__("lenght", 0.3), "unknown tube field"),
    ],
)
def test_bad_descriptions_name_field_value_rule(mutate, expect):
    d = copy.deepcopy(rig_dict())
    mutate(d)
    msg = _problems(d)
    assert expect in msg, msg
    assert "test.yaml" in msg


def test_empty_feasible_set_rejected():
    d = rig_dict()
    # outer tube must stick out >= 40 mm but the middle at most 30 mm: nothing satisfies the ordering
    d["joint_limits"]["exposed_length"] = [[0.0077, 0.1047], [0.0, 0.030], [0.0, 0.022]]
    d["tubes"][2]["length"] = 0.1
    d["joint_limits"]["exposed_length"][2] = [0.04, 0.05]
    d["calibration"] = None
    assert "admit no configuration" in _problems(d)


def test_missing_file_and_bad_yaml(tmp_path):
    with pytest.raises(RobotDescriptionError, match="no such file"):
        load_robot(tmp_path / "nope.yaml")
    p = tmp_path / "broken.yaml"
    p.write_text("tubes: [a, b\n")
    with pytest.raises(RobotDescriptionError, match="not valid YAML"):
        load_robot(p)
    p.write_text("- 1\n- 2\n")
    with pytest.raises(RobotDescriptionError, match="top level must be a mapping"):
        load_robot(p)
