"""The rig: GRBL bridge + tracker (or FK) + policy (`ros2 launch ctr_description hardware.launch.py tracker:=true`).

Arm and home through the bridge's services before motion (`ros2 service call /home std_srvs/srv/Trigger`,
then `/arm std_srvs/srv/SetBool "{data: true}"`). With tracker:=true, tracker_node reads the NDI
Aurora on tracker_port and publishes the measured tip_pose (registered into ctr_base by
registration_file, see `ctr-register`), so the policy closes the loop on the real tip; otherwise
fk_node publishes the model's tip from the measured joints (the fallback when no tracker is
configured). robot:= may be a calibrated description (`ctr-calibrate`).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition, LaunchConfigurationEquals, UnlessCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from ctr_description import DEFAULT_ROBOT


def generate_launch_description():
    config = os.path.join(get_package_share_directory("ctr_description"), "config")
    robot = LaunchConfiguration("robot")
    tracker = LaunchConfiguration("tracker")
    return LaunchDescription([
        DeclareLaunchArgument("robot", default_value=DEFAULT_ROBOT),
        DeclareLaunchArgument("policy", default_value="shipped"),
        DeclareLaunchArgument("mode", default_value="auto"),
        DeclareLaunchArgument("teleop", default_value="haptic"),
        DeclareLaunchArgument("translation_port", default_value="/dev/ttyACM0"),
        DeclareLaunchArgument("rotation_port", default_value="/dev/ttyACM1"),
        DeclareLaunchArgument("tracker", default_value="false", description="true: tip_pose from the NDI tracker"),
        DeclareLaunchArgument("tracker_port", default_value="/dev/ttyUSB0"),
        DeclareLaunchArgument("tracker_rate", default_value="40.0"),
        DeclareLaunchArgument("registration_file", default_value="", description="ctr-register's YAML"),
        DeclareLaunchArgument("rom_file", default_value="", description="tool definition (ROM) file, or empty"),
        Node(package="ctr_hw_bridge", executable="bridge_node", name="ctr_hw_bridge", output="screen",
             parameters=[os.path.join(config, "hardware.yaml"),
                         {"robot": robot, "translation_port": LaunchConfiguration("translation_port"),
                          "rotation_port": LaunchConfiguration("rotation_port")}]),
        Node(package="ctr_hw_bridge", executable="tracker_node", name="ctr_tracker", output="screen",
             parameters=[{"port": LaunchConfiguration("tracker_port"), "rate": LaunchConfiguration("tracker_rate"),
                          "registration_file": LaunchConfiguration("registration_file"),
                          "rom_file": LaunchConfiguration("rom_file")}],
             condition=IfCondition(tracker)),
        Node(package="ctr_sim", executable="fk_node", name="ctr_fk", output="screen",
             parameters=[os.path.join(config, "hardware.yaml"), {"robot": robot}],
             condition=UnlessCondition(tracker)),
        Node(package="ctr_policy", executable="policy_node", name="ctr_policy", output="screen",
             parameters=[os.path.join(config, "policy.yaml"),
                         {"robot": robot, "policy": LaunchConfiguration("policy"),
                          "mode": LaunchConfiguration("mode")}]),
        *[Node(package="ctr_teleop", executable=f"{kind}_node", name=f"ctr_{kind}", output="screen",
               parameters=[os.path.join(config, "teleop.yaml"), {"robot": robot}],
               condition=LaunchConfigurationEquals("teleop", kind)) for kind in ("haptic", "spacemouse", "path")],
    ])
