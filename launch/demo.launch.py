"""The demo on a machine with ROS 2: the emulator and the full graph (crm100_demo runs the same without launch).

    ros2 launch gyro_allan demo.launch.py [speed:=40] [duration_s:=3600]

The emulator waits 3 s for discovery (as crm100_demo does), the recorder stops 10 s of device
time before the emulator does (so its target is reached), the analysis fits and exits, and
its exit ends the launch.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess, RegisterEventHandler, Shutdown
from launch.event_handlers import OnProcessExit
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution, PythonExpression
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackagePrefix, FindPackageShare


def generate_launch_description():
    config = LaunchConfiguration("config")
    port = LaunchConfiguration("port")
    duration = LaunchConfiguration("duration_s")
    depth = PythonExpression(["int(max(4000, 800 * float(", LaunchConfiguration("speed"), ")))"])
    analysis = Node(package="gyro_allan", executable="noise_analysis", name="noise_analysis", output="screen",
                    parameters=[config, {"output_dir": "demo_out/analysis", "exit_after_analysis": True}])
    return LaunchDescription([
        DeclareLaunchArgument("port", default_value="/tmp/gyro_allan_crm100", description="emulator's pty link"),
        DeclareLaunchArgument("speed", default_value="40", description="emulator speed, x real time"),
        DeclareLaunchArgument("duration_s", default_value="3600", description="device seconds to emulate"),
        DeclareLaunchArgument("config", default_value=PathJoinSubstitution(
            [FindPackageShare("gyro_allan"), "config", "crm100.yaml"]), description="parameter file"),
        ExecuteProcess(cmd=[PathJoinSubstitution([FindPackagePrefix("gyro_allan"), "lib", "gyro_allan",
                                                  "crm100_emulator"]),
                            "--link", port, "--rate-hz", "100", "--speed", LaunchConfiguration("speed"),
                            "--duration-s", duration, "--range-dps", "75", "--start-delay-s", "3"],
                       output="screen"),
        # faster than real time the DDS queues must hold as much wall time as at real time (as crm100_demo)
        Node(package="gyro_allan", executable="crm100_driver", name="crm100_driver", output="screen",
             parameters=[config, {"port": port, "timestamp_source": "device_unanchored", "range_dps": 75.0,
                                  "publisher_depth": depth}]),
        Node(package="gyro_allan", executable="imu_recorder", name="imu_recorder", output="screen",
             parameters=[config, {"output_dir": "demo_out/recording", "subscriber_depth": depth,
                                  "target_duration_s": PythonExpression(["max(1.0, float(", duration, ") - 10.0)"])}]),
        analysis,
        RegisterEventHandler(OnProcessExit(target_action=analysis,
                                           on_exit=[Shutdown(reason="the analysis finished")])),
    ])
