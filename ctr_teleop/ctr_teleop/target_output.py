"""Shared shell of the teleop nodes: robot workspace clamping and publishing `target` (PointStamped)."""

from __future__ import annotations

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PoseStamped
from rclpy.node import Node

from ctr_description.node_params import declare, model_parameter, robot_parameter
from ctr_description.ros_common import OK, WARN, diagnostic_array, status
from ctr_sim.kinematics import MODELS
from ctr_sim.workspace import Workspace


class TargetOutput:
    """Declares robot/model/clamp parameters on `node`, clamps targets to the workspace, publishes them."""

    def __init__(self, node: Node):
        self.node = node
        self.robot = robot_parameter(node)
        self.model = model = model_parameter(node, MODELS)
        self.clamp_enabled = declare(node, "clamp_to_workspace", True,
                                     description="move targets outside the reachable workspace to its nearest point")
        self.workspace = Workspace.for_robot(self.robot, model)
        self.pub = node.create_publisher(PointStamped, "target", 10)
        self.diag_pub = node.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.tip: np.ndarray | None = None
        node.create_subscription(PoseStamped, "tip_pose", self._on_tip, 10)
        self.clamped_count = 0

    def _on_tip(self, msg: PoseStamped) -> None:
        p = msg.pose.position
        self.tip = np.array([p.x, p.y, p.z])

    def start_point(self) -> np.ndarray:
        """Where a target stream starts: the measured tip if known, else the centre of the workspace samples."""
        if self.tip is not None and np.all(np.isfinite(self.tip)):
            return self.workspace.nearest(self.tip)
        return self.workspace.nearest(np.median(self.workspace.points, axis=0))

    def clamp(self, p: np.ndarray) -> np.ndarray:
        """Nearest reachable point (if clamping is on); counts and reports clamps."""
        if not self.clamp_enabled:
            return p
        q = self.workspace.nearest(p)
        if not np.array_equal(q, p):
            self.clamped_count += 1
            if self.clamped_count % 50 == 1:
                self.report(WARN, f"target {np.round(p * 1e3, 2).tolist()} mm is outside the reachable workspace: "
                            f"clamped to {np.round(q * 1e3, 2).tolist()} mm")
        return q

    def publish(self, p: np.ndarray) -> None:
        msg = PointStamped()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.header.frame_id = self.robot.tip_parent_frame  # ctr_base, or rcm on a robot with an RCM base
        msg.point.x, msg.point.y, msg.point.z = (float(v) for v in p)
        self.pub.publish(msg)

    def report(self, level: int, text: str) -> None:
        if level == OK:
            self.node.get_logger().info(text)
        else:
            self.node.get_logger().warning(text)
        st = status(f"{self.node.get_name()}: teleop", level, text, hardware_id=self.robot.name,
                    clamped=self.clamped_count)
        self.diag_pub.publish(diagnostic_array(self.node.get_clock().now().to_msg(), [st]))
