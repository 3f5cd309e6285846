"""Publishes tip_pose and backbone for a configuration q; shared by the simulated robot and the FK node."""

from __future__ import annotations

import numpy as np
from geometry_msgs.msg import Point, PoseStamped
from rclpy.node import Node
from visualization_msgs.msg import Marker

from .kinematics import KinematicModel

FRAME = "ctr_base"


class ShapePublisher:
    """Owns the `tip_pose` (PoseStamped) and `backbone` (Marker LINE_STRIP) publishers of a node, and with
    `ground_truth` `true_tip_pose`: the same sample without the sensor noise `publish` adds to tip_pose.

    Both are stamped in the robot's tip parent frame unless `frame_id` is given: `ctr_base` (the
    entry port), or `rcm` (the fixed remote centre) for a robot on an RCM base, whose model
    reports the tip there.
    """

    def __init__(self, node: Node, model: KinematicModel, n_points: int = 50, frame_id: str | None = None,
                 ground_truth: bool = False):
        self.node = node
        self.model = model
        self.n_points = n_points
        self.frame_id = model.robot.tip_parent_frame if frame_id is None else frame_id
        self.tip_pub = node.create_publisher(PoseStamped, "tip_pose", 10)
        self.backbone_pub = node.create_publisher(Marker, "backbone", 10)
        # a simulated plant with a noisy tip sensor also publishes its noise-free tip, for measuring (a rig has none)
        self.truth_pub = node.create_publisher(PoseStamped, "true_tip_pose", 10) if ground_truth else None

    def publish(self, q: np.ndarray, stamp, backbone: bool = True, tip_noise: np.ndarray | None = None) -> np.ndarray:
        """Publish the shape at q (tip_pose moved by tip_noise, a simulated sensor's error); returns the tip (m)."""
        pose = self.model.tip_pose(q)
        p = pose.position if tip_noise is None else pose.position + tip_noise
        quat = pose.quaternion
        msg = PoseStamped()
        msg.header.stamp = stamp
        msg.header.frame_id = self.frame_id
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in p)
        (msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z,
         msg.pose.orientation.w) = (float(v) for v in quat)
        self.tip_pub.publish(msg)
        if self.truth_pub is not None:
            truth = PoseStamped(header=msg.header)
            truth.pose.position = Point(**{k: float(v) for k, v in zip("xyz", pose.position, strict=True)})
            truth.pose.orientation = msg.pose.orientation
            self.truth_pub.publish(truth)
        if backbone:
            pts = self.model.backbone(q, self.n_points)
            m = Marker()
            m.header = msg.header
            m.ns = "ctr_backbone"
            m.id = 0
            m.type = Marker.LINE_STRIP
            m.action = Marker.ADD
            m.pose.orientation.w = 1.0
            m.scale.x = 0.001
            m.color.r, m.color.g, m.color.b, m.color.a = 0.1, 0.6, 0.9, 1.0
            m.points = [Point(x=float(a), y=float(b), z=float(c)) for a, b, c in pts]
            self.backbone_pub.publish(m)
        return p
