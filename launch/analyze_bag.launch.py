"""Offline: the analysis node alone on a bag (no driver, no recorder); it ends after the fit.

    ros2 launch gyro_allan analyze_bag.launch.py bag_path:=/data/static.mcap [imu_topic:=/imu/data_raw] [axes:=all]

Exit status: 0 when the fit is written and published, 2 when the bag is missing or unreadable.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("bag_path", description="ROS 1 bag, rosbag2 directory, .mcap or .db3"),
        DeclareLaunchArgument("imu_topic", default_value="imu/data_raw", description="sensor_msgs/Imu topic in the bag"),
        DeclareLaunchArgument("axes", default_value="all",
                              description="gyro, accel, all, or a list such as x,z or accel:z (a CRM100: z)"),
        DeclareLaunchArgument("output_dir", default_value="gyro_allan_analysis", description="output directory"),
        DeclareLaunchArgument("config", default_value=PathJoinSubstitution(
            [FindPackageShare("gyro_allan"), "config", "crm100.yaml"]), description="parameter file"),
        Node(package="gyro_allan", executable="noise_analysis", name="noise_analysis", output="screen",
             parameters=[LaunchConfiguration("config"),
                         {"bag_path": LaunchConfiguration("bag_path"),
                          "imu_topic": LaunchConfiguration("imu_topic"),
                          "axes": LaunchConfiguration("axes"),
                          "output_dir": LaunchConfiguration("output_dir"),
                          "republish_covariance": False,
                          "publish_simulated": False,
                          "exit_after_analysis": True}]),
    ])
