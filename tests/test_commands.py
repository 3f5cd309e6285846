"""Command-line entry points: ctr-robot and ctr-sim-demo (scripted joints over DDS), run as a user would."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ctr_description import constraints as C
from ctr_description import load_robot
from ctr_sim.demo import waypoints
from ctr_sim.kinematics import ConstantCurvature

BIN = Path(sys.executable).parent


def test_ctr_robot_show_prints_table_limits_and_workspace():
    r = subprocess.run([str(BIN / "ctr-robot"), "show", "rig_3tube", "--samples", "20000"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert "340.36" in out and "24.61" in out  # tube table
    assert "exposed [7.70, 104.70] mm" in out  # limits
    xmax = float(re.search(r"x: \[\s*(-?[\d.]+),\s*(-?[\d.]+)\]", out).group(2))
    assert 60 < xmax < 75


def test_ctr_robot_reports_bad_files(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("name: x\ntubes: []\n")
    r = subprocess.run([str(BIN / "ctr-robot"), "show", str(p)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "tubes = []" in r.stderr


@pytest.mark.serial
def test_demo_drives_the_real_node_and_prints_tip_positions(ros_env):
    assert shutil.which("ctr-sim-demo", path=str(BIN))
    r = subprocess.run([str(BIN / "ctr-sim-demo")], env=ros_env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    rows = [line.split() for line in r.stdout.splitlines() if re.match(r"^\s+\d+\s+\d", line)]
    robot = load_robot("rig_3tube")
    wps = waypoints(robot)
    assert len(rows) == len(wps)
    assert C.is_feasible(robot, wps).all()
    tips = np.array([[float(v) for v in row[2:5]] for row in rows])
    np.testing.assert_allclose(tips, ConstantCurvature(robot).tip_position(wps) * 1e3, atol=0.01)
    times = [float(row[1]) for row in rows]
    assert times == sorted(times) and times[-1] > 1.0  # it really moved at the joint speed limits
