"""CRM100 on a robot: driver, recorder and analysis (each can be left out).

    ros2 launch gyro_allan crm100.launch.py port:=/dev/ttyUSB0 [record:=true] [analyze:=true]
    ros2 launch gyro_allan crm100.launch.py transport:=spidev spi_device:=/dev/spidev0.0
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare


def generate_launch_description():
    config = LaunchConfiguration("config")
    return LaunchDescription([
        DeclareLaunchArgument("port", default_value="/dev/ttyUSB0", description="serial port of the bridge"),
        DeclareLaunchArgument("transport", default_value="serial",
                              description="serial (the bridge firmware on port) or spidev (the CRM100 on spi_device)"),
        DeclareLaunchArgument("spi_device", default_value="/dev/spidev0.0", description="spidev of the CRM100"),
        DeclareLaunchArgument("config", default_value=PathJoinSubstitution(
            [FindPackageShare("gyro_allan"), "config", "crm100.yaml"]), description="parameter file"),
        DeclareLaunchArgument("record", default_value="true", description="start the recorder"),
        DeclareLaunchArgument("analyze", default_value="true", description="start the analysis node"),
        DeclareLaunchArgument("output_dir", default_value="gyro_allan_recording", description="recording directory"),
        DeclareLaunchArgument("target_duration_s", default_value="3600.0", description="seconds to record"),
        Node(package="gyro_allan", executable="crm100_driver", name="crm100_driver", output="screen",
             parameters=[config, {"port": LaunchConfiguration("port"), "transport": LaunchConfiguration("transport"),
                                  "spi_device": LaunchConfiguration("spi_device")}]),
        Node(package="gyro_allan", executable="imu_recorder", name="imu_recorder", output="screen",
             condition=IfCondition(LaunchConfiguration("record")),
             parameters=[config, {"output_dir": LaunchConfiguration("output_dir"),
                                  "target_duration_s": LaunchConfiguration("target_duration_s")}]),
        Node(package="gyro_allan", executable="noise_analysis", name="noise_analysis", output="screen",
             condition=IfCondition(LaunchConfiguration("analyze")),
             parameters=[config]),
    ])
