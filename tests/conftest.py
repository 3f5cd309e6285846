"""Test-suite set-up: ROS 2 traffic stays on loopback, one DDS domain per run, shared node fixtures."""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Iterator

import pytest

from ctr_description.node_runtime import loopback_env, require_loopback

# Must be set before rclpy initialises: DDS confined to 127.0.0.1 (the Fast DDS loopback profile,
# no multicast, no socket on another interface), and every node insists on it (CTR_REQUIRE_LOOPBACK).
os.environ.update(loopback_env(require=True))
# Under pytest-xdist the workers inherit the controller's domain and each moves to one of its own
# above it (gw0 -> +1, gw1 -> +2, ...), so two workers' nodes never hear each other's topics.
os.environ.setdefault("ROS_DOMAIN_ID", str(100 + 4 * (os.getpid() % 25)))
if (_worker := os.environ.get("PYTEST_XDIST_WORKER", "")).startswith("gw"):
    os.environ["ROS_DOMAIN_ID"] = str(int(os.environ["ROS_DOMAIN_ID"]) + 1 + int(_worker[2:]))
os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
os.environ.setdefault("RCUTILS_LOGGING_BUFFERED_STREAM", "1")


def _require_loopback() -> None:
    require_loopback()


@pytest.fixture(scope="session", autouse=True)
def compiled_kernels() -> None:
    """Compile (or load from numba's cache) the kinematics and constraint kernels once, up front.

    On a fresh clone the cache is empty and the first call compiles for seconds; inside a node's
    timer that would stall a test's robot while its commands pile up.
    """
    import numpy as np

    from ctr_description import constraints, load_robot
    from ctr_sim.kinematics import ConstantCurvature, DominantStiffness

    robot = load_robot("rig_3tube")
    q = constraints.sample(robot, 600, np.random.default_rng(0))
    constraints.project(robot, q)
    for model in (ConstantCurvature(robot), DominantStiffness(robot)):
        model.tip_pose(q)
        model.tip_pose(q[0])
        model.backbone(q[:2], 10)


@pytest.fixture(scope="session")
def ros_env() -> dict[str, str]:
    """Environment for child processes that start ROS nodes (loopback discovery, this run's domain)."""
    _require_loopback()
    env = dict(os.environ)
    return env


class RosHarness:
    """An initialised rclpy context with a background executor, for driving nodes in tests."""

    def __init__(self) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        _require_loopback()
        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        # MultiThreadedExecutor of these rclpy wheels services timers at a fraction of their rate.
        self.executor = SingleThreadedExecutor(context=self.context)
        self._nodes = []
        self._stop = False
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.02)
            except Exception:
                if self._stop:
                    return
                raise

    def add(self, node):
        self._nodes.append(node)
        self.executor.add_node(node)
        return node

    def _pause(self) -> None:
        self._stop = True
        self._thread.join(timeout=5)

    def _resume(self) -> None:
        self._stop = False
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def remove(self, *nodes) -> None:
        """Take `nodes` off the executor and destroy them now (their publishers, latched ones too, go with them).

        The spin thread is paused meanwhile: a node destroyed while that thread waits on its handles can
        end the thread with an exception, after which no node added is spun (a fresh policy node in
        test_tracked_loop_dds received no joint_states and no tip_pose for 30 s in two CI runs)."""
        self._pause()
        try:
            for n in nodes:
                self.executor.remove_node(n)
                self._nodes.remove(n)
                n.destroy_node()
        finally:
            self._resume()

    def remove_all(self) -> None:
        """Destroy every node now: a session is over and what follows is offline (its spinning nodes would
        take the GIL from the main thread's work every few milliseconds: a bag report ran 4x slower)."""
        self.remove(*self._nodes)

    def node(self, name: str):
        """A plain helper node in this context."""
        from rclpy.node import Node

        return self.add(Node(name, context=self.context))

    @staticmethod
    def wait_for(cond: Callable[[], bool], timeout: float = 10.0, period: float = 0.01) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if cond():
                return True
            time.sleep(period)
        return cond()

    def close(self) -> None:
        self._stop = True
        self._thread.join(timeout=5)
        for n in self._nodes:
            self.executor.remove_node(n)
            n.destroy_node()
        self.executor.shutdown()
        self.rclpy.shutdown(context=self.context)


@pytest.fixture
def ros() -> Iterator[RosHarness]:
    """A fresh rclpy context + executor thread; nodes added to it are destroyed afterwards."""
    h = RosHarness()
    try:
        yield h
    finally:
        h.close()
