"""The workspace builds with colcon like a ROS 2 overlay, and `ros2 run`'s executables work from install/."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ["ctr_description", "ctr_sim", "ctr_policy", "ctr_teleop", "ctr_hw_bridge", "ctr_gui"]


@pytest.fixture(scope="module")
def colcon_install(tmp_path_factory):
    colcon = shutil.which("colcon", path=str(Path(sys.executable).parent))
    assert colcon, "colcon-common-extensions is a pinned dev dependency; it must be in the venv"
    tmp = tmp_path_factory.mktemp("ws")
    env = dict(os.environ, COLCON_HOME=str(tmp / "colcon_home"))
    r = subprocess.run(
        [colcon, "--log-base", str(tmp / "log"), "build", "--base-paths", str(ROOT),
         "--build-base", str(tmp / "build"), "--install-base", str(tmp / "install"),
         "--packages-select", *PACKAGES, "--event-handlers", "console_cohesion-"],
        cwd=tmp, env=env, capture_output=True, text=True, timeout=600,
    )
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return tmp / "install"


def test_every_package_is_installed_as_an_ament_package(colcon_install):
    for pkg in PACKAGES:
        share = colcon_install / pkg / "share"
        assert (share / "ament_index" / "resource_index" / "packages" / pkg).is_file()
        assert (share / pkg / "package.xml").is_file()
    expected = {"ctr_sim": ["sim_node", "fk_node", "ctr-robot", "ctr-sim-demo"],
                "ctr_policy": ["policy_node", "ctr-demo", "ctr-train", "ctr-eval"],
                "ctr_teleop": ["haptic_node", "spacemouse_node", "keyboard_node", "path_node"]}
    for pkg, exes in expected.items():
        for exe in exes:
            assert (colcon_install / pkg / "lib" / pkg / exe).is_file(), f"{pkg}/{exe}"


def test_installed_executable_runs_like_ros2_run(colcon_install, ros_env):
    """What `ros2 run ctr_sim ctr-robot show rig_3tube` executes, after sourcing the overlay."""
    exe = colcon_install / "ctr_sim" / "lib" / "ctr_sim" / "ctr-robot"
    # run from a directory where the source tree is not importable, so the overlay must provide it
    r = subprocess.run(
        ["bash", "-c", f"source {colcon_install}/setup.bash && {exe} show rig_3tube --samples 2000"],
        cwd=colcon_install, env={k: v for k, v in ros_env.items() if k != "PYTHONPATH"},
        capture_output=True, text=True, timeout=120,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    assert "robot rig_3tube" in r.stdout and "reachable workspace" in r.stdout
