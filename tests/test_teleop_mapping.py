"""Teleop mapping core: clutch, scaling, axis maps, rate limits, deadband, paths, keys (property-based)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ctr_teleop.clutch import ClutchMapper, axis_map, deadband, integrate_velocity, rate_limit
from ctr_teleop.keymap import STEPS, apply_key
from ctr_teleop.paths import PathError, circle, line, load_waypoints, thesis_presets

vec = st.lists(st.floats(-0.2, 0.2), min_size=3, max_size=3).map(np.array)
PERMS = [np.eye(3), np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1.0]]), np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0.0]])]


@settings(max_examples=100, deadline=None)
@given(start=vec, d0=vec, moves=st.lists(vec, min_size=1, max_size=20), scale=st.floats(0.05, 2.0),
       perm=st.sampled_from(range(3)))
def test_clutched_target_follows_scaled_mapped_device_motion(start, d0, moves, scale, perm):
    m = ClutchMapper(start, scale=scale, axes=PERMS[perm], max_speed=1e9)
    m.engage(d0)
    for d in moves:
        m.update(d, 0.01)
    np.testing.assert_allclose(m.target, start + scale * PERMS[perm] @ (moves[-1] - d0), atol=1e-12)


@settings(max_examples=100, deadline=None)
@given(start=vec, d0=vec, d1=vec, later=st.lists(vec, min_size=1, max_size=10))
def test_release_holds_and_reengaging_does_not_jump(start, d0, d1, later):
    m = ClutchMapper(start, scale=0.5, max_speed=1e9)
    m.engage(d0)
    held = m.update(d1, 0.01)
    m.release()
    for d in later:  # device moves while released: the target holds
        np.testing.assert_array_equal(m.update(d, 0.01), held)
    m.engage(later[-1])  # re-engage elsewhere: no jump
    np.testing.assert_allclose(m.update(later[-1], 0.01), held, atol=1e-15)


@settings(max_examples=100, deadline=None)
@given(a=vec, b=vec, v=st.floats(0.001, 0.1), dt=st.floats(0.001, 0.1))
def test_rate_limit_never_exceeds_the_speed_and_heads_straight(a, b, v, dt):
    r = rate_limit(a, b, v, dt)
    assert np.linalg.norm(r - a) <= v * dt + 1e-12
    if np.linalg.norm(b - a) > v * dt:
        np.testing.assert_allclose(np.cross(r - a, b - a), 0, atol=1e-12)
    else:
        np.testing.assert_array_equal(r, b)


def test_clamp_is_applied_and_bad_inputs_refused():
    m = ClutchMapper(np.zeros(3), max_speed=10.0, clamp=lambda p: np.clip(p, -0.01, 0.01))
    m.engage(np.zeros(3))
    assert np.abs(m.update(np.array([1.0, 0, 0]), 0.1)).max() <= 0.01
    with pytest.raises(ValueError, match="not finite"):
        m.update(np.array([np.nan, 0, 0]), 0.01)
    with pytest.raises(ValueError, match="orthonormal"):
        axis_map([1, 0, 0, 0, 2, 0, 0, 0, 1])
    with pytest.raises(ValueError, match="scale"):
        ClutchMapper(np.zeros(3), scale=0.0)


@settings(max_examples=100, deadline=None)
@given(v=vec, th=st.floats(0.0, 0.1))
def test_deadband_is_continuous_and_zero_inside(v, th):
    out = deadband(v, th)
    assert np.all(out[np.abs(v) <= th] == 0)
    assert np.all(np.abs(out) <= np.abs(v) + 1e-15)
    assert np.all(np.sign(out[out != 0]) == np.sign(v[out != 0]))


def test_velocity_integration_caps_speed():
    t = integrate_velocity(np.zeros(3), np.array([10.0, 0, 0]), scale=1.0, max_speed=0.02, dt=0.5)
    np.testing.assert_allclose(t, [0.01, 0, 0])
    assert np.all(integrate_velocity(np.zeros(3), np.array([0.01, 0, 0]), 1.0, 1.0, 1.0, threshold=0.05) == 0)


@settings(max_examples=50, deadline=None)
@given(a=vec, b=vec, speed=st.floats(0.001, 0.05), t=st.floats(0, 100))
def test_line_path_moves_at_speed_and_stays_on_the_segment(a, b, speed, t):
    p = line(a, b, speed)
    x = p.at(t)
    s = min(t * speed, p.length)
    np.testing.assert_allclose(np.linalg.norm(x - a), s, atol=1e-9)
    np.testing.assert_allclose(np.cross(x - a, b - a), 0, atol=1e-9)


def test_circle_and_loop():
    c = circle([0.01, 0, 0.06], 0.015, 0.005, n=721)
    pts = c.at(np.linspace(0, c.duration, 200))
    np.testing.assert_allclose(np.linalg.norm(pts - [0.01, 0, 0.06], axis=1), 0.015, atol=2e-6)
    np.testing.assert_allclose(pts[:, 2], 0.06, atol=1e-12)
    assert c.length == pytest.approx(2 * np.pi * 0.015, rel=1e-4)
    looped = line([0, 0, 0], [0.01, 0, 0], 0.01, loop=True)
    np.testing.assert_allclose(looped.at(2.5), [0.005, 0, 0], atol=1e-12)  # out, back, half out
    np.testing.assert_allclose(np.linalg.norm(looped.velocity(0.5)), 0.01, rtol=1e-6)


def test_thesis_presets_are_reachable():
    from ctr_description import load_robot
    from ctr_sim.workspace import Workspace

    ws = Workspace.for_robot(load_robot("rig_3tube"))
    for p in thesis_presets().values():
        assert ws.contains(p.at(np.linspace(0, p.duration, 5000))).all()


def test_thesis_presets_on_a_base_robot_sit_about_its_port_in_rcm():
    """On rcm_3tube the presets are the rig's curves about the tubes' port at the base's home (20 mm
    of insertion, upright), given in frame rcm, and lie in that robot's workspace."""
    from ctr_description import load_robot
    from ctr_sim.workspace import Workspace

    robot = load_robot("rcm_3tube")
    rig, on_base = thesis_presets(), thesis_presets(robot)
    assert robot.home_configuration[3] == pytest.approx(0.020)
    for k, p in on_base.items():
        np.testing.assert_allclose(p.points, rig[k].points + np.array([0.0, 0.0, 0.020]), atol=1e-12)
        assert p.speed == rig[k].speed and p.name == k
    ws = Workspace.for_robot(robot)
    for p in on_base.values():
        assert ws.contains(p.at(np.linspace(0, p.duration, 2000))).all()


def test_waypoint_files(tmp_path):
    f = tmp_path / "w.csv"
    f.write_text("x,y,z\n0,0,50\n10,0,50\n10,10,60\n")
    p = load_waypoints(f, 0.005, units="mm")
    np.testing.assert_allclose(p.points[1], [0.01, 0, 0.05])
    y = tmp_path / "w.yaml"
    y.write_text("waypoints:\n  - [0, 0, 0.05]\n  - [0.01, 0, 0.05]\n")
    assert load_waypoints(y, 0.005).length == pytest.approx(0.01)
    bad = tmp_path / "bad.csv"
    bad.write_text("0,0,50\n1,two,3\n")
    with pytest.raises(PathError, match="line 2"):
        load_waypoints(bad, 0.005)
    with pytest.raises(PathError, match="no such file"):
        load_waypoints(tmp_path / "none.csv", 0.005)
    (tmp_path / "n.yaml").write_text("- [0, 0]\n")
    with pytest.raises(PathError, match="not \\[x, y, z\\]"):
        load_waypoints(tmp_path / "n.yaml", 0.005)
    with pytest.raises(PathError, match="speed"):
        line([0, 0, 0], [1, 0, 0], 0.0)


def test_keys():
    t, s, what = apply_key(np.zeros(3), STEPS["3"], "r")
    np.testing.assert_allclose(t, [0, 0, 0.001])
    t, s, what = apply_key(t, s, "4")
    assert s == 0.005 and "5 mm" in what
    t, s, _ = apply_key(t, s, "a")
    np.testing.assert_allclose(t, [-0.005, 0, 0.001])
    t2, _, what = apply_key(t, s, "z")
    np.testing.assert_array_equal(t2, t)
    assert "unknown key" in what


def test_cosserat_presets_keep_the_thesis_sizes_inside_the_cosserat_workspace():
    """model 'cosserat' places a line and a circle of the thesis' sizes where the rig's exact mechanics
    reach (the thesis' own lie above 95 % of its stable tips); make_path and path_node pick them by model."""
    from ctr_description import load_robot
    from ctr_sim.workspace import Workspace
    from ctr_teleop.path_node import make_path

    rig = load_robot("rig_3tube")
    thesis, cos = thesis_presets(rig), thesis_presets(rig, "cosserat")
    assert set(cos) == set(thesis) == {"line", "circle"}
    for k in cos:
        assert cos[k].length == pytest.approx(thesis[k].length, rel=1e-3) and cos[k].speed == thesis[k].speed
        assert np.linalg.norm(cos[k].points[0] - thesis[k].points[0]) > 0.01
    ws = Workspace.for_robot(rig, "cosserat")
    for p in cos.values():
        assert ws.contains(p.at(np.linspace(0, p.duration, 2000))).all()
    np.testing.assert_allclose(make_path("circle", 0.002, False, robot=rig, model="cosserat").points,
                               cos["circle"].points)
    np.testing.assert_allclose(make_path("line", 0.002, False, robot=rig).points, thesis["line"].points)
