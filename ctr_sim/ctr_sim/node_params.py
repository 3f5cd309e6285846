"""Parameter handling shared by the ctr_sim nodes: robot and model selection with clear errors."""

from __future__ import annotations

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from ctr_description import Robot, RobotDescriptionError, load_robot

from .kinematics import MODELS, KinematicModel, make_model


class NodeConfigError(RuntimeError):
    """A node parameter is unusable; the node cannot start (the message says which and why)."""


def robot_and_model(node: Node, default_model: str = "constant_curvature") -> tuple[Robot, KinematicModel]:
    """Declare and read `robot` and `model`; raise NodeConfigError on a bad value."""
    node.declare_parameter("robot", "rig_3tube")
    node.declare_parameter("model", default_model)
    name = node.get_parameter("robot").value
    model_name = node.get_parameter("model").value
    try:
        robot = load_robot(name)
    except RobotDescriptionError as exc:
        raise NodeConfigError(f"parameter robot={name!r}: {exc}") from None
    if model_name not in MODELS:
        raise NodeConfigError(f"parameter model={model_name!r}: choose one of {sorted(MODELS)}")
    return robot, make_model(model_name, robot)


def run_node(factory, args=None) -> None:
    """Spin one node until Ctrl-C; a bad parameter ends the process with a clear message."""
    rclpy.init(args=args)
    try:
        node = factory()
    except NodeConfigError as exc:
        print(f"error: {exc}", flush=True)
        rclpy.try_shutdown()
        raise SystemExit(2) from None
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
