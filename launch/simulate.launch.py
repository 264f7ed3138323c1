"""Simulated noise only: imu/simulated from a model.json, for estimators under test.

    ros2 launch gyro_allan simulate.launch.py model_path:=model.json [simulated_rate_hz:=100.0] [seed:=0]
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("model_path", description="model.json from gyro-allan analyze or the analysis node"),
        DeclareLaunchArgument("simulated_rate_hz", default_value="0.0", description="Hz; 0 = the model's rate"),
        DeclareLaunchArgument("seed", default_value="0", description="seed of the simulated noise"),
        DeclareLaunchArgument("config", default_value=PathJoinSubstitution(
            [FindPackageShare("gyro_allan"), "config", "crm100.yaml"]), description="parameter file"),
        Node(package="gyro_allan", executable="noise_analysis", name="noise_analysis", output="screen",
             parameters=[LaunchConfiguration("config"),
                         {"model_path": LaunchConfiguration("model_path"),
                          "simulated_rate_hz": LaunchConfiguration("simulated_rate_hz"),
                          "simulation_seed": LaunchConfiguration("seed"),
                          "republish_covariance": False}]),
    ])
