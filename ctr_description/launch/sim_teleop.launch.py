"""Simulated robot + policy + one teleop source (`ros2 launch ctr_description sim_teleop.launch.py teleop:=path`).

model: cosserat (default: the rig's exact mechanics, the Cosserat policy in the hybrid behind the snapping
guard, paths placed inside that workspace) or constant_curvature (the thesis' model, policy and paths).
teleop: path (default; the circle, or path:=line / a waypoint file), haptic, spacemouse, keyboard.
The keyboard node reads the terminal, so launch it in its own terminal (`ros2 run ctr_teleop keyboard_node`).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import LaunchConfigurationEquals
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from ctr_description import DEFAULT_ROBOT


def generate_launch_description():
    config = os.path.join(get_package_share_directory("ctr_description"), "config")
    robot = LaunchConfiguration("robot")
    model = LaunchConfiguration("model")
    teleop = [
        Node(package="ctr_teleop", executable=f"{kind}_node", name=f"ctr_{kind}", output="screen",
             parameters=[os.path.join(config, "teleop.yaml"), {"robot": robot}],
             condition=LaunchConfigurationEquals("teleop", kind))
        for kind in ("haptic", "spacemouse", "keyboard")
    ]
    return LaunchDescription([
        DeclareLaunchArgument("robot", default_value=DEFAULT_ROBOT),
        DeclareLaunchArgument("model", default_value="cosserat"),
        DeclareLaunchArgument("policy", default_value="shipped"),
        DeclareLaunchArgument("mode", default_value="auto"),
        DeclareLaunchArgument("teleop", default_value="path"),
        DeclareLaunchArgument("path", default_value="circle"),
        Node(package="ctr_sim", executable="sim_node", name="ctr_sim", output="screen",
             parameters=[os.path.join(config, "sim.yaml"), {"robot": robot, "model": model}]),
        Node(package="ctr_policy", executable="policy_node", name="ctr_policy", output="screen",
             parameters=[os.path.join(config, "policy.yaml"),
                         {"robot": robot, "model": model, "policy": LaunchConfiguration("policy"),
                          "mode": LaunchConfiguration("mode")}]),
        Node(package="ctr_teleop", executable="path_node", name="ctr_path", output="screen",
             parameters=[os.path.join(config, "teleop.yaml"),
                         {"robot": robot, "model": model, "path": LaunchConfiguration("path")}],
             condition=LaunchConfigurationEquals("teleop", "path")),
        *teleop,
    ])
