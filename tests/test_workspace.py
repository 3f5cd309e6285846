"""Reachable-workspace model: membership, nearest point, on-disk cache keyed by content."""

from __future__ import annotations

import numpy as np
import pytest

from ctr_description import constraints as C
from ctr_description import load_robot, robot_from_dict
from ctr_sim.kinematics import ConstantCurvature
from ctr_sim.workspace import Workspace, cache_dir

RIG = load_robot("rig_3tube")


@pytest.fixture
def ws(tmp_path, monkeypatch):
    monkeypatch.setenv("CTR_CACHE_DIR", str(tmp_path))
    return Workspace.for_robot(RIG, samples=50_000)


def test_reachable_points_are_contained_and_far_ones_are_not(ws):
    q = C.sample(RIG, 2000, np.random.default_rng(42))  # other seed than the build
    p = ConstantCurvature(RIG).tip_position(q)
    assert ws.contains(p).mean() > 0.97
    assert not ws.contains(np.array([0.0, 0.0, 0.20]))  # 200 mm out: beyond the 104.7 mm inner tube
    assert not ws.contains(np.array([0.2, 0.0, 0.05]))
    assert not ws.contains(np.array([np.nan, 0.0, 0.05]))
    np.testing.assert_array_equal(ws.nearest(p[:5])[ws.contains(p[:5])], p[:5][ws.contains(p[:5])])


def test_nearest_point_of_an_outside_point_is_reachable_and_closest(ws):
    outside = np.array([[0.0, 0.0, 0.2], [0.15, 0.05, 0.02]])
    n = ws.nearest(outside)
    assert ws.contains(n).all()
    for o, m in zip(outside, n, strict=True):
        assert np.linalg.norm(o - m) <= np.linalg.norm(ws.points - o, axis=1).min() + 1e-15
    qn = ws.nearest_configuration(n)
    np.testing.assert_allclose(ConstantCurvature(RIG).tip_position(qn), n, atol=1e-12)
    with pytest.raises(ValueError, match="NaN"):
        ws.nearest(np.array([np.inf, 0, 0]))


def test_cache_is_keyed_by_description_content(tmp_path, monkeypatch):
    monkeypatch.setenv("CTR_CACHE_DIR", str(tmp_path))
    a = Workspace.for_robot(RIG, samples=20_000)
    files = list(cache_dir().glob("*.npz"))
    assert len(files) == 1
    b = Workspace.for_robot(RIG, samples=20_000)  # loaded, not rebuilt
    np.testing.assert_array_equal(a.points, b.points)
    d = RIG.to_dict()
    d["tubes"][0]["precurvature"] = 20.0
    Workspace.for_robot(robot_from_dict(d), samples=20_000)
    assert len(list(cache_dir().glob("*.npz"))) == 2
    files[0].write_bytes(b"not an npz")  # a corrupt cache is rebuilt, not fatal
    c = Workspace.for_robot(RIG, samples=20_000)
    np.testing.assert_array_equal(c.points, a.points)
