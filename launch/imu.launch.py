"""Any IMU already publishing sensor_msgs/Imu: recorder and analysis on every axis (no driver, no emulator).

    ros2 launch gyro_allan imu.launch.py imu_topic:=/my_imu/data [axes:=all] [target_duration_s:=3600]

The recorder keeps ``target_duration_s`` of static data in ``output_dir``/recording; the
analysis then writes Kalibr's imu.yaml, one model.json per axis and allan.png into
``output_dir``/analysis, latches noise/parameters (every axis), republishes the topic with the
fitted variances as imu/data, and simulates every analysed axis on imu/simulated.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node


def generate_launch_description():
    topic = LaunchConfiguration("imu_topic")
    axes = LaunchConfiguration("axes")
    out = LaunchConfiguration("output_dir")
    return LaunchDescription([
        DeclareLaunchArgument("imu_topic", description="the IMU driver's sensor_msgs/Imu topic"),
        DeclareLaunchArgument("axes", default_value="all", description="gyro, accel, all, or a list such as x,z"),
        DeclareLaunchArgument("target_duration_s", default_value="3600.0", description="seconds to record"),
        DeclareLaunchArgument("output_dir", default_value="gyro_allan_imu", description="output directory"),
        DeclareLaunchArgument("frame_id", default_value="imu_link", description="frame of imu/simulated"),
        Node(package="gyro_allan", executable="imu_recorder", name="imu_recorder", output="screen",
             parameters=[{"topic": topic, "axes": axes,
                          "output_dir": PathJoinSubstitution([out, "recording"]),
                          "target_duration_s": LaunchConfiguration("target_duration_s")}]),
        Node(package="gyro_allan", executable="noise_analysis", name="noise_analysis", output="screen",
             parameters=[{"imu_topic": topic, "axes": axes,
                          "output_dir": PathJoinSubstitution([out, "analysis"]),
                          "simulated_frame_id": LaunchConfiguration("frame_id")}]),
    ])
