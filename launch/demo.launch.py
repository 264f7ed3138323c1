"""The demo on a machine with ROS 2: the emulator and the full graph (crm100_demo runs the same without launch).

    ros2 launch gyro_allan demo.launch.py [speed:=50] [duration_s:=3600]
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackagePrefix, FindPackageShare


def generate_launch_description():
    config = LaunchConfiguration("config")
    port = LaunchConfiguration("port")
    return LaunchDescription([
        DeclareLaunchArgument("port", default_value="/tmp/gyro_allan_crm100", description="emulator's pty link"),
        DeclareLaunchArgument("speed", default_value="40", description="emulator speed, x real time"),
        DeclareLaunchArgument("duration_s", default_value="3600", description="device seconds to emulate"),
        DeclareLaunchArgument("config", default_value=PathJoinSubstitution(
            [FindPackageShare("gyro_allan"), "config", "crm100.yaml"]), description="parameter file"),
        ExecuteProcess(cmd=[PathJoinSubstitution([FindPackagePrefix("gyro_allan"), "lib", "gyro_allan",
                                                  "crm100_emulator"]),
                            "--link", port, "--rate-hz", "100", "--speed", LaunchConfiguration("speed"),
                            "--duration-s", LaunchConfiguration("duration_s"), "--range-dps", "75"],
                       output="screen"),
        Node(package="gyro_allan", executable="crm100_driver", name="crm100_driver", output="screen",
             parameters=[config, {"port": port, "timestamp_source": "device_unanchored", "range_dps": 75.0}]),
        Node(package="gyro_allan", executable="imu_recorder", name="imu_recorder", output="screen",
             parameters=[config, {"output_dir": "demo_out/recording", "target_duration_s": 3590.0}]),
        Node(package="gyro_allan", executable="noise_analysis", name="noise_analysis", output="screen",
             parameters=[config, {"output_dir": "demo_out/analysis"}]),
    ])
